"""The multi-policy as a DAgger teacher: each world labelled by the member of its start pose's cluster.

The evaluation routes a world to the member of its grid pose's cluster
(:func:`warpfall.study.evaluation.run.multi_method`); a training world starts from a random pose, so
the env's cluster lookup (:meth:`~warpfall.sim.env.FallEnv.set_cluster_lookup`) gives the cluster of
the grid pose nearest to it at every reset (``FallEnv.cluster_id``), the same rule as
:meth:`~warpfall.study.clustering.Clustering.cluster_of`. :class:`GatedTeacher` evaluates all
``M`` members on all worlds in one batched pass (:class:`~warpfall.study.protocol.methods.MultiPolicy`'s
stacked weights, each member with its own observation normaliser) and keeps the routed member's
action: no host synchronisation per step, ``M`` times the arithmetic of one member, which a GPU
does not notice next to the simulation.

:func:`load_teacher` checks the folder against the clustering before anything is simulated.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import torch
from torch import nn

from warpfall.io import file_sha256
from warpfall.ppo import DeterministicPolicy
from warpfall.sim.config import NUM_BASE_OBS
from warpfall.study.clustering import Clustering
from warpfall.study.protocol.manifest import read_manifest
from warpfall.study.protocol.methods import MultiPolicy, load_actor, member_pose_mismatch
from warpfall.study.training.args import TrainError


class GatedTeacher(nn.Module):
    """``obs (N, num_obs) -> actions (N, A)``: member ``cluster_id[n]`` acts for world ``n``.

    Args:
        members: the ``M`` deterministic actors (normaliser inside), member ``c`` for cluster ``c``.
        cluster_id: ``(N,)`` integer tensor read at every call (``FallEnv.cluster_id``, a view the
            env rewrites at each reset), values in ``[0, M)``.
        clip: the env's action clip (``EnvConfig.action_clip``): the label is the action the env
            applies, ``clip(μ_t, ±clip)``; ``None``: the raw mean.
    """

    def __init__(
        self, members: list[DeterministicPolicy], cluster_id: torch.Tensor, clip: float | None = 1.0
    ) -> None:
        super().__init__()
        net = MultiPolicy(members)
        self.register_buffer("mean", net.mean)  # (M, 1, num_obs)
        self.register_buffer("denom", net.denom)
        self.actor = net.actor
        self.cluster_id = cluster_id
        self.clip = clip
        self.requires_grad_(False)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        y = self.actor((obs.unsqueeze(0) - self.mean) / self.denom)  # (M, N, A): every member
        index = self.cluster_id.to(torch.long).view(1, -1, 1).expand(1, *y.shape[1:])
        actions = y.gather(0, index).squeeze(0)  # a_n = μ_{c_n}(o_n)
        return actions if self.clip is None else actions.clamp(-self.clip, self.clip)


@dataclass
class Teacher:
    """A checked multi-policy folder: ``k``, its member files and actors (on the CPU)."""

    folder: Path
    k: int
    files: list[Path]
    members: list[DeterministicPolicy]

    def record(self) -> dict:
        """What ``config.json`` keeps of it: a resume refuses a teacher whose files changed."""
        return {
            "folder": str(self.folder),
            "k": self.k,
            "members": [str(f) for f in self.files],
            "sha256": [file_sha256(f) for f in self.files],
        }


def load_teacher(folder: Path, clustering: Clustering, clustering_path: Path) -> Teacher:
    """The multi-policy in ``folder``, checked: a manifest, ``k`` members of the base observation
    (no cluster one-hot), ``k`` one of the clustering's sizes, and each member trained on its
    cluster's poses of this clustering (where its policy file records them). :class:`TrainError`
    (or ``CheckpointError``) names what is wrong."""
    folder = Path(folder)
    if not folder.is_dir():
        raise TrainError(
            f"--distill {folder}: not a folder; it takes a multi-policy folder (manifest.json and "
            "cluster_<K>.pt, e.g. policies/multi, written by `python train.py --all-clusters`)"
        )
    try:
        manifest, files = read_manifest(folder)
    except (FileNotFoundError, ValueError) as exc:
        raise TrainError(f"--distill: {exc}") from None
    k = int(manifest["k"])
    if k not in clustering.ks:
        raise TrainError(
            f"--distill {folder} has k={k} members but the clustering {clustering_path} has no k={k} "
            f"(it has {', '.join(map(str, clustering.ks))}); pass the set's clustering with --clustering"
        )
    members = []
    for c, path in enumerate(files):
        actor, meta = load_actor(path, "cpu", num_obs=NUM_BASE_OBS)
        expected = clustering.poses_of(k, c).tolist()
        trained = member_pose_mismatch(meta, expected)
        if trained is not None:
            raise TrainError(
                f"--distill: member {c} ({path}) was trained on {trained} poses that are not "
                f"cluster {c} of k={k} in {clustering_path} ({len(expected)} poses): the clustering "
                "does not match the multi-policy; pass the clustering it was trained with (--clustering)"
            )
        members.append(actor)
    try:
        MultiPolicy(members)  # one architecture for all
    except ValueError as exc:
        raise TrainError(f"--distill {folder}: {exc}") from None
    return Teacher(folder, k, files, members)
