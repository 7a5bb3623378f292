"""Self-collision at a pose, hand-worked: the gap of the hanging arm, the depth of a forearm turned
into the torso (MuJoCo's signed distance on the simulation's own model)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from warpfall.sim import robot
from warpfall.sim.self_collision import SelfCollision

LINK = {lk.name: lk for lk in robot.LINKS}


@pytest.fixture(scope="module")
def sc() -> SelfCollision:
    return SelfCollision()


def test_rest_pose_keeps_the_upper_arm_off_the_torso(sc):
    """Arms hanging: the upper-arm capsule's axis is the shoulder's distance from the torso's axis
    away, so its gap is that distance less the two radii (20 mm), and nothing is closer."""
    arm, torso = LINK["r_upper_arm"], LINK["torso"]
    gap = abs(arm.pos[1]) - arm.shapes[0].size[0] - torso.shapes[0].size[0]
    assert gap == pytest.approx(0.020)
    pairs = sc.pair_distances(np.zeros(14))
    assert pairs[("r_upper_arm", "torso")] == pytest.approx(gap, abs=1e-6)
    assert pairs[("l_upper_arm", "torso")] == pytest.approx(gap, abs=1e-6)
    assert sc.closest(np.zeros((1, 14))).dist[0] == pytest.approx(gap, abs=1e-6)


def test_forearm_turned_into_the_torso_penetrates_by_the_hand_worked_depth(sc):
    """Right arm at shoulder transversal -90 deg, elbow 90 deg (left arm hanging): the forearm lies
    level at elbow height, pointing at the torso's axis. Its capsule segment runs from 30 to 170 mm
    past the elbow, so its end is 215 - 170 = 45 mm from the axis, inside the 150 mm torso: signed
    distance 45 - 150 - 38 = -143 mm. The wrist and hand beyond it are deeper still."""
    q = np.zeros(14)
    q[2], q[3] = -math.pi / 2, math.pi / 2
    fore, torso = LINK["r_forearm"], LINK["torso"]
    r, half = fore.shapes[0].size
    reach = -fore.shapes[0].pos[2] + half  # capsule end past the elbow [m]
    axis_z = (torso.pos[2] - torso.shapes[0].size[1], torso.pos[2] + torso.shapes[0].size[1])
    assert axis_z[0] < fore.pos[2] < axis_z[1]  # the forearm is level with the torso's cylinder
    depth = (abs(fore.pos[1]) - reach) - torso.shapes[0].size[0] - r
    assert depth == pytest.approx(-0.143)
    pairs = sc.pair_distances(q)
    assert pairs[("r_forearm", "torso")] == pytest.approx(depth, abs=1e-6)
    closest = sc.closest(q[None])
    assert closest.dist[0] < depth and "torso" in closest.pair(0)
    assert all(d >= 0 for (a, b), d in pairs.items() if a.startswith("l_") or b.startswith("l_"))
