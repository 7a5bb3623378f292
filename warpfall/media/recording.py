"""Record one evaluation episode at physics rate: body poses, joint coordinates and contact forces.

:func:`record_episode` replays exactly one (pose, episode) pair of the evaluation protocol
(:mod:`warpfall.study.protocol.episodes`): one world, the grid pose as the only box, the random stream keyed
``pose * episodes + episode`` with the evaluation's seed, and the same actor (free fall, a policy
file, or the multi-policy folder routed by cluster label, built by :mod:`warpfall.study.evaluation.run`).
Every physics substep (200 Hz) it keeps

* ``body_q``: each body's world transform, Newton/Warp layout ``(px, py, pz, qx, qy, qz, qw)``,
* ``joint_q``: the world's joint coordinates (what a renderer poses the model from),
* ``contact_fz``: the vertical ground contact force on each body [N] (``FallEnv.contact_forces``),

plus the state at ``t = 0`` (after the reset) and the episode statistics the tables count (Mcf,
its body and time). A :class:`Recording` is saved to / loaded from one ``.npz``.

The recording runs on any Warp device; the committed tables were made on CUDA, so a CPU
recording of the same key may differ slightly in its numbers (the fall is chaotic at impact).
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from warpfall import paper, paths
from warpfall.sim import robot
from warpfall.sim.start_poses import start_poses

RESULTS = paths.RESULTS
POLICIES = paths.POLICIES
FREE_FALL = "free fall"


def table_episodes(
    meta_path: Path = RESULTS / "table_iv.meta.json", default: int = paper.EPISODES_PER_POSE
) -> int:
    """Episodes per pose of the committed Table IV evaluation (its meta file), else ``default``.

    The random key of an episode is ``pose * episodes + episode``: a recording reproduces a fall of
    the table only with the table's episode count.
    """
    try:
        return int(json.loads(Path(meta_path).read_text())["episodes"])
    except (OSError, KeyError, ValueError, TypeError):
        return default


@dataclass
class Recording:
    """One recorded episode of one world, sampled every physics substep (``T`` samples).

    ``times`` ``(T,)`` [s] (0 = the reset state), ``body_q`` ``(T, B, 7)`` (p, q xyzw, world frame),
    ``joint_q`` ``(T, C)``, ``contact_fz`` ``(T, B)`` [N] (signed, ground on body), ``body_names``
    ``(B,)`` in Newton order; ``stats`` holds the episode statistics (``mcf`` [N], ``impact_body``,
    ``impact_time`` [s], ``length`` [s], ``r_eb``, ``r_ej``, ``finished``) and ``meta`` what was
    recorded (pose, episode, seed, episodes, method, device, model id).
    """

    times: np.ndarray
    body_q: np.ndarray
    joint_q: np.ndarray
    contact_fz: np.ndarray
    body_names: tuple[str, ...]
    stats: dict = field(default_factory=dict)
    meta: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.times = np.asarray(self.times, np.float64)
        self.body_q = np.asarray(self.body_q, np.float32)
        self.joint_q = np.asarray(self.joint_q, np.float32)
        self.contact_fz = np.asarray(self.contact_fz, np.float32)
        self.body_names = tuple(str(n) for n in self.body_names)
        T, B = len(self.times), len(self.body_names)
        if self.body_q.shape != (T, B, 7) or self.contact_fz.shape != (T, B) or self.joint_q.shape[0] != T:
            raise ValueError(
                f"inconsistent recording: times {self.times.shape}, body_q {self.body_q.shape}, "
                f"joint_q {self.joint_q.shape}, contact_fz {self.contact_fz.shape}, {B} names"
            )

    @property
    def dt(self) -> float:
        return float(self.times[1] - self.times[0]) if len(self.times) > 1 else 0.0

    @property
    def duration(self) -> float:
        return float(self.times[-1])

    @property
    def label(self) -> str:
        return str(self.meta.get("method_name") or FREE_FALL)

    def damage_mask(self) -> np.ndarray:
        """Bodies whose contact counts as damage (all but the ball, as in ``FallEnv``)."""
        return np.array([n != "ball" for n in self.body_names])

    def max_fz(self) -> np.ndarray:
        """``max_b |cf_bz|`` over the damage bodies per sample ``(T,)`` [N]: the curve Mcf maximises."""
        return np.abs(self.contact_fz[:, self.damage_mask()]).max(axis=1)

    def impact_body_name(self) -> str:
        b = int(self.stats.get("impact_body", -1))
        return self.body_names[b] if 0 <= b < len(self.body_names) and self.stats.get("mcf", 0) > 0 else "-"

    def index_at(self, t: float) -> int:
        """The last sample at or before time ``t`` (clamped to the recording)."""
        return int(np.clip(np.searchsorted(self.times, t + 1e-9, side="right") - 1, 0, len(self.times) - 1))

    def save(self, path: str | os.PathLike[str]) -> Path:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f".{path.name}.tmp.npz")
        np.savez_compressed(
            tmp,
            times=self.times,
            body_q=self.body_q,
            joint_q=self.joint_q,
            contact_fz=self.contact_fz,
            body_names=np.array(self.body_names),
            stats=json.dumps(self.stats),
            meta=json.dumps(self.meta),
        )
        tmp.replace(path)
        return path

    @staticmethod
    def load(path: str | os.PathLike[str]) -> Recording:
        with np.load(Path(path), allow_pickle=False) as z:
            return Recording(
                z["times"],
                z["body_q"],
                z["joint_q"],
                z["contact_fz"],
                tuple(z["body_names"].tolist()),
                json.loads(str(z["stats"])),
                json.loads(str(z["meta"])),
            )


def find_method(method: str | os.PathLike[str] | None, device: str, clustering_path: Path | None = None):
    """The evaluation's :class:`~warpfall.study.protocol.methods.Method` for a policy file or multi-policy
    folder, and the clustering it was built with: ``(method, clustering)``.

    ``None`` (or ``"free"``) is free fall: ``(None, None)``. Relative paths are also looked up
    under ``policies/`` and the repository. The clustering (``results/clusters.json``) is loaded when
    the file exists or the method needs it (routing, or a cluster one-hot in the observation).
    """
    if method is None or str(method) in ("free", "free_fall", FREE_FALL):
        return None, None
    from warpfall.sim.scenarios import pose_grid
    from warpfall.study.clustering import load_clustering
    from warpfall.study.evaluation.run import load_method, paper_method_name

    path = Path(method)
    for base in (POLICIES, paths.ROOT):  # "multi", "policies/multi" from anywhere
        if not path.exists() and (base / path).exists():
            path = base / path
    if not path.exists():
        raise FileNotFoundError(f"method {method}: no such policy file or multi-policy folder")
    clustering = None
    cpath = Path(clustering_path) if clustering_path is not None else RESULTS / "clusters.json"
    if path.is_dir() or cpath.is_file():
        clustering = load_clustering(cpath, expected_model_id=robot.model_id(), expected_grid=pose_grid())
    return load_method(paper_method_name(path), path, device, clustering), clustering


def record_episode(
    pose_id: int,
    episode: int = 0,
    seed: int = 0,
    method: str | os.PathLike[str] | None = None,
    device: str = "cpu",
    episodes: int | None = None,
    max_time: float | None = None,
    clustering_path: Path | None = None,
    cfg=None,
) -> Recording:
    """Run episode ``episode`` of grid pose ``pose_id`` as the evaluation does, and record it.

    ``method``: ``None`` for free fall, a policy file or a multi-policy folder (relative paths are
    also looked up under ``policies/`` and the repository). ``episodes``: the evaluation's episodes
    per pose, which fixes the random key (default: the committed Table IV's, :func:`table_episodes`).
    ``max_time`` [s] stops early (then ``stats["finished"]`` is false and the statistics are partial).
    """
    import torch

    from warpfall.sim.config import EPISODE_STATS, EnvConfig
    from warpfall.sim.env import FallEnv
    from warpfall.sim.scenarios import pose_grid
    from warpfall.study.protocol.episodes import measure_config, start_fixed_episodes, step_limit

    grid = pose_grid()
    if not 0 <= int(pose_id) < grid.num_poses:
        raise ValueError(f"pose id must be in [0, {grid.num_poses - 1}], got {pose_id}")
    episodes = table_episodes() if episodes is None else int(episodes)
    if not 0 <= int(episode) < episodes:
        raise ValueError(f"episode must be in [0, {episodes - 1}] (episodes per pose: {episodes})")
    m, clustering = find_method(method, device, clustering_path)
    cfg = replace(
        measure_config(cfg or EnvConfig(), 1),
        seed=int(seed),
        num_clusters=m.num_clusters if m is not None else 0,
    )
    env = FallEnv(cfg, device=device)
    if m is not None and m.num_clusters:  # single_method checked that the clustering has this k
        labels = (
            m.cluster_labels if m.cluster_labels is not None else clustering.result(m.num_clusters).labels
        )
        env.set_cluster_lookup(grid.values, labels)
    poses = np.array([pose_id], np.int64)
    obs = start_fixed_episodes(
        env, grid, poses, np.array([int(episode)]), episodes, cfg.seed, None if m is None else m.on_batch
    )
    C = env.layout.coords_per_world
    times, body_q, joint_q, fz = [], [], [], []

    def capture(e: FallEnv, k: int | None = None) -> None:
        times.append(len(times) * cfg.physics_dt)
        body_q.append(e.state_0.body_q.numpy().reshape(-1, 7).copy())
        joint_q.append(e.state_0.joint_q.numpy()[:C].copy())
        fz.append(
            e.contact_forces()[0, :, 2].cpu().numpy().copy()
            if k is not None
            else np.zeros(e.body_count, np.float32)
        )

    capture(env)
    pose_t = torch.as_tensor(poses, device=env.device)
    zero = torch.zeros(1, env.num_actions, device=env.device)
    max_steps = step_limit(cfg)
    if max_time is not None:
        max_steps = min(max_steps, max(1, int(np.ceil(max_time / cfg.control_dt))))
    stats = {k: float("nan") for k in EPISODE_STATS}
    finished = False
    for _ in range(max_steps):
        with torch.inference_mode():
            act = zero if m is None else m.act(obs, pose_t)
        obs, _, done, _, _ = env.step(act, on_substep=capture)
        if bool(done[0]):
            finished = True
            stats = {k: float(env.episode_stats[0, i]) for i, k in enumerate(EPISODE_STATS)}
            break
    if not finished:  # partial statistics of the running episode
        stats.update({k: float(v[0]) for k, v in env.running_stats().items()}, length=times[-1])
    stats["impact_body"] = int(stats["impact_body"])
    stats["finished"] = finished
    meta = {
        "pose_id": int(pose_id),
        "episode": int(episode),
        "seed": int(seed),
        "episodes": episodes,
        "method": None if m is None else str(method),
        "method_name": None if m is None else m.name,
        "device": env.wp_device,
        "physics_dt": cfg.physics_dt,
        "model_id": robot.model_id(cfg.model_path),
        "pose": [float(v) for v in start_poses(grid)[int(pose_id)]],  # its start values
        "joint_names": list(grid.joint_names),
    }
    rec = Recording(
        np.asarray(times),
        np.stack(body_q),
        np.stack(joint_q),
        np.stack(fz),
        env.layout.body_names,
        stats,
        meta,
    )
    stats["impact_body_name"] = rec.impact_body_name()
    return rec
