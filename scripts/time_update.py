"""Seconds per PPO update with each speed option of the learning step, no simulator.

The update of Table I's settings: 4096 worlds x 24 steps = 98304 samples, 5 epochs of 6 mini-batches
of 16384, the [512, 256, 128] ELU actor and critic on FallEnv's 52 observations and 14 actions. The
rollouts are synthetic (seeded random observations, rewards and dones; actions sampled by the policy),
the same for every option, so the options are timed on the same data in the same process:

    python scripts/time_update.py --device cuda:0 --out results/speed/update.json

Options: the default (foreach Adam), ``fused_adam``, ``graph_update`` (warpfall/ppo/graphed.py) and
both. Each row: the median and minimum of ``--updates`` timed updates after one untimed (the first
captures the graph), and the largest weight difference to the default after them all (float
rounding only, when the option computes the same update). Needs neither Warp nor Newton.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path
from typing import TYPE_CHECKING

from warpfall import paper
from warpfall.io import atomic_write_text

if TYPE_CHECKING:  # torch loads after the options are parsed
    import torch

    from warpfall.ppo.algorithm import PPO

NUM_OBS, NUM_ACTIONS = 52, 14  # FallEnv's sizes without a cluster id
OPTIONS = {
    "default": {},
    "fused_adam": {"fused_adam": True},
    "graph_update": {"graph_update": True},
    "graph_update + fused_adam": {"graph_update": True, "fused_adam": True},
}


def fill_rollout(alg: PPO, worlds: int, seed: int) -> None:
    """One synthetic rollout into ``alg``'s storage, then its returns (seeded: the same for every option)."""
    import torch

    torch.manual_seed(seed)
    device = alg.device
    with torch.inference_mode():
        for _ in range(alg.storage.num_steps):
            alg.act(torch.randn(worlds, NUM_OBS, device=device))
            rewards = 0.1 * torch.randn(worlds, device=device)
            dones = (torch.rand(worlds, device=device) < 0.05).float()
            alg.process_env_step(rewards, dones, torch.zeros(worlds, device=device))
        alg.compute_returns(torch.randn(worlds, NUM_OBS, device=device))


def time_option(options: dict[str, bool], device: torch.device, worlds: int, updates: int):
    import torch

    from warpfall.ppo import PolicyConfig, PPOConfig
    from warpfall.ppo.algorithm import PPO
    from warpfall.ppo.loop import synchronize
    from warpfall.ppo.model import ActorCritic

    torch.manual_seed(0)
    policy = ActorCritic(NUM_OBS, NUM_ACTIONS, PolicyConfig()).to(device)
    # Table I's 4 x 16384 of 4096 worlds; other world counts keep the 6 mini-batches
    cfg = PPOConfig(mini_batch_size=worlds * PPOConfig.num_steps_per_env // 6)
    alg = PPO(policy, cfg, worlds, device, **options)
    seconds = []
    for u in range(updates + 1):
        fill_rollout(alg, worlds, seed=100 + u)
        synchronize(device)
        t0 = time.perf_counter()
        alg.update()
        synchronize(device)
        seconds.append(time.perf_counter() - t0)
    steps = alg.num_mini_batches * alg.cfg.num_learning_epochs
    return seconds[1:], [p.detach().clone() for p in policy.parameters()], steps


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--device", default=None, help="default: cuda:0 if present, else cpu")
    ap.add_argument(
        "--worlds",
        type=int,
        default=paper.WORLD_COUNT,
        help=f"worlds per rollout (Table I: {paper.WORLD_COUNT})",
    )
    ap.add_argument("--updates", type=int, default=5, help="timed updates per option")
    ap.add_argument("--out", type=Path, help="write the rows as JSON here")
    args = ap.parse_args(argv)
    if args.worlds <= 0 or args.updates <= 0:
        ap.error(f"--worlds and --updates must be positive integers, got {args.worlds}, {args.updates}")
    import torch

    device = torch.device(args.device or ("cuda:0" if torch.cuda.is_available() else "cpu"))
    name = torch.cuda.get_device_name(device) if device.type == "cuda" else "CPU"
    rows, reference = [], None
    for label, options in OPTIONS.items():
        seconds, weights, steps = time_option(options, device, args.worlds, args.updates)
        reference = reference or weights
        diff = max((w - r).abs().max().item() for w, r in zip(weights, reference, strict=True))
        row = {
            "option": label,
            "update_s_median": statistics.median(seconds),
            "update_s_min": min(seconds),
            "mini_batch_ms": 1e3 * statistics.median(seconds) / steps,
            "max_weight_diff_to_default": diff,
        }
        rows.append(row)
        print(
            f"{label:>26}: update {row['update_s_median']:.4f} s (min {row['update_s_min']:.4f}), "
            f"{row['mini_batch_ms']:.2f} ms per mini-batch, max |w - w_default| {diff:.2e}",
            flush=True,
        )
    doc = {
        "device": name,
        "worlds": args.worlds,
        "updates": args.updates,
        "torch": torch.__version__,
        "rows": rows,
    }
    if args.out is not None:
        atomic_write_text(args.out, json.dumps(doc, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
