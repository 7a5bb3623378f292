"""The deployable multi-policy as a torch module, and its ONNX and TorchScript export.

:class:`DeployedMultiPolicy` is the gate and every member in one network (the package docstring
says how the gate works); :func:`export_deployed` writes both files with their provenance.
"""

from __future__ import annotations

import io
import json
import os
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from warpfall import paths
from warpfall.io import atomic_write_bytes, check_writable_dir, file_sha256
from warpfall.ppo import DeterministicPolicy
from warpfall.ppo.export import ONNX_INPUT, ONNX_OUTPUT
from warpfall.sim.config import NUM_BASE_OBS
from warpfall.sim.poses import NUM_JOINTS, RANGE_TOLERANCE, PoseError, PoseGrid
from warpfall.study.evaluation import deploy
from warpfall.study.evaluation.deploy import (
    DEPLOY_FORMAT,
    METADATA_KEY,
    POSE_INPUT,
    STEM,
    TORCHSCRIPT_EXTRA_FILE,
)
from warpfall.study.protocol.manifest import read_manifest
from warpfall.study.protocol.methods import MultiPolicy, load_actor


def float32_thresholds(midpoints: np.ndarray) -> np.ndarray:
    """The smallest float32 ``>=`` each float64 midpoint: for every float32 ``x``, ``x >= t32`` exactly
    when ``float64(x) >= midpoint``, so the float32 gate equals :meth:`PoseGrid.discretize`."""
    m = np.asarray(midpoints, dtype=np.float64)
    t = m.astype(np.float32)
    below = t.astype(np.float64) < m
    t[below] = np.nextafter(t[below], np.float32(np.inf))
    return t


class DeployedMultiPolicy(nn.Module):
    """The multi-policy with its cluster gate: ``forward(obs, pose) -> actions``.

    Args:
        members: the M deterministic actors, member ``c`` acts for cluster label ``c``.
        grid: the pose grid the clustering was made for.
        labels: ``(grid.num_poses,)`` cluster label of every grid pose (index = pose id), in ``[0, M)``.

    ``forward``:
        obs: ``(N, 52)`` float32 base observation (:class:`warpfall.sim.env.FallEnv` layout).
        pose: ``(N, 4)`` float32 initial arm pose [rad]: the right arm's shoulder sagittal, frontal,
            transversal and elbow at the start of the fall (of a 14-joint pose ``q``, ``q[:, :4]``),
            held for the episode. Values within :data:`RANGE_TOLERANCE` of a range end belong to
            the end value. Inputs are cast to float32; the gate equals :meth:`PoseGrid.discretize`
            of the float32 values exactly (:func:`float32_thresholds`).
        returns: ``(N, 14)`` float32 mean actions, unclipped (the env clips to ``[-1, 1]`` and
            scales by each joint's maximum speed).

    Out of range: called from Python, a pose joint outside its range (beyond the tolerance) or
    non-finite raises :class:`PoseError`, as :meth:`Clustering.cluster_of` does. The exported
    graphs cannot raise: a finite value beyond a range end takes that end's grid value (clamped),
    and a row with a non-finite pose joint gets NaN actions.
    """

    def __init__(self, members: list[DeterministicPolicy], grid: PoseGrid, labels: np.ndarray) -> None:
        super().__init__()
        labels = np.asarray(labels)
        if labels.shape != (grid.num_poses,) or not np.issubdtype(labels.dtype, np.integer):
            raise ValueError(
                f"labels must be ({grid.num_poses},) integers, got {labels.shape} {labels.dtype}"
            )
        if labels.min() < 0 or labels.max() >= len(members):
            raise ValueError(
                f"labels must lie in [0, {len(members) - 1}] (one member per label), "
                f"got {labels.min()}..{labels.max()}"
            )
        stacked = MultiPolicy(members)
        self.num_members = stacked.num_members
        self.grid = grid
        self.register_buffer("mean", stacked.mean)  # (M, 1, num_obs)
        self.register_buffer("denom", stacked.denom)
        self.actor = stacked.actor
        self.num_obs = int(stacked.mean.shape[-1])
        self.register_buffer("thresholds", torch.from_numpy(float32_thresholds(grid.midpoints)))  # (4, n-1)
        strides = grid.num_values ** np.arange(NUM_JOINTS - 1, -1, -1, dtype=np.int64)
        self.register_buffer("strides", torch.from_numpy(strides))
        self.register_buffer("labels", torch.from_numpy(labels.astype(np.int64)))
        self.requires_grad_(False)
        self.eval()

    def gate(self, pose: torch.Tensor) -> torch.Tensor:
        """``(N,)`` int64 cluster label of ``(N, 4)`` float32 poses [rad] (no range check)."""
        index = (pose[:, :, None] >= self.thresholds).sum(-1)  # (N, 4) in [0, n-1], NaN -> 0
        return self.labels[(index * self.strides).sum(-1)]

    def check_inputs(self, obs: torch.Tensor, pose: torch.Tensor) -> None:
        """Raise ``ValueError`` on wrong shapes and :class:`PoseError` on a pose out of range."""
        if obs.ndim != 2 or obs.shape[1] != self.num_obs:
            raise ValueError(f"obs has shape {tuple(obs.shape)}; expected (N, {self.num_obs})")
        if pose.shape != (obs.shape[0], NUM_JOINTS):
            raise PoseError(
                f"pose has shape {tuple(pose.shape)}; expected ({obs.shape[0]}, {NUM_JOINTS}): the 4 pose "
                "joints (of a 14-joint arm pose q, q[:, :4])"
            )
        self.grid.discretize(pose.detach().cpu().double().numpy())  # raises PoseError with the joint

    def forward(self, obs: torch.Tensor, pose: torch.Tensor) -> torch.Tensor:
        obs, pose = obs.to(torch.float32), pose.to(torch.float32)
        if not torch.jit.is_tracing():
            self.check_inputs(obs, pose)
        label = self.gate(pose)
        x = obs[None].expand(self.num_members, -1, -1)  # (M, N, num_obs)
        y = self.actor((x - self.mean) / self.denom)  # (M, N, num_actions)
        actions = y.gather(0, label[None, :, None].expand_as(y[:1]))[0]
        finite = torch.isfinite(pose).all(-1, keepdim=True)
        return torch.where(finite, actions, torch.full_like(actions, float("nan")))


# ---------------------------------------------------------------------------------------------- building


def _shown(path: Path) -> str:
    """``path`` relative to the checkout when inside it (provenance without the machine's folders)."""
    path = Path(path).resolve()
    try:
        return str(path.relative_to(paths.ROOT))
    except ValueError:
        return str(path)


def build_deployed(folder: str | os.PathLike[str], clustering: Any) -> tuple[DeployedMultiPolicy, dict]:
    """The :class:`DeployedMultiPolicy` of the multi-policy ``folder`` routed by ``clustering`` (a
    :class:`Clustering`, checked by the caller against the model), and its provenance record."""
    manifest, files = read_manifest(folder)
    k = int(manifest["k"])
    labels = clustering.result(k).labels  # UnknownClusterError (a ValueError) when k was not clustered
    members = [load_actor(f, "cpu", num_obs=NUM_BASE_OBS)[0] for f in files]
    module = DeployedMultiPolicy(members, clustering.grid, labels)
    grid = clustering.grid
    meta = {
        "format": DEPLOY_FORMAT,
        "version": 1,
        "inputs": {
            ONNX_INPUT: f"(N, {NUM_BASE_OBS}) float32 base observation (FallEnv layout)",
            POSE_INPUT: f"(N, {NUM_JOINTS}) float32 initial arm pose [rad]: right arm "
            f"{', '.join(grid.joint_names)} (q14[:, :4]); beyond a range end: that end's value, "
            "non-finite: NaN actions",
        },
        "outputs": {ONNX_OUTPUT: "(N, 14) float32 mean actions, unclipped (the env clips to [-1, 1])"},
        "pose_grid": {
            "joint_names": list(grid.joint_names),
            "lower": list(grid.lower),
            "upper": list(grid.upper),
            "num_values": grid.num_values,
            "range_tolerance": RANGE_TOLERANCE,
        },
        "policies": {
            "folder": _shown(Path(folder)),
            "manifest": manifest,
            "sha256": {f.name: file_sha256(f) for f in files},
        },
        "clustering": {"model_id": clustering.model_id, "k": k},
    }
    return module, meta


# ---------------------------------------------------------------------------------------------- export


def _example(module: DeployedMultiPolicy) -> tuple[torch.Tensor, torch.Tensor]:
    """A traced batch of 3 grid poses (a batch of 1 could fix size-1 axes in the trace)."""
    pose = torch.as_tensor(module.grid.poses[[0, 1, 2]], dtype=torch.float32)
    return torch.zeros(3, module.num_obs), pose


def onnx_bytes(module: DeployedMultiPolicy, metadata: dict, opset_version: int = 17) -> bytes:
    """The ONNX model of ``module`` (inputs ``obs``, ``pose``, output ``actions``, dynamic batch axis)
    with ``metadata`` as JSON in ``metadata_props[\"warpfall\"]``."""
    import onnx

    buffer = io.BytesIO()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        torch.onnx.export(
            module,
            _example(module),
            buffer,
            dynamo=False,
            opset_version=opset_version,
            input_names=[ONNX_INPUT, POSE_INPUT],
            output_names=[ONNX_OUTPUT],
            dynamic_axes={ONNX_INPUT: {0: "batch"}, POSE_INPUT: {0: "batch"}, ONNX_OUTPUT: {0: "batch"}},
        )
    model = onnx.load_from_string(buffer.getvalue())
    model.doc_string = (deploy.__doc__ or "").split("\n")[0]  # the package's first line
    model.metadata_props.add(key=METADATA_KEY, value=json.dumps(metadata, sort_keys=True))
    return model.SerializeToString()


def torchscript_bytes(module: DeployedMultiPolicy, metadata: dict) -> bytes:
    """The traced TorchScript archive of ``module``, ``forward(obs, pose)``, with ``metadata`` as the
    extra file ``warpfall.json``."""
    buffer = io.BytesIO()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        traced = torch.jit.trace(module, _example(module))
        torch.jit.save(
            traced, buffer, _extra_files={TORCHSCRIPT_EXTRA_FILE: json.dumps(metadata, sort_keys=True)}
        )
    return buffer.getvalue()


def read_metadata(path: str | os.PathLike[str]) -> dict:
    """The provenance record of a deployed ``.onnx`` or TorchScript ``.pt`` file."""
    path = Path(path)
    if path.suffix == ".onnx":
        import onnx

        props = {p.key: p.value for p in onnx.load(str(path), load_external_data=False).metadata_props}
        return json.loads(props[METADATA_KEY])
    extra = {TORCHSCRIPT_EXTRA_FILE: ""}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        torch.jit.load(str(path), map_location="cpu", _extra_files=extra)
    return json.loads(extra[TORCHSCRIPT_EXTRA_FILE])


def export_deployed(
    folder: str | os.PathLike[str],
    clustering_path: str | os.PathLike[str],
    out_dir: str | os.PathLike[str],
    stem: str = STEM,
    command: str | None = None,
) -> tuple[Path, Path]:
    """Write ``out_dir/<stem>.onnx`` and ``out_dir/<stem>.pt`` (TorchScript) atomically from the
    multi-policy ``folder`` and the clustering file, checked against the current robot model and grid;
    ``command`` (default: this process's) is recorded in the provenance.

    Raises ``FileNotFoundError`` / ``ValueError`` (a :class:`ClusteringFileError` among them) /
    :class:`CheckpointError` on bad input, before anything is written.
    """
    from warpfall.provenance import provenance
    from warpfall.sim import robot
    from warpfall.sim.scenarios import pose_grid
    from warpfall.study.clustering import load_clustering

    out_dir = check_writable_dir(out_dir, "--out")
    read_manifest(folder)  # a missing folder or manifest says so before the clustering is read
    clustering = load_clustering(
        clustering_path, expected_model_id=robot.model_id(), expected_grid=pose_grid()
    )
    module, meta = build_deployed(folder, clustering)
    clustering_path = Path(clustering_path)
    meta["clustering"].update(file=_shown(clustering_path), sha256=file_sha256(clustering_path))
    meta["provenance"] = provenance("cpu", **({} if command is None else {"command": command}))
    onnx_path = atomic_write_bytes(out_dir / f"{stem}.onnx", onnx_bytes(module, meta))
    ts_path = atomic_write_bytes(out_dir / f"{stem}.pt", torchscript_bytes(module, meta))
    return onnx_path, ts_path
