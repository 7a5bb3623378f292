"""The episode rules of FallEnv on real falls (CPU): dense against lump reward, the end rules, and
the per-block options that let variants train side by side."""

import numpy as np
import pytest
import torch

from warpfall.sim.config import EnvConfig
from warpfall.sim.env import FallEnv
from warpfall.sim.scenarios import grid_pose_boxes, pose_grid


@pytest.fixture(scope="module")
def falls():
    """Two paired free falls (same poses and perturbations) in each of three blocks: dense reward with
    the ground end rule, the lump with the ground rule, the lump with the time-limit-only rule."""
    env = FallEnv(EnvConfig(world_count=6, auto_reset=False, seed=2), device="cpu")
    lo, hi = grid_pose_boxes(pose_grid(), noise=False)
    env.set_pose_boxes(lo, hi, choice=np.array([10, 312] * 3, np.int32))
    env.set_rng_keys(np.array([0, 1] * 3, np.int32))
    env.set_block_options(
        [
            {"reward_mode": "dense", "end_rule": "ground"},
            {"reward_mode": "end", "end_rule": "ground"},
            {"reward_mode": "end", "end_rule": "time"},
        ]
    )
    env.reset()
    total = torch.zeros(6, dtype=torch.float64)
    eb = torch.zeros(6, dtype=torch.float64)
    first_damage = torch.full((6,), -1)  # control step of the first damage term
    end_step = torch.full((6,), -1)
    ended = torch.zeros(6, dtype=torch.bool)
    stats, limit = torch.zeros(6, 6), torch.zeros(6, dtype=torch.bool)
    for step in range(70):
        _, reward, done, timeout, info = env.step(torch.zeros(6, 14))
        total += reward.double()
        eb += info["reward_terms"]["eb"].double()
        first_damage[(info["reward_terms"]["eb"] != 0) & (first_damage < 0)] = step
        new = done & ~ended
        end_step[new] = step
        stats[new], limit[new] = env.episode_stats[new], info["time_limit"][new]
        assert not bool(timeout.any())  # no time limit is bootstrapped by default, and no fault
        ended |= done
    assert bool(ended.all())
    return {
        "com_height": env._com_height.numpy().copy(),  # [m] after the last step
        "total": total,
        "eb": eb,
        "first_damage": first_damage,
        "end_step": end_step,
        "stats": stats,
        "limit": limit,
    }


def test_dense_reward_sums_to_the_lump(falls):
    # the same falls: the dense episode sum equals the lump (to float32 summation), paid over several steps
    np.testing.assert_allclose(falls["total"][:2], falls["total"][2:4], rtol=1e-4)
    np.testing.assert_allclose(falls["eb"][:2], -0.005 * falls["stats"][:2, 0].double() / 100.0, rtol=1e-4)
    # dense pays from the step of the first ground contact on, the lump on the episode's last step only
    impact_step = (falls["stats"][:2, 4] / 0.08).floor().long()
    assert bool((falls["first_damage"][:2] <= impact_step).all())
    assert bool((falls["first_damage"][:2] < falls["end_step"][:2] - 10).all())
    np.testing.assert_array_equal(falls["first_damage"][2:4], falls["end_step"][2:4])


def test_ground_rule_ends_after_the_peak_and_before_the_limit(falls):
    s, limit = falls["stats"], falls["limit"]
    # pose 312 lies on the ground: the ground rule ends it early; pose 10 stays propped on its arms
    # (centre of mass 0.33 m, tilted 55 degrees) for the whole 5 s: not lying, so it runs to the limit
    lying, propped = [1, 3], [0, 2]
    assert bool((s[lying, 5] < 4.0).all()) and not bool(limit[lying].any())
    np.testing.assert_allclose(s[propped, 5], 5.04, atol=1e-4)
    assert bool(limit[propped].all())
    np.testing.assert_allclose(s[4:, 5], 5.04, atol=1e-4)  # the "time" block: at the 5.04 s limit
    assert bool(limit[4:].all())
    np.testing.assert_array_equal(s[:2, 2], s[4:, 2])  # Mcf up to the ground rule's end = the full 5 s one
    assert bool((s[lying, 5] - s[lying, 4] >= 1.25).all())  # it ended at least quiet_time after the peak
    com = falls["com_height"]
    assert bool((com[lying] < 0.23).all()) and bool((com[propped] > 0.3).all())


def test_block_options_are_checked():
    env = FallEnv(EnvConfig(world_count=4, auto_reset=False), device="cpu")
    with pytest.raises(ValueError, match="do not split into 3 equal blocks"):
        env.set_block_options([{}, {}, {}])
    with pytest.raises(ValueError, match="unknown world options \\['tilt_deg'\\]"):
        env.set_block_options([{"tilt_deg": (0, 0)}])
    with pytest.raises(ValueError, match="end_rule='sideways' is not one of"):
        env.set_block_options([{"end_rule": "sideways"}])
    with pytest.raises(ValueError, match="reward_mode='sparse' is not one of"):
        EnvConfig(reward_mode="sparse")


def test_end_rule_check_refuses_bad_input_before_any_fall(tmp_path, capsys):
    from warpfall.study.evaluation import end_rule as check

    blocker = tmp_path / "afile"
    blocker.write_text("not a folder")
    for argv, expected in (
        (["--episodes", "0"], "must be positive integers, got --episodes 0"),
        (["--every", "-1"], "must be positive integers"),
        (["--batch-worlds", "0"], "--batch-worlds must be positive integers, got --batch-worlds 0"),
        (["--out", str(blocker / "x")], "cannot write there (Not a directory)"),
        (["--device", "cuda:9"], "cuda:9"),
    ):
        assert check.main(["--device", "cpu", *argv] if "--device" not in argv else argv) == 2
        assert expected in capsys.readouterr().err
