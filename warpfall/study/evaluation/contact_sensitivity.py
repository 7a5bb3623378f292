"""How the damage measure depends on the contact model: docs/SENSITIVITY.md.

    python -m warpfall.study.evaluation.contact_sensitivity           # CPU: 5 poses x 1 episode
    python -m warpfall.study.evaluation.contact_sensitivity --poses 0 100 200 --episodes 2 --out /tmp/s.md

Free fall and one policy on the same poses and seeds (Table IV's paired protocol) under MuJoCo
contact time constants, damping ratios and friction coefficients (EnvConfig.contact_timeconst,
contact_dampratio, friction). Per setting: the mean Mcf [kN] of free fall and of the policy, each as
a ratio to the nominal model's (the mean over poses of per-pose ratios), r_eb's ratio, the policy's
TΔM and TS, and how many poses keep the sign of their nominal ΔM. Absolute forces move with the
contact model; the table says by how much, and which comparisons survive. docs/SENSITIVITY.md
records it as ``python scripts/contact_sensitivity.py``, which runs this module.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from warpfall import paths
from warpfall.io import atomic_write_text, check_writable_dir
from warpfall.provenance import provenance
from warpfall.sim.config import EnvConfig
from warpfall.sim.scenarios import pose_grid
from warpfall.study.protocol.metrics import pose_mean_mcf

POLICY = paths.RESULTS / "ablation" / "gpu_h200" / "runs" / "default" / "single_j4" / "model_110.pt"
"""The committed policy that beats free fall by most (TΔM +70.8 % on 625 x 5, README)."""
SETTINGS = {
    "nominal (0.02 s, 1.0, mu 1.0)": {},
    "time constant 0.01 s": {"contact_timeconst": 0.01},
    "time constant 0.04 s": {"contact_timeconst": 0.04},
    "damping ratio 0.5": {"contact_dampratio": 0.5},
    "damping ratio 2.0": {"contact_dampratio": 2.0},
    "friction 0.5": {"friction": 0.5},
    "friction 1.5": {"friction": 1.5},
}
POSES = (10, 135, 260, 385, 510)


def parse_args(argv):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--policy", type=Path, default=POLICY, help="actor file or checkpoint")
    ap.add_argument("--poses", type=int, nargs="+", default=list(POSES))
    ap.add_argument("--episodes", type=int, default=1)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=paths.DOCS / "SENSITIVITY.md")
    return ap.parse_args(argv)


def pose_mean(ep: dict, key: str, grid, ids: np.ndarray) -> np.ndarray:
    ok = ~ep["fault"]
    return pose_mean_mcf(ep["pose_id"][ok], ep[key][ok], grid.num_poses, allow_missing=True)[ids]


def main(argv=None) -> int:
    args = parse_args(argv)
    n = pose_grid().num_poses
    if args.episodes <= 0 or min(args.poses) < 0 or max(args.poses) >= n:  # before the simulator loads
        print(
            f"error: --episodes must be a positive integer and --poses grid pose ids in [0, {n - 1}], "
            f"got --episodes {args.episodes} --poses {' '.join(map(str, args.poses))}",
            file=sys.stderr,
        )
        return 2
    from warpfall.sim.env import resolve_device
    from warpfall.study.evaluation.run import evaluate_methods, load_method

    device = resolve_device(args.device)
    check_writable_dir(args.out.parent, "--out")
    grid = pose_grid()
    ids = np.asarray(args.poses, np.int64)
    method = load_method("policy", args.policy, device, None)
    t0 = time.perf_counter()
    rows, nominal = [], None
    for name, settings in SETTINGS.items():
        cfg = EnvConfig(seed=args.seed, **settings)
        res = evaluate_methods(
            [method], grid, ids, args.episodes, cfg, device, None, len(ids) * args.episodes
        )
        pol = res["methods"]["policy"]
        now = {
            "free": res["free_fall"],
            "pol": pol["pose_mcf"],
            "free_reb": pose_mean(res["free_episodes"], "r_eb", grid, ids),
            "pol_reb": pose_mean(pol["episodes"], "r_eb", grid, ids),
            "delta": pol["comparison"].delta,
        }
        nominal = nominal or now
        rows.append((name, now, pol["comparison"], nominal))
        print(f"{name}: done ({time.perf_counter() - t0:.0f} s)", file=sys.stderr)

    p = provenance(device, poses=ids.tolist(), episodes=args.episodes, policy=str(args.policy))
    lines = [
        "# Sensitivity of the damage measure to the contact model",
        "",
        f"Made by `python -m warpfall.study.evaluation.contact_sensitivity` (command `{p['command']}`), "
        f"commit {p['commit']}, "
        f"{p['device_name']} ({device}), {p['date_utc']}; {len(ids)} grid poses {ids.tolist()} x "
        f"{args.episodes} episode(s), seed {args.seed}; free fall and the policy "
        f"`{args.policy.relative_to(paths.ROOT) if args.policy.is_relative_to(paths.ROOT) else args.policy}` "
        "(§IV-D's four-joint single policy, GPU, 111 iterations) on the same poses and seeds. Every "
        "contact of the robot (the ground included) gets the setting (EnvConfig.contact_timeconst, "
        "contact_dampratio, friction); the nominal model is MuJoCo's solref (0.02 s, 1.0), friction 1.0.",
        "",
        "Ratios are means over poses of per-pose ratios to the nominal model. ΔM = (Mcf_free − "
        "Mcf_policy) / Mcf_free per pose, both under the same setting; 'sign kept' counts the poses whose "
        "ΔM has the sign it has in the nominal model.",
        "",
        "| setting | free Mcf (kN) | free Mcf ratio | free r_eb ratio | policy Mcf (kN) | policy Mcf ratio "
        "| TΔM (%) | TS (%) | ΔM sign kept |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for name, now, comp, nom in rows:
        kept = int(np.sum(np.sign(now["delta"]) == np.sign(nom["delta"])))
        lines.append(
            f"| {name} | {now['free'].mean() / 1e3:.2f} | {np.mean(now['free'] / nom['free']):.2f} "
            f"| {np.mean(now['free_reb'] / nom['free_reb']):.2f} | {now['pol'].mean() / 1e3:.2f} "
            f"| {np.mean(now['pol'] / nom['pol']):.2f} | {100 * comp.TdM:+.1f} | {100 * comp.TS:.0f} "
            f"| {kept} / {len(ids)} |"
        )
    lines += [
        "",
        f"Wall time {time.perf_counter() - t0:.0f} s. The step size, by contrast, moves the peak force by "
        "under 5 % from 5 ms to 1.25 ms\n(`tests/sim/test_physics.py::"
        "test_impact_force_converges_in_the_step_size`).",
        "",
    ]
    atomic_write_text(args.out, "\n".join(lines))
    print("\n".join(lines))
    print(f"wrote {args.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
