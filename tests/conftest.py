"""Shared fixtures: small CPU environments (Warp compiles kernels once per process; reuse them)."""

from __future__ import annotations

import numpy as np
import pytest
import warp as wp

from warpfall.media.render import use_headless_gl
from warpfall.sim.env import init_warp

use_headless_gl()  # MUJOCO_GL before any test imports MuJoCo (tests/media/test_video.py renders)
init_warp()  # quiet, before the kernel tests launch anything


def cuda_devices() -> list[str]:
    return [f"cuda:{i}" for i in range(wp.get_cuda_device_count())]


def kernel_devices() -> list[str]:
    """Devices every kernel test runs on: the CPU always (CI), CUDA where present (the GPU machine)."""
    return ["cpu", *cuda_devices()]


@pytest.fixture
def no_git(monkeypatch):
    """Provenance without calling git (another process may be committing)."""
    monkeypatch.setattr("warpfall.provenance.git_commit", lambda: "test")


@pytest.fixture
def short_sim(monkeypatch):
    """New training runs on the short simulation of tests/short_sim.py (bookkeeping tests)."""
    from short_sim import use_short_sim

    use_short_sim(monkeypatch)


@pytest.fixture(scope="session")
def clustering_file(tmp_path_factory):
    """A clustering of the 625 grid poses on random features, k in {2, 4}, "medium" = 4."""
    from warpfall.sim import robot
    from warpfall.sim.scenarios import pose_grid
    from warpfall.study.clustering import Clustering, cluster_poses

    grid = pose_grid()
    features = np.random.default_rng(0).normal(size=(grid.num_poses, 3))
    sweep = cluster_poses(features, ks=(2, 4), n_init=1)
    path = tmp_path_factory.mktemp("clustering") / "clusters.json"
    Clustering(robot.model_id(), grid, sweep, chosen_sizes={"large": 2, "medium": 4}).save(path)
    return path
