"""Run ``scripts/gpu_train.sh <commit> <stage>`` in a scratch device tree with stand-ins for
``python``: the shared part of the tests of its stages (test_gpu_train_*.py)."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

from warpfall import paths


def device_tree(tmp_path: Path, shim: str) -> Path:
    """``tmp_path/tree`` with the script, and ``tmp_path/bin/python``: ``shim`` with ``{python}``
    standing for this interpreter (a stand-in that logs some calls to ``$SHIM_LOG``)."""
    root = tmp_path / "tree"
    (root / "scripts").mkdir(parents=True)
    shutil.copy(paths.ROOT / "scripts" / "gpu_train.sh", root / "scripts")
    (root / "results").mkdir()
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    (bin_dir / "python").write_text(shim.format(python=sys.executable))
    (bin_dir / "python").chmod(0o755)
    return root


def run_study(root: Path, seconds_to_deadline: int, **env: str) -> tuple[str, Path, list[str]]:
    """The study stage at s = 0.25 with ``env`` added; (its output, $OUT, the logged calls)."""
    return run_stage(root, ["study"], seconds_to_deadline, **env)


def run_stage(
    root: Path, stage: list[str], seconds_to_deadline: int, **env: str
) -> tuple[str, Path, list[str]]:
    """``gpu_train.sh abc1234 STAGE [N] [M]`` at s = 0.25 with ``env`` added; (its output, $OUT,
    the logged calls)."""
    out, log = root.parent / "out", root.parent / "calls.log"
    shutil.rmtree(out, ignore_errors=True)  # the device empties $OUT before each command
    out.mkdir()
    log.unlink(missing_ok=True)
    full_env = {
        **os.environ,
        "PATH": f"{root.parent / 'bin'}{os.pathsep}{os.environ['PATH']}",
        "PYTHONPATH": str(paths.ROOT),
        "OUT": str(out),
        "SHIM_LOG": str(log),
        "FRACTION": "0.25",
        "DEADLINE": str(int(time.time()) + seconds_to_deadline),
        **env,
    }
    r = subprocess.run(
        ["bash", "scripts/gpu_train.sh", "abc1234", *stage],
        cwd=root,
        env=full_env,
        capture_output=True,
        text=True,
    )
    assert r.returncode == 0, r.stdout + r.stderr
    return r.stdout + r.stderr, out, log.read_text().splitlines() if log.exists() else []
