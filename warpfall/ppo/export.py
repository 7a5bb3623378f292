"""Export the deterministic actor (observation normaliser + Gaussian mean) for deployment.

Both formats take raw observations ``(batch, num_obs)`` float32 and return mean actions
``(batch, num_actions)``; the batch axis is dynamic.

ONNX uses the TorchScript-based exporter (``dynamo=False``): since torch 2.9 the default exporter is
the ``torch.export`` one, which needs the extra ``onnxscript`` package; the legacy exporter needs
nothing beyond torch and handles these plain MLPs exactly. Its deprecation warnings are silenced.
"""

from __future__ import annotations

import os
import warnings
from pathlib import Path

import torch
from torch import nn

from warpfall.ppo.checkpoint import load_policy

ONNX_INPUT = "obs"
ONNX_OUTPUT = "actions"


def _example_input(policy: nn.Module, num_obs: int) -> torch.Tensor:
    device = next(policy.parameters()).device
    return torch.zeros(1, num_obs, device=device)


def export_torchscript(policy: nn.Module, path: str | os.PathLike[str], num_obs: int) -> Path:
    """Trace ``policy`` (eval mode, e.g. a :class:`DeterministicPolicy`) and save it to ``path``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    policy.eval()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        traced = torch.jit.trace(policy, _example_input(policy, num_obs))
    traced.save(str(path))
    return path


def export_onnx(
    policy: nn.Module, path: str | os.PathLike[str], num_obs: int, opset_version: int = 17
) -> Path:
    """Write ``policy`` to ONNX with input ``obs`` and output ``actions``, dynamic batch axis."""
    if opset_version < 17:
        raise ValueError(f"opset_version={opset_version}; use 17 or newer")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    policy.eval()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        torch.onnx.export(
            policy,
            (_example_input(policy, num_obs),),
            str(path),
            dynamo=False,
            opset_version=opset_version,
            input_names=[ONNX_INPUT],
            output_names=[ONNX_OUTPUT],
            dynamic_axes={ONNX_INPUT: {0: "batch"}, ONNX_OUTPUT: {0: "batch"}},
        )
    return path


def export_checkpoint(
    checkpoint: str | os.PathLike[str], out_dir: str | os.PathLike[str]
) -> tuple[Path, Path]:
    """Export a runner checkpoint to ``out_dir/policy.pt`` (TorchScript) and ``out_dir/policy.onnx``."""
    policy = load_policy(checkpoint, "cpu")
    num_obs = policy.actor[0].in_features
    out_dir = Path(out_dir)
    return (
        export_torchscript(policy, out_dir / "policy.pt", num_obs),
        export_onnx(policy, out_dir / "policy.onnx", num_obs),
    )
