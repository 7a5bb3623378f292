"""Where a control step's time goes: wall time per Warp kernel, measured on the CPU device.

    python scripts/profile_kernels.py [--worlds 256] [--steps 5]

On the CPU each launch runs synchronously, so timing ``wp.launch`` per kernel gives its cost; the
ranking is a proxy for the GPU's (use Nsight Systems or ``wp.timing_begin`` there).
"""

import argparse
import collections
import time

import torch
import warp as wp

from warpfall.env import EnvConfig, FallEnv


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--worlds", type=int, default=256)
    ap.add_argument("--steps", type=int, default=5)
    args = ap.parse_args()
    env = FallEnv(EnvConfig(world_count=args.worlds), device="cpu")
    mm = env.solver.mj_model
    env.reset()
    acts = torch.zeros(args.worlds, 14)
    for _ in range(3):
        env.step(acts)
    times, counts = collections.defaultdict(float), collections.Counter()
    launch = wp.launch

    def timed(kernel, *a, **k):
        t = time.perf_counter()
        out = launch(kernel, *a, **k)
        key = getattr(kernel, "key", str(kernel))
        times[key] += time.perf_counter() - t
        counts[key] += 1
        return out

    wp.launch = timed
    t0 = time.perf_counter()
    for _ in range(args.steps):
        env.step(acts)
    total = time.perf_counter() - t0
    wp.launch = launch
    substeps = args.steps * env.cfg.substeps
    print(f"{args.worlds} worlds, {mm.ngeom} geoms, {args.steps} control steps: {total:.2f} s, "
          f"{sum(times.values()):.2f} s in kernels")
    for k, v in sorted(times.items(), key=lambda x: -x[1])[:20]:
        print(f"{100 * v / total:5.1f} %  {counts[k] / substeps:5.2f} per substep  {k}")


if __name__ == "__main__":
    main()
