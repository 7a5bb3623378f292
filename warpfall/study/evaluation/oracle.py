"""What the arms can do at all: an open-loop oracle per pose, found by the cross-entropy method.

    python -m warpfall.study.evaluation.oracle               # GPU: §IV-D's 5 one-joint + 25 spread poses
    python -m warpfall.study.evaluation.oracle --device cpu  # CPU: 2 poses, 8 candidates, into results/cpu/

For each grid pose it searches an open-loop arm plan: the 14 normalised joint speeds held for
``segment_steps`` control steps, ``segments`` times (default 8 x 2 steps = the first 1.28 s, which
hold every free-fall impact peak's approach; the arms then hold their targets). Each generation
samples ``candidates`` plans around the current mean, runs each on ``episodes`` paired perturbations
of the pose (every candidate of a pose meets the same falls) and refits mean and spread to the best
``elite`` fraction by mean Mcf. Candidate 0 is always the current mean, which starts at zero speed,
so the search never loses free fall. The best plan is then measured on ``eval_episodes`` fresh
perturbations against free fall: its ΔM bounds what a closed-loop policy is shown to be able to
reach in this model (a lower bound on the best: the oracle is open loop and its search is finite).
Writes ``<out>/oracle.{md,json}`` and the plans ``<out>/oracle_plans.npz``. Torch and the
simulator load inside the functions that search, after the options are checked.
"""

from __future__ import annotations

import argparse
import io
import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from warpfall import paper, paths
from warpfall.committed import refuse_to_replace
from warpfall.io import atomic_write_bytes, atomic_write_text, check_writable_dir
from warpfall.provenance import provenance
from warpfall.sim.config import EnvConfig
from warpfall.sim.scenarios import pose_grid, scenario_pose_ids
from warpfall.sim.start_poses import start_poses

if TYPE_CHECKING:
    import torch

    from warpfall.sim.env import FallEnv

RESULTS = paths.RESULTS


@dataclass
class OracleConfig:
    """Search settings; the defaults are the GPU run's."""

    candidates: int = 128
    episodes: int = 4  # perturbations per candidate in the search
    generations: int = 10
    segments: int = 8
    segment_steps: int = 2  # control steps per segment (0.16 s)
    elite: float = 0.1
    init_std: float = 0.6
    min_std: float = 0.05
    smoothing: float = 0.8  # weight of the elites' statistics in each refit
    eval_episodes: int = paper.EPISODES_PER_POSE
    seed: int = 0


def default_poses() -> np.ndarray:
    """§IV-D's five one-joint poses and 25 poses spread evenly over the grid's ids."""
    grid = pose_grid()
    spread = np.linspace(0, grid.num_poses - 1, 25).round().astype(np.int64)
    return np.unique(np.concatenate([scenario_pose_ids(grid, 1), spread]))


class PlanPolicy:
    """Acts out open-loop plans ``(n, segments, 14)``: world ``i`` follows plan ``i // per_plan``.

    :func:`warpfall.study.protocol.episodes.run_fixed_episodes` calls it once per control step of its
    single batch;
    :meth:`restart` (its ``on_batch``) sets the clock back to 0.
    """

    def __init__(self, plans: torch.Tensor, per_plan: int, segment_steps: int) -> None:
        self.plans, self.per_plan, self.segment_steps = plans, per_plan, segment_steps
        self.step = 0

    def restart(self, _poses: np.ndarray) -> None:
        self.step = 0

    def __call__(self, obs: torch.Tensor, _pose: torch.Tensor) -> torch.Tensor:
        import torch

        seg = self.step // self.segment_steps
        self.step += 1
        world_plan = torch.arange(obs.shape[0], device=obs.device) // self.per_plan
        if seg >= self.plans.shape[1]:
            return torch.zeros(obs.shape[0], self.plans.shape[2], device=obs.device)
        return self.plans[world_plan.clamp_max(self.plans.shape[0] - 1), seg]


def run_plans(
    plans: torch.Tensor,
    pose_ids: np.ndarray,
    episodes: int,
    device: str,
    seed: int,
    env: FallEnv | None,
    segment_steps: int,
) -> np.ndarray:
    """Mean Mcf [N] of each plan ``(P, C, segments, 14)`` over ``episodes`` paired falls of its pose:
    ``(P, C)``. Plan ``c`` of pose ``p`` meets the falls keyed ``pose_ids[p] * episodes + e``."""
    from warpfall.study.protocol.episodes import run_fixed_episodes

    P, C = plans.shape[:2]
    ids = np.repeat(np.asarray(pose_ids, np.int64), C)
    policy = PlanPolicy(plans.reshape(P * C, *plans.shape[2:]).to(device), episodes, segment_steps)
    ep = run_fixed_episodes(
        pose_grid(),
        ids,
        episodes,
        EnvConfig(seed=seed),
        device,
        policy=policy,
        batch_worlds=len(ids) * episodes,
        progress=False,
        env=env,
        on_batch=policy.restart,
    )
    mcf = ep["mcf"].reshape(P, C, episodes)
    return np.where(ep["fault"].reshape(P, C, episodes).any(axis=2), np.inf, mcf.mean(axis=2))


def search(pose_ids: np.ndarray, device: str, cfg: OracleConfig, log=print) -> dict:
    """The cross-entropy search and the final measurement (see the module docstring)."""
    import torch

    from warpfall.sim.env import FallEnv
    from warpfall.study.protocol.episodes import measure_config

    P, C, E = len(pose_ids), cfg.candidates, cfg.episodes
    gen = torch.Generator().manual_seed(cfg.seed)
    mean = torch.zeros(P, cfg.segments, 14)
    std = torch.full((P, cfg.segments, 14), cfg.init_std)
    best_plan, best_mcf = mean.clone(), np.full(P, np.inf)
    n_elite = max(1, int(round(cfg.elite * C)))
    env = FallEnv(measure_config(EnvConfig(seed=cfg.seed), P * C * E), device=device)
    history = []
    for g in range(cfg.generations):
        t0 = time.perf_counter()
        plans = (mean[:, None] + std[:, None] * torch.randn(P, C, cfg.segments, 14, generator=gen)).clamp(
            -1, 1
        )
        plans[:, 0] = mean
        score = run_plans(plans, pose_ids, E, device, cfg.seed, env, cfg.segment_steps)
        order = np.argsort(score, axis=1)
        elites = plans[torch.arange(P)[:, None], torch.as_tensor(order[:, :n_elite])]  # (P, n_elite, S, 14)
        a = cfg.smoothing
        mean = (1 - a) * mean + a * elites.mean(dim=1)
        std = ((1 - a) * std + a * elites.std(dim=1, unbiased=False)).clamp_min(cfg.min_std)
        top = score[np.arange(P), order[:, 0]]
        better = top < best_mcf
        best_mcf = np.where(better, top, best_mcf)
        best_plan[torch.as_tensor(better)] = plans[torch.arange(P), torch.as_tensor(order[:, 0])][
            torch.as_tensor(better)
        ]
        history.append(
            {
                "generation": g,
                "mean_best_mcf": float(best_mcf.mean()),
                "free_fall_mcf": float(score[:, 0].mean()) if g == 0 else None,
                "wall_s": time.perf_counter() - t0,
            }
        )
        log(
            f"oracle: generation {g + 1}/{cfg.generations}: mean best Mcf {best_mcf.mean() / 1e3:.3f} kN "
            f"({history[-1]['wall_s']:.1f} s)"
        )
    # the best plans against free fall, on eval_episodes fresh paired perturbations
    zero = torch.zeros_like(best_plan)
    both = torch.stack([zero, best_plan], dim=1)  # (P, 2, S, 14): free fall, oracle
    ev = run_plans(both, pose_ids, cfg.eval_episodes, device, cfg.seed, None, cfg.segment_steps)
    free, oracle = ev[:, 0], ev[:, 1]
    return {
        "pose_ids": np.asarray(pose_ids).tolist(),
        "mcf_free": free.tolist(),
        "mcf_oracle": oracle.tolist(),
        "delta_m": ((free - oracle) / free).tolist(),
        "search_best_mcf": best_mcf.tolist(),
        "history": history,
        "plans": best_plan.numpy(),
    }


def table(res: dict, cfg: OracleConfig, prov: dict) -> str:
    """Markdown: per pose Mcf in free fall and with the oracle's plan, ΔM; means per pose set."""
    grid = pose_grid()
    j1 = set(scenario_pose_ids(grid, 1).tolist())
    lines = [
        f"# Open-loop oracle (cross-entropy method, {prov['device_name']}, commit {prov['commit']})",
        "",
        f"`{prov['command']}`: {cfg.candidates} candidates x {cfg.episodes} falls, {cfg.generations} "
        f"generations, {cfg.segments} segments x {cfg.segment_steps} control steps; measured on "
        f"{cfg.eval_episodes} fresh paired falls per pose.",
        "",
        "| pose | joints 1-4 [deg] | §IV-D one-joint pose | Mcf free fall [kN] | Mcf oracle [kN] | ΔM (%) |",
        "|---:|---|:---:|---:|---:|---:|",
    ]
    for p, f, o, d in zip(res["pose_ids"], res["mcf_free"], res["mcf_oracle"], res["delta_m"], strict=True):
        deg = ", ".join(f"{v:.0f}" for v in np.degrees(start_poses(grid)[p, :4]))
        lines.append(
            f"| {p} | {deg} | {'yes' if p in j1 else ''} | {f / 1e3:.3f} | {o / 1e3:.3f} | {100 * d:+.1f} |"
        )
    dm = np.asarray(res["delta_m"])
    ids = np.asarray(res["pose_ids"])
    lines.append("")
    for name, sel in (
        ("§IV-D's one-joint poses", np.isin(ids, list(j1))),
        ("all poses above", np.ones_like(dm, bool)),
    ):
        if sel.any():
            lines.append(
                f"- {name}: mean ΔM {100 * dm[sel].mean():+.1f} % over {int(sel.sum())} poses "
                f"(min {100 * dm[sel].min():+.1f}, max {100 * dm[sel].max():+.1f})"
            )
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--device", help="cuda:N or cpu (default: cuda:0 if present)")
    ap.add_argument(
        "--poses", type=int, nargs="+", help="grid pose ids (default: the 5 + 25 of the module doc)"
    )
    ap.add_argument("--candidates", type=int)
    ap.add_argument("--episodes", type=int, help="falls per candidate in the search")
    ap.add_argument("--generations", type=int)
    ap.add_argument("--eval-episodes", type=int)
    ap.add_argument(
        "--out", type=Path, help="output folder (default results/oracle; results/cpu/oracle on a CPU)"
    )
    ap.add_argument("--overwrite", action="store_true", help="replace committed results in --out")
    args = ap.parse_args(argv)
    sizes = ("candidates", "episodes", "generations", "eval_episodes")
    for name in sizes:  # the values first: a mistake is told before torch and the simulator load
        value = getattr(args, name)
        if value is not None and value <= 0:
            print(
                f"error: --{name.replace('_', '-')} must be a positive integer, got {value}", file=sys.stderr
            )
            return 2
    n = pose_grid().num_poses
    if args.poses and (min(args.poses) < 0 or max(args.poses) >= n):
        print(f"error: --poses must be grid pose ids in [0, {n - 1}], got {args.poses}", file=sys.stderr)
        return 2
    from warpfall.sim.env import resolve_device

    try:
        device = resolve_device(args.device)
    except ValueError as exc:
        print(f"error: --device: {exc}", file=sys.stderr)
        return 2
    cpu = device == "cpu"
    cfg = OracleConfig(
        **({"candidates": 8, "episodes": 1, "generations": 2, "eval_episodes": 2} if cpu else {})
    )
    for name in sizes:
        if getattr(args, name) is not None:
            setattr(cfg, name, getattr(args, name))
    poses = np.asarray(args.poses) if args.poses else (np.array([10, 312]) if cpu else default_poses())
    out = args.out or (RESULTS / "cpu" / "oracle" if cpu else RESULTS / "oracle")
    try:
        check_writable_dir(out, "--out")  # before the search, not after it
        refuse_to_replace([out / n for n in ("oracle.md", "oracle.json", "oracle_plans.npz")], args.overwrite)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if cpu and args.out is None:
        print(
            f"oracle: no CUDA device: a small CPU run ({len(poses)} poses, {cfg.candidates} candidates) "
            f"into {out}",
            file=sys.stderr,
        )
    t0 = time.perf_counter()
    res = search(poses, device, cfg)
    prov = provenance(device, wall_s=time.perf_counter() - t0)
    plans = res.pop("plans")
    buf = io.BytesIO()
    np.savez_compressed(buf, pose_ids=poses, plans=plans, segment_steps=cfg.segment_steps)
    atomic_write_bytes(out / "oracle_plans.npz", buf.getvalue())
    atomic_write_text(
        out / "oracle.json", json.dumps({**res, "config": vars(cfg), "provenance": prov}, indent=1) + "\n"
    )
    text = table(res, cfg, prov)
    atomic_write_text(out / "oracle.md", text)
    print(text)
    print(f"oracle: wrote {out / 'oracle.md'}, oracle.json, oracle_plans.npz")
    return 0


if __name__ == "__main__":
    sys.exit(main())
