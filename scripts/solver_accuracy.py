"""Accuracy budget of the solver settings: peak Mcf against the default (100/50 iterations) reference.

    python scripts/solver_accuracy.py [--device cpu] [--poses 48] [--moving-steps 40]

Runs the same free-fall episodes (every 13th grid pose, one episode, same keys) with several MuJoCo
solver settings (iteration caps, the Jacobian, the Newton solver's stopping tolerance) and prints,
per setting, the wall time and the relative change of each episode's Mcf and impact body against the
first (reference) setting. Then, with the arms moving (a seeded stream of uniform random actions,
as the bench's ``moving_physics_world_steps_per_s``), the mean number of solver iterations of the
last substep of each control step: what a looser tolerance saves, since the solver kernels run once
per iteration (docs/SPEED.md).
"""

import argparse
import time
from dataclasses import replace

import numpy as np

from warpfall import paper
from warpfall.sim.config import EnvConfig
from warpfall.sim.scenarios import pose_grid

SETTINGS = (  # (iterations, line-search iterations, Jacobian, tolerance; None: MuJoCo's 1e-8)
    (100, 50, None, None),
    (20, 10, None, None),
    (10, 5, None, None),
    (100, 50, "dense", None),
    (100, 50, None, 1e-6),
    (100, 50, None, 1e-5),
    (100, 50, None, 1e-4),
)


def moving_iterations(cfg: EnvConfig, worlds: int, steps: int, device: str) -> float:
    """Mean solver iterations (the last substep of each control step) over ``steps`` control steps
    of ``worlds`` worlds with the bench's moving arms
    (:func:`warpfall.study.evaluation.bench.moving_action_stream`)."""
    from warpfall.sim.env import FallEnv
    from warpfall.study.evaluation.bench import moving_action_stream

    env = FallEnv(replace(cfg, world_count=worlds), device=device)
    env.reset()
    counts = []
    for actions in moving_action_stream(env, steps):
        env.step(actions)
        counts.append(env.solver.mjw_data.solver_niter.numpy().mean())
    return float(np.mean(counts))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--poses", type=int, default=48)
    ap.add_argument("--moving-steps", type=int, default=40, help="control steps with moving arms")
    args = ap.parse_args()
    if args.poses <= 0 or args.moving_steps <= 0:
        ap.error(f"--poses and --moving-steps must be positive, got {args.poses}, {args.moving_steps}")
    from warpfall.study.protocol.episodes import (
        run_fixed_episodes,  # after the checks: --help answers at once
    )

    ids = np.arange(0, paper.GRID_POSES, 13)[: args.poses]
    ref = None
    for it, ls, jac, tol in SETTINGS:
        cfg = EnvConfig(solver_iterations=it, solver_ls_iterations=ls, jacobian=jac, solver_tolerance=tol)
        t = time.perf_counter()
        ep = run_fixed_episodes(pose_grid(), ids, 1, cfg, args.device, batch_worlds=len(ids), progress=False)
        dt = time.perf_counter() - t
        ref = ep if ref is None else ref
        rel = np.abs(ep["mcf"] - ref["mcf"]) / ref["mcf"]
        print(
            f"iterations {it:3d} ls {ls:2d} jacobian {jac or 'auto':6s} tolerance {tol or 1e-8:.0e}: "
            f"{dt:6.1f} s, Mcf rel. change median {np.median(rel):.2e} max {rel.max():.2e}, impact body "
            f"agrees {np.mean(ep['impact_body'] == ref['impact_body']):.2f}, solver iterations with the "
            f"arms moving {moving_iterations(cfg, len(ids), args.moving_steps, args.device):.2f}",
            flush=True,
        )


if __name__ == "__main__":
    main()
