"""The joint torque of the damage measure is the torque the joint carries, end stop included.

Hand-worked with gravity: both arms held out sideways (shoulder frontal 90°, transversal 90°,
elbow 30°), the robot upright and untilted, so that for the first second it stands still. The
weight of forearm, wrist and hand then loads each elbow by ``tau_g = sum_b m_b ((c_b - p) x g) . a``
(``p`` the elbow, ``a`` its axis, ``c_b`` the distal bodies' centres of mass). In world 1 the drive
holds the elbow at 30° and carries that load itself. In world 0 the elbows' effort limit is cut
to 0.5 N m: the drive gives way at its clamp, the forearm drops onto its end stop at 0°, and the
stop carries the rest. In both the total torque about the axis balances the load (averaged over
1 s: the soft end stop rings), while the drive torque (the legacy measure) stays at 0.5 N m.
"""

from __future__ import annotations

import newton
import numpy as np
import pytest
import torch

from warpfall.sim import robot
from warpfall.sim.config import EnvConfig
from warpfall.sim.env import FallEnv

WEAK_EFFORT = 0.5  # [N m]
DISTAL = ("forearm", "wrist_1_link", "wrist_2_link", "hand", "finger_0", "finger_1", "finger_2")
G = np.array([0.0, 0.0, -9.81])


def _rot(q: np.ndarray) -> np.ndarray:
    x, y, z, w = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def gravity_load(env: FallEnv, world: int, side: str) -> float:
    """``-tau_g`` [N m]: the torque the elbow must carry about its axis to hold its distal bodies."""
    nb = env.body_count
    names = env.layout.body_names
    bq = env.state_0.body_q.numpy()[world * nb : (world + 1) * nb]
    com = env.model.body_com.numpy()[:nb]
    mass = env.model.body_mass.numpy()[:nb]
    fi = names.index(f"{side}_forearm")
    axis = robot._RIGHT_AXES["elbow"] if side == "r" else robot._mirror_axis(robot._RIGHT_AXES["elbow"])
    p, a = bq[fi, :3], _rot(bq[fi, 3:]) @ np.asarray(axis)
    tau = 0.0
    for n in DISTAL:
        b = names.index(f"{side}_{n}")
        c = bq[b, :3] + _rot(bq[b, 3:]) @ com[b]
        tau += float(np.dot(np.cross(c - p, mass[b] * G), a))
    return -tau


@pytest.fixture(scope="module")
def held_arms():
    env = FallEnv(EnvConfig(world_count=2, tilt_deg=(0.0, 0.0), auto_reset=False, end_rule="time"), "cpu")
    lay = env.layout
    pose = np.zeros(14, np.float32)
    for s in (0, 7):
        pose[s + 1 : s + 4] = np.radians([90.0, 90.0, 30.0])
    env.set_pose_boxes(pose[None], pose[None])
    effort = env.model.joint_effort_limit.numpy()
    elbows = [robot.ACTUATED_JOINTS.index(f"{s}_elbow") for s in ("r", "l")]
    for i in elbows:
        effort[lay.act_dof[i]] = WEAK_EFFORT  # world 0 only
    env.model.joint_effort_limit.assign(effort)
    env.solver.notify_model_changed(newton.ModelFlags.JOINT_DOF_FORCE_PROPERTIES)
    env.reset()
    rec = {k: [] for k in ("total", "drive", "load", "q")}

    def record(e: FallEnv, k: int) -> None:
        t = int(e._substeps.numpy()[0]) * e.cfg.physics_dt
        if 0.4 <= t < 1.4:
            rec["total"].append(e._total_torque.numpy()[:, elbows].copy())
            rec["drive"].append(e._drive_torque.numpy()[:, elbows].copy())
            rec["load"].append([[gravity_load(e, w, s) for s in ("r", "l")] for w in range(2)])
            q = e.state_0.joint_q.numpy().reshape(2, -1)
            rec["q"].append(q[:, [lay.act_coord[i] for i in elbows]].copy())

    for _ in range(18):  # 1.44 s
        env.step(torch.zeros(2, 14), on_substep=record)
    return env, {k: np.asarray(v) for k, v in rec.items()}  # (substeps, world, side)


def test_a_weak_drive_on_its_end_stop(held_arms):
    """World 0: the drive sits at its clamp, the end stop carries the rest of the elbow's load."""
    env, r = held_arms
    assert np.all(np.abs(np.degrees(r["q"][:, 0])) < 2.0)  # on the stop at 0 deg (it rings by ~1 deg)
    np.testing.assert_allclose(r["drive"][:, 0], WEAK_EFFORT, rtol=1e-5)  # at its clamp
    load = r["load"][:, 0].mean(0)
    assert np.all(load > 4 * WEAK_EFFORT)  # the stop carries most of it
    np.testing.assert_allclose(r["total"][:, 0].mean(0), load, rtol=0.05)


def test_a_drive_that_holds_carries_the_load_alone(held_arms):
    """World 1: the elbow held at 30 deg by its drive: total = drive + friction loss (<= 0.2 N m)."""
    env, r = held_arms
    np.testing.assert_allclose(np.degrees(r["q"][:, 1]), 30.0, atol=2.0)
    friction = robot.ARM_JOINT_PARAMS["elbow"][6]
    assert np.all(np.abs(r["total"][:, 1] - r["drive"][:, 1]) <= friction + 1e-4)
    np.testing.assert_allclose(r["total"][:, 1].mean(0), r["load"][:, 1].mean(0), rtol=0.05)


def test_episode_peaks_are_the_total_torque_maxima(held_arms):
    """The per-episode peak of |torque| per loaded joint is the running maximum of the total."""
    env, r = held_arms
    peak = env._joint_peak.numpy()
    assert peak.shape == (2, len(robot.LOADED_JOINTS))
    elbows = [robot.LOADED_JOINTS.index(f"{s}_elbow") for s in ("r", "l")]
    assert np.all(peak[:, elbows] >= np.abs(r["total"]).max(0) - 1e-5)
    # the weak elbow's peak is its landing on the stop, far above what the drive could give
    assert np.all(peak[0, elbows] > 10 * WEAK_EFFORT)


def test_the_legacy_drive_term_is_a_named_option():
    """Runs saved before the total torque resume with the drive term; new runs count the total."""
    from warpfall.ppo import TrainConfig
    from warpfall.study.training.rundir import env_config_from
    from warpfall.study.training.variants import LEGACY_TORQUE, apply_variant

    assert EnvConfig().joint_torque == "total"
    old = {"env": {k: v for k, v in vars(EnvConfig()).items() if k != "joint_torque"}}
    old["env"]["model_path"] = str(old["env"]["model_path"])
    assert env_config_from(old).joint_torque == "drive"
    env_cfg, _ = apply_variant(LEGACY_TORQUE, EnvConfig(), TrainConfig())
    assert env_cfg.joint_torque == "drive"
    with pytest.raises(ValueError, match="joint_torque='motor' is not one of"):
        EnvConfig(joint_torque="motor")


def test_the_legacy_term_changes_r_ej_only(held_arms):
    """The same fall under both terms: identical physics and contact forces, a different r_ej (the
    weak elbows' landing on their stops is in the total torque, not in the clamped drive)."""
    env, _ = held_arms
    other = FallEnv(
        EnvConfig(
            world_count=2, tilt_deg=(0.0, 0.0), auto_reset=False, end_rule="time", joint_torque="drive"
        ),
        "cpu",
    )
    pose = np.zeros(14, np.float32)
    for s in (0, 7):
        pose[s + 1 : s + 4] = np.radians([90.0, 90.0, 30.0])
    other.set_pose_boxes(pose[None], pose[None])
    other.model.joint_effort_limit.assign(env.model.joint_effort_limit.numpy())
    other.solver.notify_model_changed(newton.ModelFlags.JOINT_DOF_FORCE_PROPERTIES)
    other.reset()
    for _ in range(18):
        other.step(torch.zeros(2, 14))
    np.testing.assert_array_equal(other.state_0.joint_q.numpy(), env.state_0.joint_q.numpy())
    np.testing.assert_array_equal(other._joint_peak.numpy(), env._joint_peak.numpy())
    total_rej, drive_rej = env._r_ej.numpy(), other._r_ej.numpy()
    assert total_rej[0] > 3 * drive_rej[0]  # 271 against 40 (N m)^2 on the CPU
