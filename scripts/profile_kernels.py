"""Where a control step's time goes: time per Warp kernel, on the GPU or on the CPU device.

    python scripts/profile_kernels.py [--device cuda:0] [--worlds 4096] [--steps 5] [--gap 0.0]

CUDA: the control step runs eagerly under Warp's activity timing (``wp.timing_begin``), which
records each kernel's execution time on the GPU with CUDA events; the table ranks kernels by their
summed GPU time, and the closing lines compare the summed kernel time per substep with the wall
time of the same step replayed as a CUDA graph (their difference is what launches and gaps cost).
CPU: each launch runs synchronously, so timing ``wp.launch`` per kernel gives its cost (a proxy).
The MuJoCo contact records per world are printed too (``nacon``: what narrowphase wrote).
"""

import argparse
import time

from warpfall import paper
from warpfall.sim.config import EnvConfig
from warpfall.sim.scenarios import pose_grid, random_pose_box


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--device", default=None, help="cuda:0 (default when there is a GPU) or cpu")
    ap.add_argument(
        "--worlds", type=int, default=None, help=f"default: {paper.WORLD_COUNT} on CUDA, 256 on the CPU"
    )
    ap.add_argument("--steps", type=int, default=5, help="control steps timed (16 substeps each)")
    ap.add_argument("--gap", type=float, default=EnvConfig.contact_gap, help="EnvConfig.contact_gap [m]")
    ap.add_argument("--top", type=int, default=25)
    args = ap.parse_args()
    if args.steps <= 0 or (args.worlds is not None and args.worlds <= 0):
        ap.error(f"--steps and --worlds must be positive integers, got {args.steps}, {args.worlds}")
    import torch  # after the checks: --help and a bad value answer before torch and Warp load
    import warp as wp

    from warpfall.sim.env import FallEnv, resolve_device
    from warpfall.study.evaluation.profiling import kernel_table, kernel_times

    device = resolve_device(args.device)
    cuda = device.startswith("cuda")
    W = args.worlds or (paper.WORLD_COUNT if cuda else 256)
    gen = torch.Generator(device="cuda" if cuda else "cpu").manual_seed(0)
    acts = [torch.rand(W, 14, generator=gen, device=gen.device) * 2 - 1 for _ in range(args.steps + 3)]

    def warm_env(use_graph: bool) -> FallEnv:
        """Random 4-joint poses, three control steps taken: compiled, past the upright start."""
        env = FallEnv(EnvConfig(world_count=W, contact_gap=args.gap, use_graph=use_graph), device=device)
        env.set_pose_boxes(*random_pose_box(pose_grid(), 4), symmetric=True)
        env.reset()
        for a in acts[:3]:
            env.step(a)
        return env

    env = warm_env(use_graph=False)
    substeps = args.steps * env.cfg.substeps

    def work() -> None:
        for a in acts[3:]:
            env.step(a)

    t0 = time.perf_counter()
    times, counts = kernel_times(work, cuda)
    wall = time.perf_counter() - t0
    kernel_s = sum(times.values())
    nacon = int(env.solver.mjw_data.nacon.numpy()[0])
    print(
        f"{device} ({wp.get_device(device).name}), {W} worlds, {env.solver.mj_model.ngeom} geoms, "
        f"contact gap {args.gap} m: {args.steps} control steps eager {wall:.3f} s, {kernel_s:.3f} s in "
        f"kernels; {nacon / W:.1f} contact records per world"
    )
    lines = kernel_table(times, counts, substeps, args.top)
    lines[-1] += f" = {W * substeps / kernel_s:,.0f} world-steps/s if launches cost nothing"
    print("\n".join(lines))
    if cuda:
        graph_env = warm_env(use_graph=True)
        wp.synchronize_device(device)
        t0 = time.perf_counter()
        for a in acts[3:]:
            graph_env.step(a)
        wp.synchronize_device(device)
        g = time.perf_counter() - t0
        print(
            f"as a CUDA graph: {1000 * g / substeps:.3f} ms per substep (all of step(): graph + "
            f"episode kernels) = {W * substeps / g:,.0f} world-steps/s"
        )


if __name__ == "__main__":
    main()
