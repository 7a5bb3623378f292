"""Where a result came from: command, commit, device, date (written beside every artifact)."""

from __future__ import annotations

import datetime as _dt
import json
import os
import platform
import subprocess
import sys
from pathlib import Path

from warpfall.io import atomic_write_text
from warpfall.paths import ROOT


def git_commit() -> str:
    """The checkout's commit, with ``-dirty`` when tracked files differ from it; ``unknown`` outside git.

    ``WARPFALL_COMMIT`` overrides it, for copies of a checkout without ``.git`` (the GPU machine).
    """
    if os.environ.get("WARPFALL_COMMIT"):
        return os.environ["WARPFALL_COMMIT"]
    try:
        sha = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True, text=True, check=True
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"],
            cwd=ROOT,
            capture_output=True,
            text=True,
            check=True,
        ).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    return sha + ("-dirty" if dirty else "")


def device_name(device: str) -> str:
    """Human name of a Warp/torch device string, e.g. ``NVIDIA H100 80GB HBM3`` or the CPU model."""
    if device.startswith("cuda"):
        import torch

        return torch.cuda.get_device_name(int(device.split(":")[1]) if ":" in device else 0)
    return f"CPU ({platform.processor() or platform.machine()})"


def command_line() -> str:
    """This process's command as typed: ``python -m <module> ARGS`` for a module run with ``-m``
    (whose ``sys.argv[0]`` is its file's absolute path), else ``python ARGS``."""
    if not sys.argv:
        return ""
    spec = getattr(sys.modules.get("__main__"), "__spec__", None)
    if spec is not None and spec.name:
        return " ".join(["python", "-m", spec.name.removesuffix(".__main__"), *sys.argv[1:]])
    return "python " + " ".join(sys.argv)


def provenance(device: str, **extra) -> dict:
    """A record of the command line, commit, device and UTC time, plus ``extra`` fields."""
    return {
        "command": command_line(),
        "commit": git_commit(),
        "device": device,
        "device_name": device_name(device),
        "date_utc": _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"),
        **extra,
    }


def write_provenance(path: Path, device: str, **extra) -> Path:
    """Write :func:`provenance` as JSON to ``path`` (atomically) and return the path."""
    return atomic_write_text(path, json.dumps(provenance(device, **extra), indent=2) + "\n")
