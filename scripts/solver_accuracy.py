"""Accuracy budget of the solver settings: peak Mcf against the default (100/50 iterations) reference.

    python scripts/solver_accuracy.py [--device cpu] [--poses 48]

Runs the same free-fall episodes (every 13th grid pose, one episode, same keys) with several MuJoCo
solver settings and prints, per setting, the wall time and the relative change of each episode's
Mcf and impact body against the first (reference) setting.
"""

import argparse
import time

import numpy as np

from warpfall.sim.config import EnvConfig
from warpfall.sim.scenarios import pose_grid
from warpfall.study.episodes import run_fixed_episodes

SETTINGS = (  # (iterations, line-search iterations, Jacobian)
    (100, 50, None),
    (20, 10, None),
    (10, 5, None),
    (100, 50, "dense"),
)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--poses", type=int, default=48)
    args = ap.parse_args()
    ids = np.arange(0, 625, 13)[: args.poses]
    ref = None
    for it, ls, jac in SETTINGS:
        cfg = EnvConfig(solver_iterations=it, solver_ls_iterations=ls, jacobian=jac)
        t = time.perf_counter()
        ep = run_fixed_episodes(pose_grid(), ids, 1, cfg, args.device, batch_worlds=len(ids), progress=False)
        dt = time.perf_counter() - t
        ref = ep if ref is None else ref
        rel = np.abs(ep["mcf"] - ref["mcf"]) / ref["mcf"]
        print(
            f"iterations {it:3d} ls {ls:2d} jacobian {jac or 'auto':6s}: {dt:6.1f} s, Mcf rel. change "
            f"median {np.median(rel):.2e} max {rel.max():.2e}, impact body agrees "
            f"{np.mean(ep['impact_body'] == ref['impact_body']):.2f}",
            flush=True,
        )


if __name__ == "__main__":
    main()
