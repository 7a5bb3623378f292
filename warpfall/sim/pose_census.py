"""Census of the start poses: does the robot start inside itself, and does it gain energy at once?

For every grid pose (symmetric, wrists at 0) and every asymmetric sample
(:func:`warpfall.sim.scenarios.asymmetric_poses`), at its grid values and at its start values
(:mod:`warpfall.sim.start_poses`), two measures:

- **penetration**: the deepest overlap of two robot geoms that the model lets collide, on the
  upright, untilted robot (:class:`~warpfall.sim.self_collision.SelfCollision`: MuJoCo's collision
  detection on the simulation's own MuJoCo model; ground contacts and filtered pairs do not count),
  and the two bodies;
- **first-step energy**: the robot's kinetic energy [J] after its first control step (16 substeps
  of 5 ms, zero actions: the start targets held) in :class:`~warpfall.sim.env.FallEnv`, with the
  evaluation's tilt of episode 0 (key ``id * 20``). A pose at rest gains almost nothing in 0.08 s
  of a fall from 0.5-2 degrees; geometry inside itself is pushed apart by the solver.

The criteria (:data:`MAX_PENETRATION`, :data:`MAX_FIRST_STEP_ENERGY`): no pair penetrates by more
than 1 mm at reset, and the energy after the first step stays below 0.5 J. ::

    python -m warpfall.sim.pose_census                  # print the census of grid and start values
    python -m warpfall.sim.pose_census --write --overwrite   # and regenerate results/pose_census.{md,json}
    python -m warpfall.sim.pose_census --propose        # the moves for MOVED_POSES_DEG (search)
    python -m warpfall.sim.pose_census --moves-table    # the table of moves in docs/POSES.md
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from warpfall import paper, paths
from warpfall.sim.self_collision import NUM_ACT, SelfCollision, symmetric_arms

MAX_PENETRATION = 1e-3
"""[m] The deepest overlap of two robot geoms a start may have."""

MAX_FIRST_STEP_ENERGY = 0.5
"""[J] The kinetic energy a start may have after its first control step."""

EVAL_EPISODES = paper.EPISODES_PER_POSE
"""Episodes per pose of the evaluation: episode 0's key is ``id * 20`` (its tilt is used here)."""

OUT = paths.RESULTS / "pose_census"


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """``(..., 3, 3)`` rotation matrices of unit quaternions ``(..., 4)`` stored ``(x, y, z, w)``."""
    x, y, z, w = np.moveaxis(np.asarray(q, np.float64), -1, 0)
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
            np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
            np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
        ],
        -2,
    )


def kinetic_energy(
    body_q: np.ndarray, body_qd: np.ndarray, mass: np.ndarray, inertia: np.ndarray
) -> np.ndarray:
    """Kinetic energy [J] of each world: ``sum_b m |v|^2 / 2 + w . (R I R^T) w / 2``.

    Args:
        body_q: ``(W, B, 7)`` body poses (position, quaternion ``x, y, z, w``), Newton's ``body_q``.
        body_qd: ``(W, B, 6)`` velocity of each body's centre of mass [m/s], then its angular
            velocity [rad/s], both in the world frame (Newton's ``body_qd``).
        mass: ``(W, B)`` [kg]; inertia: ``(W, B, 3, 3)`` about the centre of mass, body frame [kg m^2].
    """
    v, w = body_qd[..., :3].astype(np.float64), body_qd[..., 3:].astype(np.float64)
    w_body = np.einsum("...ji,...j->...i", quat_to_matrix(body_q[..., 3:]), w)  # R^T w
    rot = np.einsum("...i,...ij,...j->...", w_body, inertia.astype(np.float64), w_body)
    return 0.5 * (mass * np.sum(v * v, axis=-1) + rot).sum(axis=-1)


def first_step_energy(q14: np.ndarray, symmetric: bool, device: str = "cpu", cfg=None) -> np.ndarray:
    """``(N,)`` kinetic energy [J] of the robot after the first control step from each arm pose
    ``q14`` ``(N, 14)`` [rad], one world each in one :class:`FallEnv` (zero actions, episode 0's
    tilt of the evaluation's keys ``row * 20``); ``symmetric``: the left arm mirrors the right."""
    from dataclasses import replace

    import torch

    from warpfall.sim.config import EnvConfig
    from warpfall.sim.env import FallEnv

    q = np.asarray(q14, np.float32)
    n = len(q)
    env = FallEnv(replace(cfg or EnvConfig(), world_count=n, auto_reset=False), device=device)
    rows = np.arange(n)
    env.set_pose_boxes(q, q, choice=rows.astype(np.int32), symmetric=symmetric)
    env.set_episode_keys(rows, np.zeros(n, np.int64), EVAL_EPISODES)
    env.reset(seed=env.cfg.seed)
    env.step(torch.zeros(n, env.num_actions, device=env.device))
    nb = env.body_count
    return kinetic_energy(
        env.state_0.body_q.numpy().reshape(n, nb, 7),
        env.state_0.body_qd.numpy().reshape(n, nb, 6),
        env.model.body_mass.numpy().reshape(n, nb),
        env.model.body_inertia.numpy().reshape(n, nb, 3, 3),
    )


def census(sc: SelfCollision, q14: np.ndarray, symmetric: bool, energy: bool, device: str = "cpu") -> dict:
    """The census of arm poses ``q14`` ``(N, 14)`` [rad]: ``clearance`` [m] (< 0: penetration), the
    closest ``pair`` and, with ``energy``, ``energy`` [J] after the first control step."""
    c = sc.closest(q14)
    out = {"clearance": c.dist, "pair": np.array([c.pair(i) for i in range(len(c.dist))], dtype=object)}
    if energy:
        out["energy"] = first_step_energy(q14, symmetric, device)
    return out


def summary(result: dict) -> dict:
    """Counts of a :func:`census`: poses over 1, 10 and 50 mm of penetration, the deepest [mm], and
    (with energy) poses over 0.5, 5 and 20 J after the first step and the most [J]."""
    pen = np.maximum(-np.asarray(result["clearance"], np.float64), 0.0)
    s = {
        "poses": int(pen.size),
        "penetrating_over_1mm": int((pen > MAX_PENETRATION).sum()),
        "penetrating_over_10mm": int((pen > 0.01).sum()),
        "penetrating_over_50mm": int((pen > 0.05).sum()),
        "deepest_mm": round(float(pen.max()) * 1e3, 2),
        "smallest_clearance_mm": round(float(np.min(result["clearance"])) * 1e3, 2),
    }
    if "energy" in result:
        e = np.asarray(result["energy"])
        s |= {
            "energy_over_0.5J": int((e > MAX_FIRST_STEP_ENERGY).sum()),
            "energy_over_5J": int((e > 5.0).sum()),
            "energy_over_20J": int((e > 20.0).sum()),
            "energy_max_J": round(float(e.max()), 3),
            "energy_max_id": int(e.argmax()),
        }
    return s


DRAW_SEED = 5
"""Seed of the uniform draws of the census's training sets (``np.random.default_rng``)."""


def pose_sets(grid, lattice: bool) -> dict[str, tuple[np.ndarray, bool]]:
    """The census's pose sets ``name -> (q14, symmetric)``, 625 poses each, at the grid values
    (``lattice``: as before the colliding poses moved) or as the starts are drawn now:

    - ``grid``: the grid poses (their grid values, or their start values);
    - ``asymmetric``: the asymmetric samples (each arm at its grid pose's grid or start values);
    - ``interval_draws``: one training start per grid pose (a multi-policy member's), uniform in
      its interval box, or the first of its pool (:func:`~warpfall.sim.start_pools.pose_pool`);
    - ``range_draws``: 625 starts of the single policy, uniform over the joints' ranges, or the
      first 625 of its pool (:func:`~warpfall.sim.scenarios.random_pose_box`).
    """
    from warpfall.sim.scenarios import asymmetric_poses, random_pose_box, random_pose_range
    from warpfall.sim.start_pools import POOL_PER_POSE, pose_pool
    from warpfall.sim.start_poses import start_poses

    n = grid.num_poses
    q4 = np.asarray(grid.poses) if lattice else start_poses(grid)
    a = asymmetric_poses(grid)
    asym = np.zeros((a.num_samples, NUM_ACT))
    asym[:, 0:4], asym[:, 7:11] = q4[a.right], q4[a.left]
    if lattice:
        rng = np.random.default_rng(DRAW_SEED)
        box = np.stack([grid.interval_bounds[j, grid.indices[:, j]] for j in range(4)], axis=1)
        interval = rng.uniform(box[..., 0], box[..., 1])
        span = random_pose_range(grid, 4)
        uniform = rng.uniform(span[0], span[1], (n, 4))
    else:
        interval = pose_pool(grid, np.arange(n))[::POOL_PER_POSE]
        uniform = random_pose_box(grid, 4)[0][:n, :4]
    return {
        "grid": (symmetric_arms(q4), True),
        "asymmetric": (asym, False),
        "interval_draws": (symmetric_arms(interval), True),
        "range_draws": (symmetric_arms(uniform), True),
    }


def run(energy: bool, device: str = "cpu") -> dict:
    """Census of every pose set of :func:`pose_sets`, ``before`` (grid values, uniform draws) and
    ``after`` the colliding poses moved (start values, pooled draws)."""
    from warpfall.sim.scenarios import pose_grid

    grid, sc = pose_grid(), SelfCollision()
    out: dict = {}
    for values in ("before", "after"):
        for name, (q14, sym) in pose_sets(grid, values == "before").items():
            t0 = time.perf_counter()
            r = census(sc, q14, sym, energy, device)
            out[f"{name}/{values}"] = {**r, "q14": q14, "symmetric": sym, "wall_s": time.perf_counter() - t0}
    return out


def markdown(out: dict) -> str:
    """The census as Markdown: a summary row per set, and every grid pose that fails at its grid
    values or was moved, beside its start."""
    from warpfall.sim.scenarios import pose_grid
    from warpfall.sim.start_poses import MOVED_POSES_DEG

    lines = [
        "# Start-pose census",
        "",
        "Generated by `python -m warpfall.sim.pose_census --write --overwrite` (docs/POSES.md says what it "
        "measures).",
        "Criteria: no pair of robot geoms penetrates by more than 1 mm at reset; kinetic energy after "
        "the first control step (16 x 5 ms, zero actions, the evaluation's tilt of episode 0) below 0.5 J.",
        "",
        "| set | starts | poses | > 1 mm | > 10 mm | > 50 mm | deepest [mm] | least clearance [mm] "
        "| > 0.5 J | > 5 J | > 20 J | most [J] |",
        "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for key, r in out.items():
        s = summary(r)
        cells = [*key.split("/"), s["poses"], s["penetrating_over_1mm"], s["penetrating_over_10mm"]]
        cells += [s["penetrating_over_50mm"], f"{s['deepest_mm']:.1f}", f"{s['smallest_clearance_mm']:.1f}"]
        cells += [s.get(k, "-") for k in ("energy_over_0.5J", "energy_over_5J", "energy_over_20J")]
        cells.append(s.get("energy_max_J", "-"))
        lines.append("| " + " | ".join(str(c) for c in cells) + " |")
    grid, lat, st = pose_grid(), out["grid/before"], out["grid/after"]
    bad = np.flatnonzero(lat["clearance"] < -MAX_PENETRATION)
    ids = sorted(set(bad.tolist()) | set(MOVED_POSES_DEG))
    lines += [
        "",
        "Grid poses that penetrate at their grid values or were moved (angles in degrees; a clearance "
        "below 0 is a penetration):",
        "",
        "| pose | grid values | clearance [mm] | closest pair | energy [J] "
        "| start values | clearance [mm] | closest pair | energy [J] |",
        "|---:|---|---:|---|---:|---|---:|---|---:|",
    ]

    def cells_of(r: dict, p: int) -> list[str]:
        deg = ", ".join(f"{v:g}" for v in np.round(np.degrees(r["q14"][p, :4]), 2))
        energy = f"{r['energy'][p]:.3f}" if "energy" in r else "-"
        return [deg, f"{r['clearance'][p] * 1e3:.1f}", str(r["pair"][p]), energy]

    for p in ids:
        lines.append("| " + " | ".join([str(p), *cells_of(lat, p), *cells_of(st, p)]) + " |")
    lines.append(f"\n{grid.num_poses} grid poses; {len(MOVED_POSES_DEG)} moved.\n")
    return "\n".join(lines)


def to_json(out: dict) -> dict:
    """JSON of :func:`run`: per set its summary and per pose its joint values [deg] (the right arm's
    4, then for an asymmetric set the left arm's 4), clearance [mm], closest pair and energy [J]."""
    res = {}
    for key, r in out.items():
        cols = [0, 1, 2, 3] if r["symmetric"] else [0, 1, 2, 3, 7, 8, 9, 10]
        res[key] = {
            "summary": summary(r),
            "wall_s": round(r["wall_s"], 1),
            "q_deg": np.round(np.degrees(r["q14"][:, cols]), 3).tolist(),
            "clearance_mm": np.round(r["clearance"] * 1e3, 2).tolist(),
            "pair": list(r["pair"]),
            **({"energy_J": np.round(r["energy"], 4).tolist()} if "energy" in r else {}),
        }
    return res


def moves_markdown() -> str:
    """The Markdown table of :data:`~warpfall.sim.start_poses.MOVED_POSES_DEG` (docs/POSES.md): per
    moved pose its grid and start values [deg], the joints changed, whether it stays in its interval
    box, and its closest pair and clearance at both (why it moved, and how far it now keeps)."""
    from warpfall.sim.scenarios import pose_grid
    from warpfall.sim.start_poses import MOVED_POSES_DEG, start_poses

    grid, sc = pose_grid(), SelfCollision()
    ids = np.array(sorted(MOVED_POSES_DEG))
    before = sc.closest(symmetric_arms(grid.poses[ids]))
    starts = start_poses(grid)[ids]
    after = sc.closest(symmetric_arms(starts))
    short = [n.removeprefix("shoulder_") for n in grid.joint_names]
    lines = [
        "| pose | grid values [deg] | start values [deg] | joints changed | in its box "
        "| at the grid values: pair, clearance [mm] | at the start: pair, clearance [mm] |",
        "|---:|---|---|---|:---:|---|---|",
    ]
    for i, p in enumerate(ids):
        old, new = np.degrees(grid.poses[p]), np.asarray(MOVED_POSES_DEG[int(p)], np.float64)
        changed = ", ".join(short[j] for j in np.flatnonzero(np.abs(new - old) > 1e-9))
        in_box = "yes" if np.array_equal(grid.discretize(starts[i]), grid.indices[p]) else "no"
        lines.append(
            f"| {p} | {', '.join(f'{v:g}' for v in np.round(old, 2))} | {', '.join(f'{v:g}' for v in new)} "
            f"| {changed} | {in_box} | {before.pair(i)}, {before.dist[i] * 1e3:.1f} "
            f"| {after.pair(i)}, {after.dist[i] * 1e3:.1f} |"
        )
    return "\n".join(lines)


def propose(in_box_first: bool = True) -> str:
    """The moves of every grid pose closer than the clearance to itself, as lines of the table."""
    from warpfall.sim.pose_search import propose_moves
    from warpfall.sim.scenarios import pose_grid

    lines = []
    for m in propose_moves(SelfCollision(), pose_grid(), in_box_first=in_box_first):
        new = ", ".join(f"{v:g}" for v in m.new_deg)
        lines.append(
            f"    {m.pose_id}: ({new}),  # joints {m.joints}, in box {m.in_box}, "
            f"{m.clearance_before * 1e3:.1f} -> {m.clearance_after * 1e3:.1f} mm"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--write", action="store_true", help=f"write {OUT}.md and .json")
    ap.add_argument(
        "--out", type=Path, default=OUT, help="file stem of --write (default results/pose_census)"
    )
    ap.add_argument("--no-energy", action="store_true", help="penetration only (no FallEnv)")
    ap.add_argument("--device", default="cpu", help="Warp device of the first-step energy (default cpu)")
    ap.add_argument("--propose", action="store_true", help="search the moves of the colliding grid poses")
    ap.add_argument("--no-box-first", action="store_true", help="--propose without the in-box rule")
    ap.add_argument("--moves-table", action="store_true", help="the Markdown table of docs/POSES.md")
    ap.add_argument("--overwrite", action="store_true", help="with --write: replace the committed files")
    args = ap.parse_args(argv)
    if args.write:  # before the census, not after it
        from warpfall.committed import CommittedFileError, refuse_to_replace

        try:
            refuse_to_replace(
                [args.out.with_suffix(".md"), args.out.with_suffix(".json")],
                args.overwrite,
                "write them elsewhere with --out runs/pose_census",
            )
        except CommittedFileError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
    if args.propose:
        print(propose(not args.no_box_first))
        return 0
    if args.moves_table:
        print(moves_markdown())
        return 0
    out = run(not args.no_energy, args.device)
    md = markdown(out)
    print(md)
    if args.write:
        from warpfall.io import atomic_write_text
        from warpfall.provenance import provenance
        from warpfall.sim import robot

        atomic_write_text(args.out.with_suffix(".md"), md)
        meta = provenance(args.device, model_id=robot.model_id())
        text = json.dumps({"meta": meta, **to_json(out)}) + "\n"
        atomic_write_text(args.out.with_suffix(".json"), text)
        print(f"wrote {args.out.with_suffix('.md')} and .json")
    return 0


if __name__ == "__main__":
    sys.exit(main())
