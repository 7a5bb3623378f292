"""Sim-to-sim: an exported ONNX policy in MuJoCo's C simulator beside the Warp evaluation.

::

    python -m warpfall.study.evaluation.sim2sim --policy policies/single.pt --poses 25 --episodes 4 \
        --out runs/sim2sim

Free fall (zero actions) and the policy run on the same (pose, episode) start states in both
simulators: each start state is a :class:`~warpfall.sim.env.FallEnv` reset keyed as the evaluation
keys it (:func:`~warpfall.study.protocol.episodes.start_fixed_episodes`, ``pose * 20 + episode``, so that
episode ``e`` here is Table IV's episode ``e``), copied into MuJoCo C through Newton's own joint
mapping. The MuJoCo model is the MJCF that Newton builds for its solver
(:func:`warpfall.sim.mjc.build_mjcf`, checked to reload to the same model); the damage measure is
the one of :mod:`kernels.damage` in both, the contact force (Mcf) and each loaded joint's peak
|torque| (the joint overload of :mod:`~warpfall.study.evaluation.overload`). The same ONNX file
acts in both simulators (onnxruntime), so any gap is the simulators'. A ``.pt`` policy file is
exported to ONNX first; an ONNX file with a ``pose`` input (``policies/multi_deployed.onnx``) gets
the initial arm pose, ``obs[:4]`` at the start.

The poses: a seeded orthogonal array OA(25, 4, 5, 2) over the grid indices (a pair of orthogonal
5x5 Latin squares, :func:`design_poses`): every value of each pose joint appears 5 times, every
pair of values of two joints once. Fewer poses take the design's first rows.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from warpfall import paper, paths
from warpfall.committed import refuse_to_replace
from warpfall.io import atomic_write_text, check_writable_dir, file_sha256
from warpfall.sim.config import EPISODE_STATS, NUM_BASE_OBS
from warpfall.study.evaluation.sim2sim_report import OUTPUTS, summarise, write_outputs

DESIGN_SIZE = 25
KEY_EPISODES = paper.EPISODES_PER_POSE
"""Episodes per pose of the evaluation (Table IV): the start-state key is ``pose * 20 + episode``."""
SOLVER_DIFFERENCES = (
    "precision: MuJoCo C float64, MuJoCo Warp float32",
    "solver tolerance: MuJoCo C 1e-8 (Newton's MjModel), MuJoCo Warp 1e-6 (raised for float32)",
    "constraint Jacobian: MuJoCo C dense (auto, nv = 34 < 60), MuJoCo Warp sparse (Newton's auto)",
    "collision detection: MuJoCo C's narrowphase, MuJoCo Warp's (same primitives and filters)",
)
"""What differs between the two simulators beyond the model (both: Newton solver, pyramidal cone,
implicitfast, 100 / 50 iterations, impratio 1, multiccd off, 200 Hz)."""


class InputError(ValueError):
    """A bad command-line input, refused before any simulation (exit 2)."""


def design_poses(grid, count: int, seed: int) -> np.ndarray:
    """The first ``count`` of 25 grid pose ids forming an orthogonal array of strength 2.

    Row ``(r, c)`` has grid indices ``(r, c, r + c, r + 2c) mod 5`` (two orthogonal Latin
    squares), each joint's values relabelled by its own permutation from
    ``np.random.default_rng(seed)``; rows are ordered ``c``-major, so that the first 5 hold every
    value of joints 1, 3 and 4 once.
    """
    n = grid.num_values
    if n != 5:
        raise InputError(f"the design is for a 5-value grid, this grid has {n}")
    if not 1 <= count <= DESIGN_SIZE:
        raise InputError(f"--poses must be 1..{DESIGN_SIZE} (the design's size), got {count}")
    rng = np.random.default_rng(seed)
    perm = [rng.permutation(n) for _ in range(4)]
    rows = [(r, c, (r + c) % n, (r + 2 * c) % n) for c in range(n) for r in range(n)]
    idx = np.array([[perm[j][row[j]] for j in range(4)] for row in rows], np.int64)
    return grid.pose_id(idx[:count])


class OnnxActor:
    """An exported actor: ``(obs (N, 52), pose (N, 4)) -> actions (N, 14)`` with onnxruntime (one
    thread); ``needs_pose`` where the file has the deployed multi-policy's ``pose`` input."""

    def __init__(self, path: Path) -> None:
        import onnxruntime as ort

        opts = ort.SessionOptions()
        opts.intra_op_num_threads = opts.inter_op_num_threads = 1
        try:
            self.session = ort.InferenceSession(str(path), opts, providers=["CPUExecutionProvider"])
        except Exception as exc:  # onnxruntime raises its own error types on a bad file
            raise InputError(f"{path}: not a readable ONNX model ({type(exc).__name__})") from None
        inputs = {i.name: i.shape for i in self.session.get_inputs()}
        if set(inputs) not in ({"obs"}, {"obs", "pose"}) or inputs["obs"][-1] != NUM_BASE_OBS:
            raise InputError(
                f"{path}: inputs {inputs}; expected obs (N, {NUM_BASE_OBS}) and optionally pose (N, 4) "
                "(a policy with a cluster one-hot needs the cluster id, which sim-to-sim does not give)"
            )
        self.needs_pose = "pose" in inputs

    def __call__(self, obs: np.ndarray, pose: np.ndarray) -> np.ndarray:
        feed = {"obs": np.asarray(obs, np.float32)}
        if self.needs_pose:
            feed["pose"] = np.asarray(pose, np.float32)
        return self.session.run(None, feed)[0]


def prepare_policy(path: Path, out: Path) -> Path:
    """The ONNX file of ``path``: itself for ``.onnx``, else the policy file exported to
    ``out/policy.onnx`` (:func:`warpfall.ppo.export.export_onnx`); an :class:`InputError` otherwise."""
    from warpfall.ppo import CheckpointError
    from warpfall.ppo.export import export_onnx
    from warpfall.study.protocol.methods import load_actor

    if not path.is_file():
        raise InputError(f"--policy {path}: no such file")
    if path.suffix == ".onnx":
        return path
    if path.suffix != ".pt":
        raise InputError(f"--policy {path}: expected a policy file .pt or an exported .onnx")
    try:
        policy, _ = load_actor(path, "cpu", num_obs=NUM_BASE_OBS)
    except CheckpointError as exc:
        raise InputError(f"--policy: {exc}") from None
    return export_onnx(policy, out / "policy.onnx", NUM_BASE_OBS)


def check_out(out: Path, overwrite: bool) -> Path:
    """``out`` writable, and none of its outputs a committed file (unless ``overwrite``)."""
    refuse_to_replace([out / name for name in OUTPUTS], overwrite)
    return check_writable_dir(out, "--out")


def _warp_pass(env, cfg, grid, pairs, seed, actor):
    """One Warp pass over the pairs: the start states (MuJoCo coordinates, first observations, arm
    targets), the episode statistics with the joint peaks ``joint_peak (W, 20)`` [N m], and the
    actions of every control step ``(steps, W, 14)``."""
    import torch

    from warpfall.sim import mjc
    from warpfall.study.protocol.episodes import run_batch, start_fixed_episodes

    obs = start_fixed_episodes(env, grid, pairs[0], pairs[1], KEY_EPISODES, seed)
    obs0 = obs.cpu().numpy().copy()
    qpos, qvel = mjc.mujoco_start_state(env)
    coords = env.layout.coords_per_world
    target = env.control.joint_target_q.numpy().reshape(env.world_count, coords)
    start = {"obs": obs0, "qpos": qpos, "qvel": qvel, "target": target[:, list(env.layout.act_coord)].copy()}
    log = []

    def act(o):
        if actor is None:
            a = np.zeros((env.world_count, env.num_actions), np.float32)
        else:
            a = actor(o.cpu().numpy(), obs0[:, :4])
        log.append(a)
        return torch.as_tensor(a, device=env.device)

    stats = run_batch(env, cfg, obs, act)
    warp = {k: stats[:, i].astype(np.float64) for i, k in enumerate(EPISODE_STATS)}
    warp["joint_peak"] = stats[:, len(EPISODE_STATS) :].astype(np.float64)
    warp["fault"] = ~np.isfinite(np.stack([warp[k] for k in EPISODE_STATS])).all(axis=0)
    warp["time_limit"] = warp["length"] >= cfg.episode_length_s - 1e-6
    return start, warp, np.stack(log)


def _replayed(actions: np.ndarray) -> Callable[[np.ndarray], np.ndarray]:
    """``act(obs)`` that ignores ``obs`` and returns ``actions[k]`` at its k-th call (then zeros)."""
    step = iter(range(len(actions)))
    return lambda obs: actions[next(step, len(actions) - 1)] if len(actions) else np.zeros(14, np.float32)


def _mjc_pass(sim, start, actor, replay: np.ndarray | None = None):
    """The MuJoCo C episodes of every start state, as arrays of :data:`EPISODE_STATS`, ``fault``,
    ``time_limit`` and ``joint_peak (W, 20)`` [N m]; ``replay`` ``(steps, W, 14)``: Warp's actions,
    applied open loop instead of ``actor``'s."""
    rows = []
    for w in range(len(start["obs"])):
        pose = start["obs"][w : w + 1, :4]
        act = None if actor is None else (lambda o, p=pose: actor(o[None], p)[0])
        if replay is not None:
            act = _replayed(replay[:, w])
        rows.append(sim.run(start["qpos"][w], start["qvel"][w], start["target"][w], act))
    out = {k: np.array([r[k] for r in rows], np.float64) for k in (*EPISODE_STATS, "fault", "time_limit")}
    out["fault"] = out["fault"].astype(bool)
    out["joint_peak"] = np.stack([r["joint_peak"] for r in rows]).astype(np.float64)
    return out


def run(args: argparse.Namespace, onnx: Path) -> dict:
    """The whole comparison; returns what :func:`summarise` needs (and writes the MJCF)."""
    import mujoco

    from warpfall.sim import mjc
    from warpfall.sim.config import EnvConfig
    from warpfall.sim.env import FallEnv
    from warpfall.sim.scenarios import pose_grid
    from warpfall.study.protocol.episodes import episode_pairs, measure_config

    grid = pose_grid()
    pose_ids = design_poses(grid, args.poses, args.design_seed)
    pairs = episode_pairs(pose_ids, args.episodes)
    cfg = measure_config(EnvConfig(seed=args.seed), len(pairs[0]))
    t0 = time.perf_counter()
    env = FallEnv(cfg, device=args.device)
    xml_path = atomic_write_text(args.out / "miroki.xml", mjc.build_mjcf(env))
    model = mujoco.MjModel.from_xml_path(str(xml_path))
    diffs = mjc.compare_models(model, env.solver.mjw_model, cfg.physics_dt)
    if diffs:
        raise RuntimeError(f"{xml_path} does not reload to the Warp model: {'; '.join(diffs)}")
    sim = mjc.MjcFall(model, cfg, env.layout)
    actor = OnnxActor(onnx)
    result = {"pose_ids": pose_ids, "pairs": pairs, "body_names": env.layout.body_names, "passes": {}}
    wall = {}
    for name, act in (("free", None), ("policy", actor)):
        t = time.perf_counter()
        start, warp, actions = _warp_pass(env, cfg, grid, pairs, args.seed, act)
        wall[f"warp_{name}"] = time.perf_counter() - t
        print(
            f"sim2sim: Warp {name}: {len(pairs[0])} episodes in {wall[f'warp_{name}']:.0f} s", file=sys.stderr
        )
        t = time.perf_counter()
        mj = _mjc_pass(sim, start, act)
        wall[f"mjc_{name}"] = time.perf_counter() - t
        print(f"sim2sim: MuJoCo C {name}: {wall[f'mjc_{name}']:.0f} s", file=sys.stderr)
        result["passes"][name] = {"warp": warp, "mjc": mj}
    # the policy's Warp actions replayed open loop in MuJoCo C: the simulators' gap without feedback
    result["replay"] = _mjc_pass(sim, start, None, replay=actions)
    wall["total"] = time.perf_counter() - t0
    result.update(wall_s=wall, device=env.wp_device, mjcf=xml_path, mjcf_sha256=file_sha256(xml_path))
    return result


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        description="Free fall and an ONNX policy in MuJoCo C and in Newton/MuJoCo Warp, on the same start "
        "states; writes a per-pose table of Mcf, impact body and ΔM in both simulators, and their joint "
        "overload."
    )
    ap.add_argument(
        "--policy", type=Path, default=paths.POLICIES / "single.pt", help=".pt policy file or .onnx"
    )
    ap.add_argument("--poses", type=int, default=DESIGN_SIZE, help=f"poses of the design, 1..{DESIGN_SIZE}")
    ap.add_argument("--episodes", type=int, default=4, help=f"episodes per pose, 1..{KEY_EPISODES}")
    ap.add_argument("--seed", type=int, default=0, help="seed of the episodes' tilts (the evaluation's: 0)")
    ap.add_argument("--design-seed", type=int, default=0, help="seed of the pose design's permutations")
    ap.add_argument("--device", default=None, help="Warp device of the Newton run (default: cuda:0 if any)")
    ap.add_argument("--out", type=Path, default=paths.RUNS / "sim2sim")
    ap.add_argument("--overwrite", action="store_true", help="replace committed files in --out")
    args = ap.parse_args(argv)
    try:
        if not 1 <= args.episodes <= KEY_EPISODES:
            raise InputError(
                f"--episodes must be 1..{KEY_EPISODES} (the evaluation's episodes), got {args.episodes}"
            )
        from warpfall.sim.scenarios import pose_grid

        design_poses(pose_grid(), args.poses, args.design_seed)  # before the simulator loads
        from warpfall.sim.env import resolve_device

        args.device = resolve_device(args.device)
        args.out = check_out(args.out, args.overwrite)
        onnx = prepare_policy(args.policy, args.out)
        OnnxActor(onnx)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    result = run(args, onnx)
    summary = summarise(result)
    meta = {
        "policy": str(args.policy),
        "policy_sha256": file_sha256(args.policy),
        "onnx": str(onnx),
        "onnx_sha256": file_sha256(onnx),
        "mjcf": str(result["mjcf"]),
        "mjcf_sha256": result["mjcf_sha256"],
        "poses": args.poses,
        "episodes": args.episodes,
        "seed": args.seed,
        "design_seed": args.design_seed,
        "start_key": f"pose * {KEY_EPISODES} + episode",
        "solver_differences": list(SOLVER_DIFFERENCES),
        "wall_s": {k: round(v, 1) for k, v in result["wall_s"].items()},
    }
    for path in write_outputs(args.out, result, summary, meta):
        print(f"sim2sim: wrote {path}", file=sys.stderr)
    print(json.dumps(summary["overall"], indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
