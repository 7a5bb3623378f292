"""The USD model: counts, masses, height, names, and that the builder regenerates it exactly."""

from __future__ import annotations

import math

import newton
import numpy as np
import pytest

from warpfall import paths
from warpfall.sim import robot
from warpfall.sim.env import ModelFileError, RobotLayout, load_robot_builder
from warpfall.sim.robot_docs import ROBOT_DOC, robot_doc


@pytest.fixture(scope="module")
def builder():
    return load_robot_builder()


def test_usd_is_regenerated_identically(tmp_path):
    text = robot.write_usd(tmp_path / "miroki.usda")
    assert text == paths.USD_PATH.read_text(), "models/miroki.usda is stale: run python -m warpfall.sim.robot"


def test_counts_mass_and_names(builder):
    assert builder.body_count == 28 >= 28
    assert builder.joint_dof_count == 34  # free 6 + ball 3 + 3 omniwheels + neck 2 + 14 arm + 6 fingers
    assert abs(sum(builder.body_mass) - 30.0) <= 1.0
    names = [lbl.rsplit("/", 1)[-1] for lbl in builder.joint_label]
    for j in robot.ACTUATED_JOINTS:
        assert j in names
    # only the 14 arm joints have drives
    driven = [
        names[j]
        for j in range(builder.joint_count)
        if any(
            builder.joint_target_ke[d] > 0
            for d in range(builder.joint_qd_start[j], builder.joint_qd_start[j] + 1)
        )
        and builder.joint_type[j] == newton.JointType.REVOLUTE
    ]
    assert sorted(driven) == sorted(robot.ACTUATED_JOINTS)
    assert len(robot.ACTUATED_JOINTS) == 14
    assert robot.ACTUATED_JOINTS[:7] == tuple(f"r_{n}" for n in robot.ARM_JOINT_NAMES)


def test_every_body_can_touch_the_ground(builder):
    bodies_with_shapes = {builder.shape_body[s] for s in range(builder.shape_count)}
    assert bodies_with_shapes == set(range(builder.body_count))


def _rot(q):
    """Rotation matrix of a Warp (x, y, z, w) quaternion."""
    x, y, z, w = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def test_standing_height(builder):
    """Highest point of the collision geometry in the rest pose, standing on the ball: 1.15 m."""
    model = builder.finalize(device="cpu")
    state = model.state()
    newton.eval_fk(model, model.joint_q, model.joint_qd, state)
    body_q = state.body_q.numpy()
    xf, scale = model.shape_transform.numpy(), model.shape_scale.numpy()
    kinds, bodies = model.shape_type.numpy(), model.shape_body.numpy()
    top, bottom = -math.inf, math.inf
    for s in range(model.shape_count):
        bq = body_q[bodies[s]]
        rb = _rot(bq[3:])
        r = rb @ _rot(xf[s][3:])
        c = bq[:3] + rb @ xf[s][:3]
        if kinds[s] == newton.GeoType.SPHERE:
            ext = scale[s][0]
        elif kinds[s] == newton.GeoType.CAPSULE:
            ext = abs(r[2, 2]) * scale[s][1] + scale[s][0]
        elif kinds[s] == newton.GeoType.BOX:
            ext = float(np.abs(r[2]) @ scale[s])
        else:
            raise AssertionError(f"unexpected shape type {kinds[s]}")
        top, bottom = max(top, c[2] + ext), min(bottom, c[2] - ext)
    assert abs(bottom) < 1e-6, "the ball must stand on the ground"
    assert abs(top - 1.15) <= 0.02, top


def test_documented_table_matches_model():
    stale = "docs/ROBOT.md is stale: run python -m warpfall.sim.robot_docs"
    assert ROBOT_DOC.read_text() == robot_doc(), stale


def test_layout_limits_match_spec(builder):
    lay = RobotLayout.from_builder(builder)
    lo, hi = robot.actuated_limits_rad()
    np.testing.assert_allclose(lay.lower, lo, atol=1e-6)
    np.testing.assert_allclose(lay.upper, hi, atol=1e-6)
    assert len(set(lay.act_dof)) == 14


def test_left_arm_mirrors_right():
    by = {lk.name: lk for lk in robot.LINKS}
    for _j, child in (("shoulder_frontal", "shoulder_frontal_link"), ("elbow", "forearm")):
        r, l_ = by[f"r_{child}"], by[f"l_{child}"]
        assert r.pos[1] == -l_.pos[1]
        ar, al = np.array(r.joint.axis), np.array(l_.joint.axis)
        np.testing.assert_allclose(al, -np.array([1, -1, 1]) * ar, atol=1e-12)


def test_missing_or_malformed_model_is_refused(tmp_path):
    with pytest.raises(ModelFileError, match="not found.*python -m warpfall.sim.robot.*git checkout"):
        load_robot_builder(tmp_path / "nope.usda")
    cut = tmp_path / "cut.usda"  # a model file cut short: named as such, not as "another model"
    cut.write_bytes(paths.USD_PATH.read_bytes()[:5000])
    for path in (cut, tmp_path / "empty.usda"):
        path.touch()
        with pytest.raises(ModelFileError, match="empty or truncated.*python -m warpfall.sim.robot"):
            robot.model_id(path)
    bad = tmp_path / "bad.usda"
    bad.write_text("#usda 1.0\n( this is not usd }")  # whole, but not USD
    with pytest.raises(ModelFileError, match="cannot load|bodies"):
        load_robot_builder(bad)
