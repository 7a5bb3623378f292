"""The paper's evaluation protocol (§III-C, §V): every method on the grid poses against free fall.

Each method runs ``episodes`` episodes of each pose with deterministic actions (the Gaussian mean)
and the same perturbations as free fall (paired by key, see :mod:`warpfall.study.protocol.episodes`).
Per pose the mean Mcf is compared with free fall's: ΔM, success, and the table metrics TΔM, TS, sΔM, fΔM
(:mod:`warpfall.study.protocol.metrics`).

Methods are described by :class:`Method`: a name, how its actor acts, and what its observations
need (a one-hot cluster id of size k for the single policy with cluster information).

An episode whose simulation state went non-finite (a solver fault, flagged by the env) has no
Mcf; it is left out of its pose's mean and listed, per method, in ``result["faults"]`` and the
tables' meta file and note. A pose with no episode left is an error.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace
from functools import lru_cache
from pathlib import Path

import numpy as np

from warpfall import paper
from warpfall.sim.config import NUM_BASE_OBS, EnvConfig
from warpfall.sim.env import FallEnv, RobotLayout, load_robot_builder
from warpfall.sim.poses import PoseGrid
from warpfall.study.clustering import Clustering
from warpfall.study.protocol.episodes import drop_faulted, measure_config, run_fixed_episodes
from warpfall.study.protocol.manifest import read_manifest
from warpfall.study.protocol.methods import Method, MultiPolicy, load_actor, member_pose_mismatch
from warpfall.study.protocol.metrics import compare_to_free_fall, pose_mean_mcf
from warpfall.study.protocol.passes import EpisodePass, run_joint_episodes, share_envs


def single_method(name: str, path: Path, device: str, clustering: Clustering | None) -> Method:
    """A method backed by one actor file; its observation size decides whether it wants a cluster id."""
    actor, meta = load_actor(path, device)
    extra = int(meta["num_obs"]) - NUM_BASE_OBS
    if extra < 0:
        raise ValueError(f"{path}: observation size {meta['num_obs']} is below the base {NUM_BASE_OBS}")
    if extra and (clustering is None or extra not in clustering.ks):
        raise ValueError(
            f"{path}: the actor expects a one-hot cluster id of size {extra}, "
            "which the clustering file does not provide"
        )
    trained = (meta.get("run_config") or {}).get("scenario", {}).get("cluster_labels") if extra else None
    labels = None
    if trained is not None:
        labels = np.asarray(trained, np.int64)
        if labels.shape != clustering.result(extra).labels.shape or labels.max() >= extra:
            raise ValueError(
                f"{path}: its recorded cluster ids ({labels.size} poses, up to {labels.max()}) are not "
                f"k={extra} ids of this grid's {clustering.result(extra).labels.size} poses"
            )
    return Method(
        name, lambda obs, pose: actor(obs), num_clusters=extra, sources=[str(path)], cluster_labels=labels
    )


def multi_method(name: str, folder: Path, device: str, clustering: Clustering) -> Method:
    """The multi-policy set in ``folder`` (``manifest.json``: k and one actor file per cluster)."""
    manifest, files = read_manifest(folder)
    return members_method(name, files, int(manifest["k"]), device, clustering, folder)


def members_method(
    name: str, files: list[Path], k: int, device: str, clustering: Clustering, folder: Path | str = ""
) -> Method:
    """The multi-policy of the member files ``files`` (member ``c`` first for ``c = 0..k-1``), gated
    by the clustering's k-cluster labels: a set's folder, or its members' snapshots of one moment
    (:mod:`warpfall.study.evaluation.curves`). ``folder`` names the set in errors."""
    folder = folder or (Path(files[0]).parent if files else "")
    if len(files) != k:
        raise ValueError(
            f"{folder}: {len(files)} member files for a multi-policy of k={k}; give one per cluster"
        )
    labels = clustering.result(k).labels
    loaded = [load_actor(f, device, num_obs=NUM_BASE_OBS) for f in files]
    for c, (f, (_, meta)) in enumerate(zip(files, loaded, strict=True)):
        expected = clustering.poses_of(k, c).tolist()
        trained = member_pose_mismatch(meta, expected)
        if trained is not None:
            raise ValueError(
                f"{folder}: member {c} ({f}) was trained on {trained} poses that are not cluster {c} "
                f"of k={k} in the clustering given ({len(expected)} poses): it would route poses to "
                "members that did not learn them; pass the clustering the set was trained with "
                "(--clustering, e.g. results/study_s025_legacy/clusters.json for the legacy set)"
            )
    net = MultiPolicy([actor for actor, _ in loaded]).to(device)
    return Method(
        name,
        lambda obs, pose: net(obs),
        on_batch=lambda poses: net.route(labels[poses]),
        sources=[str(f) for f in files],
        route=net.route,
        route_k=k,
    )


def load_method(name: str, path: Path, device: str, clustering: Clustering | None) -> Method:
    """The method stored at ``path``: a multi-policy folder (:func:`multi_method`) or an actor file."""
    path = Path(path)
    if path.is_dir():
        if clustering is None:
            raise ValueError(f"{path}: a multi-policy folder routes by cluster and needs a clustering file")
        return multi_method(name, path, device, clustering)
    return single_method(name, path, device, clustering)


def paper_method_name(path: Path) -> str:
    """The Table IV row name of a committed policy (``policies/multi`` -> "Multi-policy ..."), else the
    file's stem."""
    return {m.policy: m.name for m in paper.METHODS}.get(Path(path).name, Path(path).stem)


def robot_body_names(cfg: EnvConfig) -> tuple[str, ...]:
    """The names of one world's bodies in the order of an episode's ``impact_body`` index."""
    return _model_body_names(str(cfg.model_path))


@lru_cache(maxsize=4)
def _model_body_names(model_path: str) -> tuple[str, ...]:
    # the model file alone fixes them: loaded once, not for every evaluation (a robustness row each)
    return RobotLayout.from_builder(load_robot_builder(Path(model_path))).body_names


def evaluate_methods(
    methods: list[Method],
    grid: PoseGrid,
    pose_ids: np.ndarray,
    episodes: int,
    cfg: EnvConfig,
    device: str,
    clustering: Clustering | None,
    batch_worlds: int,
    progress: bool = True,
    *,
    pose_count: int | None = None,
    method_inputs: Callable[[Method], tuple] | None = None,
    joint: bool = True,
    **episode_kw,
) -> dict:
    """Free fall and every method on ``pose_ids`` x ``episodes``; per-pose mean Mcf and comparisons.

    ``joint`` (the default) runs free fall and the methods as blocks of one simulation
    (:func:`~warpfall.study.protocol.passes.run_joint_episodes`): as many passes of ``len(pose_ids) x
    episodes`` worlds side by side as ``batch_worlds`` holds, so that small passes fill the GPU
    (the robustness table's 1250-world passes), while a pass that fills a batch alone runs in the
    same batches as before. Methods whose one-hot cluster ids differ in size (or come from
    different cluster tables) cannot share an env and run in one joint simulation per kind, free
    fall and the methods without a one-hot joining the first. ``joint=False``: one pass each
    (:func:`run_fixed_episodes`), one environment per observation layout, reused. Both give the
    same results bit for bit on the CPU for passes of 4 worlds or more (a smaller one depends on its
    env's world count: :mod:`warpfall.study.protocol.passes`; tests/study/test_joint.py).

    Another pose set (the asymmetric one) passes the size of its id space (``pose_count``, default
    the grid's), a method's ``(cluster_lookup, on_batch)`` (``method_inputs``, default: its
    clusters' labels by grid pose and its own ``on_batch``) and what every episode run takes
    besides (``episode_kw``: ``boxes``, ``symmetric``).
    """
    pose_count = grid.num_poses if pose_count is None else pose_count
    inputs = [
        method_inputs(m) if method_inputs is not None else _default_inputs(m, grid, clustering)
        for m in methods
    ]
    run: Passes = _joint_passes if joint else _separate_passes
    free, episodes_of = run(
        methods, inputs, grid, pose_ids, episodes, cfg, device, batch_worlds, progress, episode_kw
    )
    free_pose, free_faults = _pose_means("free fall", free, pose_count, pose_ids)
    out = {
        "pose_ids": pose_ids,
        "body_names": robot_body_names(cfg),
        "free_fall": free_pose,
        "free_episodes": free,
        "methods": {},
        "faults": {"free fall": free_faults},
    }
    for m, ep in zip(methods, episodes_of, strict=True):
        pose, out["faults"][m.name] = _pose_means(m.name, ep, pose_count, pose_ids)
        out["methods"][m.name] = {
            "pose_mcf": pose,
            "episodes": ep,
            "comparison": compare_to_free_fall(free_pose, pose, seed=cfg.seed),
            "sources": m.sources,
        }
    return out


def _default_inputs(m: Method, grid: PoseGrid, clustering: Clustering | None) -> tuple:
    """A method's ``(cluster_lookup, on_batch)`` on the grid poses: the cluster ids it was trained
    with (else the clustering's for its k), its routing."""
    if not m.num_clusters:
        return None, m.on_batch
    labels = m.cluster_labels if m.cluster_labels is not None else clustering.result(m.num_clusters).labels
    return (grid.values, labels), m.on_batch


Passes = Callable[..., tuple[dict, list[dict]]]
"""``run(methods, inputs, grid, pose_ids, episodes, cfg, device, batch_worlds, progress, episode_kw)``
of :func:`evaluate_methods`: free fall's episodes and each method's (``inputs``: its
``(cluster_lookup, on_batch)``)."""


def _separate_passes(methods, inputs, grid, pose_ids, episodes, cfg, device, batch_worlds, progress, kw):
    """:data:`Passes`, one :func:`run_fixed_episodes` pass each."""
    batch = min(batch_worlds, len(pose_ids) * episodes)
    envs: dict[int, FallEnv] = {}

    def env_for(num_clusters: int) -> FallEnv:
        if num_clusters not in envs:
            envs[num_clusters] = FallEnv(
                measure_config(replace(cfg, num_clusters=num_clusters), batch), device=device
            )
        return envs[num_clusters]

    common = (grid, pose_ids, episodes)
    free = run_fixed_episodes(
        *common, cfg, device, None, batch_worlds, progress, desc="free fall", env=env_for(0), **kw
    )
    out = []
    for m, (lookup, on_batch) in zip(methods, inputs, strict=True):
        out.append(
            run_fixed_episodes(
                *common,
                replace(cfg, num_clusters=m.num_clusters),
                device,
                m.act,
                batch_worlds,
                progress,
                desc=m.name,
                env=env_for(m.num_clusters),
                cluster_lookup=lookup,
                on_batch=on_batch,
                **kw,
            )
        )
    return free, out


def _joint_passes(methods, inputs, grid, pose_ids, episodes, cfg, device, batch_worlds, progress, kw):
    """:data:`Passes` from one :func:`run_joint_episodes` per group of :func:`share_envs`."""
    out: list = [None] * len(methods)
    free = None
    needs = [(m.num_clusters, lookup) for m, (lookup, _) in zip(methods, inputs, strict=True)]
    for g, (k, lookup, members) in enumerate(share_envs(needs)):
        passes = [EpisodePass("free fall", None, 0, None)] if g == 0 else []
        passes += [
            EpisodePass(methods[i].name, methods[i].act, methods[i].num_clusters, inputs[i][1])
            for i in members
        ]
        eps = run_joint_episodes(
            grid,
            pose_ids,
            episodes,
            replace(cfg, num_clusters=k),
            device,
            passes=passes,
            batch_worlds=batch_worlds,
            progress=progress,
            desc=f"{'free fall + ' * (g == 0)}{len(members)} methods",
            cluster_lookup=lookup,
            **kw,
        )
        if g == 0:
            free, eps = eps[0], eps[1:]
        for i, ep in zip(members, eps, strict=True):
            out[i] = ep
    return free, out


def _pose_means(name: str, ep: dict, pose_count: int, pose_ids: np.ndarray) -> tuple[np.ndarray, list]:
    """Mean Mcf ``(len(pose_ids),)`` [N] over each pose's episodes that did not fault (ids below
    ``pose_count``), and the faulted ``[pose_id, episode]`` pairs."""
    kept, faults = drop_faulted(ep, pose_ids, name)
    return pose_mean_mcf(kept["pose_id"], kept["mcf"], pose_count, allow_missing=True)[pose_ids], faults


def fault_note(result: dict) -> str:
    """One line per evaluated pass with faulted episodes (empty when there are none)."""
    total = len(result["free_episodes"]["fault"])
    lines = [
        f"- {name}: {len(f)} of {total} episodes faulted (non-finite state), left out of their pose's "
        f"mean; [pose, episode]: {f[:10]}{' ...' if len(f) > 10 else ''}"
        for name, f in result["faults"].items()
        if f
    ]
    return "\n".join(lines)
