"""One deployable file for the multi-policy: the cluster gate and every member in one network.

:class:`DeployedMultiPolicy` maps the base observation and the initial arm pose to the action of
the member that the clustering assigns to that pose, without host-side routing, so that it exports
as one ONNX or TorchScript graph (``python -m warpfall.study.evaluation.deploy`` writes
``policies/multi_deployed.onnx`` and ``policies/multi_deployed.pt``).

The gate is :meth:`Clustering.cluster_of` as tensors: each of the 4 pose joints goes to the grid
value whose interval holds it (:meth:`PoseGrid.discretize`: index = number of interval midpoints
``<=`` the value), the grid indices give the pose id, and a 625-entry table its cluster label.
Every member acts on every row and the routed member's action is kept: 12 times the arithmetic of
one actor (~2.3 M multiply-adds a row, nothing for one robot), but no data-dependent shapes.

``graph`` holds the module and its export, ``cli`` the command line. Their names load on first
use, so that the command line answers ``--help`` and its refusals before torch loads.
"""

from warpfall.lazy import lazy_names

POSE_INPUT = "pose"
"""Name of the ONNX input with the initial arm pose (the observation is ``obs``, the output ``actions``)."""

DEPLOY_FORMAT = "warpfall-multi-policy-deployed"
METADATA_KEY = "warpfall"
"""ONNX ``metadata_props`` key holding the provenance JSON (TorchScript: extra file ``warpfall.json``)."""

TORCHSCRIPT_EXTRA_FILE = "warpfall.json"
STEM = "multi_deployed"

_WHERE = {
    "graph": (
        "DeployedMultiPolicy",
        "build_deployed",
        "export_deployed",
        "float32_thresholds",
        "onnx_bytes",
        "read_metadata",
        "torchscript_bytes",
    ),
    "cli": ("main",),
}
__getattr__, _lazy = lazy_names(__name__, _WHERE)
__all__ = sorted([*_lazy, "DEPLOY_FORMAT", "METADATA_KEY", "POSE_INPUT", "STEM", "TORCHSCRIPT_EXTRA_FILE"])
