"""Warp start-up: initialise Warp once, quietly, and pick the device a run asks for.

Plain Warp (no Newton, no torch), so that a command line can name its device cheaply.
"""

from __future__ import annotations

import ctypes
import os
import sys
import tempfile
from contextlib import contextmanager

import warp as wp

NO_DRIVER_WARNING = b"Warp CUDA warning: Could not find or load the NVIDIA CUDA driver"
_warp_ready = False


def _has_cuda_driver() -> bool:
    for name in ("libcuda.so.1", "libcuda.so", "nvcuda.dll"):
        try:
            ctypes.CDLL(name)
            return True
        except OSError:
            pass
    return False


@contextmanager
def _native_stderr_without(prefix: bytes):
    """Run the block with file descriptor 2 captured; replay what it wrote, less lines starting with
    ``prefix`` (Warp's native code writes its warnings straight to the descriptor)."""
    sys.stderr.flush()
    saved = os.dup(2)
    with tempfile.TemporaryFile() as tmp:
        os.dup2(tmp.fileno(), 2)
        try:
            yield
        finally:
            os.dup2(saved, 2)
            os.close(saved)
            tmp.seek(0)
            kept = [line for line in tmp.read().splitlines(keepends=True) if not line.startswith(prefix)]
            if kept:
                os.write(2, b"".join(kept))


def init_warp() -> None:
    """Initialise Warp once, quietly: no line per compiled module (unless ``WARPFALL_VERBOSE=1``), and
    no native "CUDA driver not found" warning on a machine that has no NVIDIA driver (the CPU is
    then the expected device, not a fault)."""
    global _warp_ready
    if _warp_ready:
        return
    if os.environ.get("WARPFALL_VERBOSE", "0") == "0":
        wp.config.quiet = True
        wp.config.log_level = wp.LOG_WARNING
    if _has_cuda_driver():
        wp.init()
    else:
        with _native_stderr_without(NO_DRIVER_WARNING):
            wp.init()
    _warp_ready = True


def resolve_device(device: str | None) -> str:
    """``None`` -> ``cuda:0`` when CUDA is there, else ``cpu``; an unknown device is refused clearly."""
    init_warp()
    if device is None:
        return "cuda:0" if wp.is_cuda_available() else "cpu"
    names = ["cpu"] + [f"cuda:{i}" for i in range(wp.get_cuda_device_count())]
    if device == "cuda":
        device = "cuda:0"
    if device not in names:
        raise ValueError(f"device {device!r} does not exist here; available: {', '.join(names)}")
    return device
