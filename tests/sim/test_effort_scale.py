"""``EnvConfig.effort_scale``: weaker arm motors clamp the drive torque lower; 1.0 is the model.

Hand-worked: right after a reset (arms at rest, every joint at 0, still) each actuated joint's
previous target is moved to its upper limit, so that the position servo asks for
``ke * (upper - q)``, far above any effort limit (elbow: 80 N m/rad x 2.36 rad = 188 N m against
25 N m). MuJoCo clamps the drive torque at the actuator force range, so in the first substep the
drive torque of every joint is its effort limit times ``effort_scale``, while the ratings of the
damage measure stay the robot's.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch
import warp as wp

from warpfall.sim import robot
from warpfall.sim.config import EnvConfig
from warpfall.sim.env import FallEnv

UPRIGHT = {"world_count": 2, "tilt_deg": (0.0, 0.0), "auto_reset": False, "end_rule": "time"}


def first_substep_drive(scale: float) -> np.ndarray:
    """Drive torque [N m] ``(2, 14)`` in the first substep with every target at its upper limit."""
    env = FallEnv(EnvConfig(effort_scale=scale, **UPRIGHT), "cpu")
    env.reset()
    upper = torch.as_tensor(env.layout.upper, dtype=torch.float32)
    wp.to_torch(env._target_q).copy_(upper.expand(env.world_count, -1))
    seen = []

    def record(e: FallEnv, k: int) -> None:
        if k == 0:
            seen.append(e._drive_torque.numpy().copy())

    env.step(torch.zeros(env.world_count, 14), on_substep=record)
    return seen[0]


def test_half_effort_saturates_at_half_the_limit():
    limits = np.array([robot.ARM_JOINT_PARAMS[n[2:]][1] for n in robot.ACTUATED_JOINTS])
    full, half = first_substep_drive(1.0), first_substep_drive(0.5)
    np.testing.assert_allclose(np.abs(full), np.broadcast_to(limits, full.shape), rtol=1e-5)
    np.testing.assert_allclose(np.abs(half), np.broadcast_to(0.5 * limits, half.shape), rtol=1e-5)
    # the damage measure's ratings are the hardware's, whatever the motor
    assert robot.joint_ratings()[: len(limits)] == pytest.approx(list(limits))


def test_effort_scale_one_is_the_model_bit_for_bit():
    out = []
    for cfg in (EnvConfig(world_count=2, seed=3), EnvConfig(world_count=2, seed=3, effort_scale=1.0)):
        env = FallEnv(cfg, "cpu")
        env.reset()
        gen = torch.Generator().manual_seed(0)
        for _ in range(3):
            env.step(torch.rand(2, 14, generator=gen) * 2 - 1)
        out.append((env.state_0.body_q.numpy().copy(), env._r_ej.numpy().copy()))
    np.testing.assert_array_equal(out[0][0], out[1][0])
    np.testing.assert_array_equal(out[0][1], out[1][1])


@pytest.mark.parametrize("value", [0.0, -0.5, 1.5, True, "0.5"])
def test_bad_effort_scales_are_refused(value):
    with pytest.raises(ValueError, match="effort_scale"):
        EnvConfig(effort_scale=value)
