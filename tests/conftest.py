"""Shared fixtures: small CPU environments (Warp compiles kernels once per process; reuse them)."""

from __future__ import annotations

import warp as wp

import warpfall  # noqa: F401  (quiet Warp)


def cuda_devices() -> list[str]:
    return [f"cuda:{i}" for i in range(wp.get_cuda_device_count())]


def kernel_devices() -> list[str]:
    """Devices every kernel test runs on: the CPU always (CI), CUDA where present (the GPU machine)."""
    return ["cpu", *cuda_devices()]
