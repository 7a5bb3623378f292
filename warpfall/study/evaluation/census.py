"""Census of what moving arms add to MuJoCo Warp's work: constraint rows, contacts and kernel time.

    python -m warpfall.study.evaluation.census --device cuda:0 --worlds 4096 --steps 8 --actions all

The evaluation's episodes (the 625 grid poses, exact values, world ``w`` at pose ``w mod 625``,
keyed as :mod:`warpfall.study.protocol.episodes` keys them) run once per action kind: ``still`` (zero
speed, the targets held: free fall), ``random`` (uniform in [-1, 1], the bench's moving arms) and
``policy`` (a committed actor, deterministic). Every ``--every``-th control step, ``--steps`` times,
the step runs eagerly and MuJoCo Warp's data (``env.solver.mjw_data``) is read after its last
substep (``--substeps``: after each of its 16): per world the constraint rows by
``mujoco.mjtConstraint`` kind (contact rows split into ground and self-collision), the contact
records by body pair and pair class, and the solver's Newton iterations. Distributions are over
world-samples (mean, p50, p90, p99, max); the largest world sets the launch size, so it is set
against ``njmax`` (rows per world) and ``naconmax`` (contacts of all worlds). The steps in between
run as the training runs them (a CUDA graph on a GPU) and are timed. On CUDA one more eager
control step per kind is profiled per kernel (:func:`warpfall.study.evaluation.profiling.kernel_times`).

Writes ``census.json`` and ``census.md`` under ``--out``. JSON keys: ``provenance``, ``config``
(worlds, steps, every, substeps, actions, policy, seed, njmax, naconmax, nconmax), ``kinds``
(per action kind: ``samples``, ``rows``, ``contacts``, ``solver_iterations``, ``largest_world``,
``pairs``, ``series``, ``step_s``, ``step_mode``, ``world_steps_per_s``, ``profile``) and
``added`` (random and policy minus still). Each ``series`` entry (one per sample) carries
``step_ms``, the median time of the timed steps just before it: the step's cost by phase of the
fall (upright, impact, lying), which the median over all steps hides.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from warpfall import paper, paths, provenance
from warpfall.io import atomic_write_text, check_writable_dir, file_sha256
from warpfall.sim import robot
from warpfall.sim.config import NUM_BASE_OBS, EnvConfig
from warpfall.sim.pair_classes import SELF_CLASSES, pair_class
from warpfall.sim.scenarios import pose_grid
from warpfall.study.evaluation.bench import moving_action_stream
from warpfall.study.evaluation.census_report import added, census_markdown

if TYPE_CHECKING:
    from warpfall.sim.env import FallEnv

KINDS = ("still", "random", "policy")
STATS = ("mean", "p50", "p90", "p99", "max")
CONSTRAINTS = dict(
    enumerate(
        (
            "equality",
            "friction_dof",
            "friction_tendon",
            "limit_joint",
            "limit_tendon",
            "contact_frictionless",
            "contact_pyramidal",
            "contact_elliptic",
        )
    )
)
"""``efc.type`` code -> name: ``mujoco.mjtConstraint`` written out, so that the command line answers
before MuJoCo loads (``tests/study/test_census.py`` holds it equal to MuJoCo's)."""
CONTACT_TYPES = tuple(c for c, n in CONSTRAINTS.items() if n.startswith("contact_"))
CLASSES = ("ground", *SELF_CLASSES)
DEFAULT_POLICY = paths.POLICIES / "single.pt"


@dataclass
class Sample:
    """MuJoCo Warp's constraint and contact arrays of one moment, on the host.

    ``efc_type``/``efc_id`` ``(W, njmax)`` hold valid rows below ``nefc[w]``; the contact arrays
    hold the first ``nacon`` records of all worlds; ``contact_efc`` is each record's first row
    (-1: not in the solve); ``niter`` the Newton iterations of each world's last solve."""

    nefc: np.ndarray
    efc_type: np.ndarray
    efc_id: np.ndarray
    contact_geom: np.ndarray
    contact_world: np.ndarray
    contact_dist: np.ndarray
    contact_efc: np.ndarray
    niter: np.ndarray

    @property
    def nacon(self) -> int:
        return int(self.contact_world.size)


def read_sample(env: FallEnv) -> Sample:
    """The current :class:`Sample` of ``env``'s solver (device-to-host copies of the used parts)."""
    d = env.solver.mjw_data
    n = int(d.nacon.numpy()[0])
    c = d.contact
    return Sample(
        d.nefc.numpy(),
        d.efc.type.numpy(),
        d.efc.id.numpy(),
        c.geom[:n].numpy().reshape(n, 2),
        c.worldid[:n].numpy(),
        c.dist[:n].numpy(),
        c.efc_address[:n].numpy()[:, 0],
        d.solver_niter.numpy(),
    )


def _link_name(mj_name: str | None) -> str:
    """The robot link of a MuJoCo body name (``_miroki_l_hand`` -> ``l_hand``; the world: ground)."""
    for link in sorted((lk.name for lk in robot.LINKS), key=len, reverse=True):
        if mj_name == link or (mj_name or "").endswith("_" + link):
            return link
    return "ground"


@dataclass(frozen=True)
class GeomTable:
    """Per geom of one world's MuJoCo model: its body's link name, and the class of every geom pair."""

    body: tuple[str, ...]
    pair_class: np.ndarray  # (ngeom, ngeom) index into CLASSES

    def pair_name(self, g0: int, g1: int) -> str:
        a, b = sorted((self.body[g0], self.body[g1]), key=lambda n: (n != "ground", n))
        return f"{a} / {b}"


def geom_table(mj_model) -> GeomTable:
    """:class:`GeomTable` of the solver's MuJoCo model (one world), from ``geom_bodyid`` and names."""
    import mujoco

    bodies = [
        _link_name(mujoco.mj_id2name(mj_model, mujoco.mjtObj.mjOBJ_BODY, b)) for b in range(mj_model.nbody)
    ]
    bid = np.asarray(mj_model.geom_bodyid)
    parent = np.asarray(mj_model.body_parentid)
    n = mj_model.ngeom
    cls = np.zeros((n, n), np.int32)
    for i in range(n):
        for j in range(n):
            a, b = int(bid[i]), int(bid[j])
            if bodies[a] == "ground" or bodies[b] == "ground":
                continue
            adjacent = parent[a] == b or parent[b] == a
            cls[i, j] = CLASSES.index(pair_class(bodies[a], bodies[b], adjacent))
    return GeomTable(tuple(bodies[b] for b in bid), cls)


def count_sample(s: Sample, table: GeomTable) -> tuple[dict[str, np.ndarray], dict[str, tuple]]:
    """Per-world counts of one sample, ``(W,)`` int arrays by name, and per body pair the records of
    each world.

    Names: ``rows`` (``nefc``), ``rows_<constraint>`` for every :data:`CONSTRAINTS` kind,
    ``rows_contact_ground``/``rows_contact_self``; ``contacts`` (records), ``contacts_solved``
    (with rows), ``contacts_apart`` (detected at a distance > 0), ``contacts_self`` and
    ``contacts_<class>`` for every :data:`CLASSES`; ``iterations``. Pairs: ``"ground / l_hand"``
    -> ``(class, (W,) records)``."""
    W, njmax = s.efc_type.shape
    valid = np.arange(njmax)[None, :] < s.nefc[:, None]
    out = {"rows": s.nefc.astype(np.int64)}
    for code, name in CONSTRAINTS.items():
        out[f"rows_{name}"] = ((s.efc_type == code) & valid).sum(axis=1)
    g0, g1 = s.contact_geom[:, 0], s.contact_geom[:, 1]
    cls = table.pair_class[g0, g1] if s.nacon else np.zeros(0, np.int32)
    is_contact = np.isin(s.efc_type, CONTACT_TYPES) & valid
    ground_row = np.zeros_like(is_contact)
    if s.nacon:
        ground_row[is_contact] = cls[np.clip(s.efc_id[is_contact], 0, s.nacon - 1)] == 0
    out["rows_contact_ground"] = ground_row.sum(axis=1)
    out["rows_contact_self"] = is_contact.sum(axis=1) - out["rows_contact_ground"]

    def per_world(mask: np.ndarray) -> np.ndarray:
        return np.bincount(s.contact_world[mask], minlength=W)[:W]

    out["contacts"] = per_world(np.ones(s.nacon, bool))
    out["contacts_solved"] = per_world(s.contact_efc >= 0)
    out["contacts_apart"] = per_world(s.contact_dist > 0)
    for k, name in enumerate(CLASSES):
        out[f"contacts_{name}"] = per_world(cls == k)
    out["contacts_self"] = out["contacts"] - out["contacts_ground"]
    out["iterations"] = s.niter.astype(np.int64)
    pairs: dict[str, tuple[str, np.ndarray]] = {}
    lo, hi = np.minimum(g0, g1), np.maximum(g0, g1)
    keys, inverse = np.unique(lo * 10_000 + hi, return_inverse=True)
    found = np.bincount(inverse * W + s.contact_world, minlength=keys.size * W).reshape(keys.size, W)
    for key, per_pair in zip(keys, found, strict=True):
        a, b = divmod(int(key), 10_000)
        name = table.pair_name(a, b)
        pairs[name] = (
            CLASSES[table.pair_class[a, b]],
            per_pair + pairs[name][1] if name in pairs else per_pair,
        )
    return out, pairs


def distribution(values: np.ndarray) -> dict[str, float]:
    """:data:`STATS` of ``values`` (all world-samples)."""
    v = np.asarray(values, np.float64).ravel()
    p50, p90, p99 = np.percentile(v, [50, 90, 99])
    return {
        "mean": float(v.mean()),
        "p50": float(p50),
        "p90": float(p90),
        "p99": float(p99),
        "max": float(v.max()),
    }


class Tally:
    """Accumulates :func:`count_sample` over the samples of one action kind."""

    def __init__(self, table: GeomTable, physics_dt: float):
        self.table, self.dt = table, physics_dt
        self.counts: dict[str, list[np.ndarray]] = {}
        self.pairs: dict[str, list] = {}  # name -> [records, world-samples with it, max in a world, class]
        self.series: list[dict] = []
        self.samples = 0

    def add(self, s: Sample, substep: int) -> None:
        """Count sample ``s``, taken after physics substep ``substep`` of the episode (0-based)."""
        counts, pairs = count_sample(s, self.table)
        for k, v in counts.items():
            self.counts.setdefault(k, []).append(v)
        for name, (cls, per_world) in pairs.items():
            p = self.pairs.setdefault(name, [0, 0, 0, cls])
            p[0] += int(per_world.sum())
            p[1] += int((per_world > 0).sum())
            p[2] = max(p[2], int(per_world.max()))
        self.samples += 1
        self.series.append(
            {
                "t": round((substep + 1) * self.dt, 6),
                "rows_mean": float(counts["rows"].mean()),
                "rows_max": int(counts["rows"].max()),
                "contacts_mean": float(counts["contacts"].mean()),
                "contacts_max": int(counts["contacts"].max()),
                "nacon": s.nacon,
                "iterations_max": int(counts["iterations"].max()),
            }
        )

    def summary(self, njmax: int, naconmax: int) -> dict:
        """The kind's JSON record (less its timings): distributions, the largest world, the pairs."""
        stack = {k: np.stack(v) for k, v in self.counts.items()}  # (samples, W)
        rows = {"total": distribution(stack["rows"])}
        for name in CONSTRAINTS.values():
            rows[name] = distribution(stack[f"rows_{name}"])
        rows["contact_ground"] = distribution(stack["rows_contact_ground"])
        rows["contact_self"] = distribution(stack["rows_contact_self"])
        contacts = {
            k: distribution(stack[f"contacts_{k}"]) for k in ("solved", "ground", "self", *SELF_CLASSES)
        }
        contacts = {"total": distribution(stack["contacts"]), **contacts}
        W = stack["rows"].shape[1]
        ws = self.samples * W
        pairs = [
            {
                "pair": n,
                "class": p[3],
                "per_world": p[0] / ws,
                "share_of_worlds": p[1] / ws,
                "max_in_world": p[2],
            }
            for n, p in sorted(self.pairs.items(), key=lambda x: -x[1][0])
        ]
        nacon = max(e["nacon"] for e in self.series)
        largest = {
            "rows": int(stack["rows"].max()),
            "rows_of_njmax": float(stack["rows"].max() / njmax),
            "rows_mean_of_sample_max": float(stack["rows"].max(axis=1).mean()),
            "contacts": int(stack["contacts"].max()),
            "contacts_all_worlds": int(nacon),
            "contacts_of_naconmax": float(nacon / naconmax),
        }
        return {
            "samples": self.samples,
            "rows": rows,
            "contacts": contacts,
            "solver_iterations": distribution(stack["iterations"]),
            "largest_world": largest,
            "pairs": pairs,
            "series": self.series,
        }


def episode_worlds(world_count: int, num_poses: int) -> tuple[np.ndarray, np.ndarray, int]:
    """Pose and episode index of every world, and the episodes per pose: world ``w`` at pose ``w mod
    P``, episode ``w div P``; fewer worlds than poses spread over the grid (0, ..., P-1)."""
    if world_count >= num_poses:
        w = np.arange(world_count)
        return w % num_poses, w // num_poses, -(-world_count // num_poses)
    poses = np.round(np.linspace(0, num_poses - 1, world_count)).astype(np.int64)
    return poses, np.zeros(world_count, np.int64), 1


def _sync(env: FallEnv) -> None:
    import torch

    if env.device.type == "cuda":
        torch.cuda.synchronize(env.device)


def run_kind(env: FallEnv, act, steps: int, every: int, substeps: bool, profile: bool) -> dict:
    """One action kind from the episodes' start: ``steps * every`` control steps, of which every
    ``every``-th is sampled (eagerly), the others timed; then, with ``profile``, one eager step under
    :func:`kernel_times`. ``act(obs, i)`` gives the actions of control step ``i``."""
    import torch

    from warpfall.study.evaluation.profiling import kernel_times
    from warpfall.study.protocol.episodes import start_fixed_episodes

    grid = pose_grid()
    poses, episodes, per_pose = episode_worlds(env.world_count, grid.num_poses)
    obs = start_fixed_episodes(env, grid, poses, episodes, per_pose, env.cfg.seed)
    table = geom_table(env.solver.mj_model)
    tally = Tally(table, env.cfg.physics_dt)
    S = env.cfg.substeps
    times = []
    for i in range(steps * every):
        with torch.inference_mode():
            actions = act(obs, i)
        if i % every == every - 1:

            def sample(env_, k, i=i):
                if substeps or k == S - 1:
                    tally.add(read_sample(env_), i * S + k)

            obs = env.step(actions, on_substep=sample)[0]
            window = times[len(times) - (every - 1) :] if every > 1 else []
            for entry in tally.series[len(tally.series) - (S if substeps else 1) :]:
                # the phase of the fall: the timed steps just before this sample (the first window
                # holds the episode's first step, its launch set-up included)
                entry["step_ms"] = 1000 * statistics.median(window) if window else None
        else:
            _sync(env)
            t0 = time.perf_counter()
            obs = env.step(actions)[0]
            _sync(env)
            times.append(time.perf_counter() - t0)
    d = env.solver.mjw_data
    out = tally.summary(int(d.njmax), int(d.naconmax))
    step_s = statistics.median(times) if times else None
    cuda = env.device.type == "cuda"
    out["step_s"] = step_s
    out["step_mode"] = ("cuda graph" if cuda and env.cfg.use_graph else "eager") + f" ({env.wp_device})"
    out["world_steps_per_s"] = env.world_count * S / step_s if step_s else None
    out["profile"] = None
    if profile:
        with torch.inference_mode():
            actions = act(obs, steps * every)
        kt, kc = kernel_times(lambda: env.step(actions, on_substep=lambda e, k: None), cuda)
        ranked = sorted(kt, key=lambda k: -kt[k])
        out["profile"] = {
            "kernel_ms": 1000 * sum(kt.values()),
            "launches": int(sum(kc.values())),
            "kernels": [{"name": k, "ms": 1000 * kt[k], "launches": int(kc[k])} for k in ranked],
        }
    return out


def actions_of(kind: str, env: FallEnv, n: int, actor=None, seed: int = 0):
    """``act(obs, i)`` for ``kind``: zeros, the bench's random stream (``n`` steps), or ``actor(obs)``."""
    import torch

    if kind == "still":
        zero = torch.zeros(env.world_count, env.num_actions, device=env.device)
        return lambda obs, i: zero
    if kind == "random":
        stream = moving_action_stream(env, n, seed)
        return lambda obs, i: stream[i]
    if actor is None:
        raise ValueError("the policy kind needs an actor (--policy)")
    return lambda obs, i: actor(obs)


def run_census(
    env: FallEnv,
    kinds: tuple[str, ...],
    steps: int,
    every: int = 4,
    substeps: bool = False,
    actor=None,
    profile: bool | None = None,
    seed: int = 0,
) -> dict:
    """The census of ``kinds`` on ``env`` (built with :func:`census_env`): ``{"kinds": ...,
    "added": ...}``. ``profile`` defaults to CUDA only. A first eager and a first graph step compile
    the kernels and capture the graph before anything is timed."""
    import torch

    if steps < 1 or every < 1:
        raise ValueError(f"steps and every must be >= 1, got {steps}, {every}")
    cuda = env.device.type == "cuda"
    profile = cuda if profile is None else profile
    zero = torch.zeros(env.world_count, env.num_actions, device=env.device)
    env.reset()
    env.step(zero, on_substep=lambda e, k: None)
    env.step(zero)
    out = {}
    for kind in kinds:
        act = actions_of(kind, env, steps * every + 1, actor, seed)
        out[kind] = run_kind(env, act, steps, every, substeps, profile)
    return {"kinds": out, "added": added(out)}


def census_env(world_count: int, device: str | None) -> FallEnv:
    """The evaluation's environment (:func:`~warpfall.study.protocol.episodes.measure_config` of the
    default config) with ``world_count`` worlds."""
    from warpfall.sim.env import FallEnv
    from warpfall.study.protocol.episodes import measure_config

    return FallEnv(measure_config(EnvConfig(), world_count), device=device)


def parse_actions(values: list[str] | None) -> tuple[str, ...]:
    """``--actions`` values (repeatable, comma-separated, or ``all``) in :data:`KINDS` order."""
    chosen = {a for v in values or ["all"] for a in v.split(",") if a}
    if "all" in chosen:
        chosen = set(KINDS)
    bad = chosen - set(KINDS)
    if bad or not chosen:
        raise ValueError(f"--actions takes {', '.join(KINDS)} or all, got {sorted(bad) or values}")
    return tuple(k for k in KINDS if k in chosen)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--device", default=None, help="cuda:0 (default where there is a GPU) or cpu")
    ap.add_argument("--worlds", type=int, default=paper.WORLD_COUNT)
    ap.add_argument("--steps", type=int, default=8, help="control steps sampled per action kind")
    ap.add_argument("--every", type=int, default=4, help="sample every N-th control step (spans the fall)")
    ap.add_argument("--substeps", action="store_true", help="sample after each of the 16 substeps")
    ap.add_argument("--actions", action="append", help="still, random, policy, or all (repeatable)")
    ap.add_argument("--policy", type=Path, default=DEFAULT_POLICY, help="actor of the policy kind")
    ap.add_argument("--seed", type=int, default=0, help="seed of the random actions")
    ap.add_argument("--no-profile", action="store_true", help="skip the per-kernel profile on CUDA")
    ap.add_argument("--out", type=Path, default=paths.RUNS / "census")
    args = ap.parse_args(argv)
    try:
        kinds = parse_actions(args.actions)
        if args.worlds < 1:
            raise ValueError(f"--worlds must be >= 1, got {args.worlds}")
        for name in ("steps", "every"):
            if getattr(args, name) < 1:
                raise ValueError(f"--{name} must be >= 1, got {getattr(args, name)}")
        check_writable_dir(args.out, "--out")
        from warpfall.sim.env import resolve_device

        device = resolve_device(args.device)
        actor = None
        if "policy" in kinds:
            from warpfall.study.protocol.methods import load_actor

            actor = load_actor(args.policy, device, num_obs=NUM_BASE_OBS)[0]
    except Exception as exc:  # a bad option or policy file: say so, no traceback
        print(f"census: {exc}", file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    env = census_env(args.worlds, device)
    built = time.perf_counter() - t0
    cuda = env.device.type == "cuda"
    result = run_census(
        env, kinds, args.steps, args.every, args.substeps, actor, cuda and not args.no_profile, args.seed
    )
    d = env.solver.mjw_data
    result = {
        "provenance": provenance.provenance(device),
        "config": {
            "worlds": args.worlds,
            "steps": args.steps,
            "every": args.every,
            "substeps": args.substeps,
            "actions": list(kinds),
            "policy": str(args.policy) if "policy" in kinds else None,
            "policy_sha256": file_sha256(args.policy) if "policy" in kinds else None,
            "seed": args.seed,
            "njmax": int(d.njmax),
            "njmax_config": env.cfg.njmax,
            "naconmax": int(d.naconmax),
            "nconmax_config": env.cfg.nconmax,
            "physics_dt": env.cfg.physics_dt,
            "control_substeps": env.cfg.substeps,
        },
        **result,
        "seconds": {"build": built, "census": time.perf_counter() - t0 - built},
    }
    if not cuda:
        result["profile_note"] = "no per-kernel profile on the CPU: run on CUDA for kernel times"
    out = Path(args.out)
    atomic_write_text(out / "census.json", json.dumps(result, indent=1) + "\n")
    atomic_write_text(out / "census.md", census_markdown(result))
    print(f"census: {out / 'census.md'} ({result['seconds']['census']:.1f} s after a {built:.1f} s build)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
