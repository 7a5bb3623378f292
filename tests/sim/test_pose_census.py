"""Every start is physically possible: the census of the 625 grid poses and the asymmetric samples,
the moves it asks for, and a hand-worked check of its kinetic energy (the penetration's are in
test_self_collision.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from warpfall.sim.pose_census import (
    MAX_FIRST_STEP_ENERGY,
    MAX_PENETRATION,
    first_step_energy,
    kinetic_energy,
    pose_sets,
)
from warpfall.sim.pose_search import CLEARANCE
from warpfall.sim.scenarios import pose_grid
from warpfall.sim.self_collision import SelfCollision, symmetric_arms
from warpfall.sim.start_poses import MOVED_POSES_DEG, start_poses


@pytest.fixture(scope="module")
def sc() -> SelfCollision:
    return SelfCollision()


def test_kinetic_energy_hand_worked():
    """A 2 kg body at (1, 2, 2) m/s: 9 J. A body of inertia diag(1, 2, 3) kg m^2 turned 90 deg about z,
    spinning at 1 rad/s about the world x axis, which is its own -y axis: 2 / 2 = 1 J."""
    s = math.sqrt(0.5)
    body_q = np.array([[[0, 0, 0, 0, 0, 0, 1], [0, 0, 0, 0, 0, s, s]]], np.float32)
    body_qd = np.array([[[1, 2, 2, 0, 0, 0], [0, 0, 0, 1, 0, 0]]], np.float32)
    mass = np.array([[2.0, 5.0]])
    inertia = np.array([[np.eye(3), np.diag([1.0, 2.0, 3.0])]])
    np.testing.assert_allclose(kinetic_energy(body_q, body_qd, mass, inertia), [10.0], rtol=1e-6)


def test_moves_are_exactly_the_colliding_grid_poses(sc):
    """The table moves every grid pose closer than the clearance to itself, and no other; no grid
    pose at its grid values is clean only by a hair (the census is not vacuous either)."""
    grid = pose_grid()
    lattice = sc.closest(symmetric_arms(grid.poses)).dist
    assert set(np.flatnonzero(lattice < CLEARANCE).tolist()) == set(MOVED_POSES_DEG)
    assert (lattice < -MAX_PENETRATION).sum() > 0
    starts = start_poses(grid)
    moved = np.array(sorted(MOVED_POSES_DEG))
    np.testing.assert_allclose(np.degrees(starts[moved]), [MOVED_POSES_DEG[p] for p in moved], atol=1e-9)
    unmoved = np.setdiff1d(np.arange(grid.num_poses), moved)
    np.testing.assert_array_equal(starts[unmoved], grid.poses[unmoved])
    assert np.all((starts >= np.array(grid.lower)) & (starts <= np.array(grid.upper)))


def test_census_every_start_is_physically_possible(sc):
    """The 625 grid poses and the asymmetric samples at their start values: no pair of robot geoms
    penetrates by more than 1 mm, and the 625 grid poses, held, gain less than 0.5 J in the first
    control step (one FallEnv of 625 worlds, the evaluation's tilt of episode 0)."""
    sets = pose_sets(pose_grid(), lattice=False)
    for name, (q14, _) in sets.items():
        c = sc.closest(q14)
        worst = int(np.argmin(c.dist))
        assert c.dist[worst] >= -MAX_PENETRATION, f"{name} {worst}: {c.pair(worst)} {c.dist[worst]:.4f} m"
    q14, symmetric = sets["grid"]
    energy = first_step_energy(q14, symmetric)
    worst = int(np.argmax(energy))
    assert np.all(np.isfinite(energy)) and energy[worst] < MAX_FIRST_STEP_ENERGY, (worst, energy[worst])
