"""DAgger distillation on the toy env: the loss by hand, the buffer, β, learning, exact resume."""

from __future__ import annotations

import pytest
import torch
from ppo_toy import PointMassEnv

from warpfall.ppo import (
    CheckpointError,
    DAggerBuffer,
    DistillConfig,
    DistillRunner,
    OnPolicyRunner,
    PolicyConfig,
    PPOConfig,
    RunnerConfig,
    TrainConfig,
    distillation_loss,
    load_policy,
)

# a = W^T o: push towards the target, brake the velocity ([p, v, g] -> force)
W = torch.tensor([[-1.0, 0.0], [0.0, -1.0], [-0.5, 0.0], [0.0, -0.5], [1.0, 0.0], [0.0, 1.0]])


@pytest.fixture(autouse=True)
def one_thread():
    """Tiny networks: one thread is faster, and much faster on a shared 2-core machine."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


def linear_teacher(obs: torch.Tensor) -> torch.Tensor:
    return obs @ W


def make_runner(run_dir, distill=None, save_interval=1000, teacher=linear_teacher, seed=7):
    cfg = TrainConfig(
        policy=PolicyConfig(hidden_dims=(32, 32)),
        ppo=PPOConfig(mini_batch_size=96),  # 16 envs * 24 steps = 384 samples -> 4 mini-batches
        runner=RunnerConfig(seed=seed, save_interval=save_interval),
    )
    env = PointMassEnv(num_envs=16, episode_length=30, seed=3)
    distill = distill or DistillConfig(beta_iterations=2, buffer_rollouts=2, learning_rate=3e-3)
    return DistillRunner(env, teacher, cfg, distill, run_dir=run_dir)


def test_loss_by_hand():
    student = torch.tensor([[1.0, 0.0], [0.0, 2.0]])
    teacher = torch.tensor([[0.0, 0.0], [1.0, 0.0]])
    # (1² + 0² + 1² + 2²) / (2 samples x 2 actions) = 6 / 4
    assert distillation_loss(student, teacher).item() == pytest.approx(1.5)
    assert distillation_loss(teacher, teacher).item() == 0.0


def test_buffer_keeps_the_latest_samples_and_round_trips():
    buf = DAggerBuffer(5, num_obs=1, num_actions=1, device="cpu")
    buf.add(torch.tensor([[0.0], [1.0], [2.0]]), torch.tensor([[10.0], [11.0], [12.0]]))
    assert (len(buf), buf.next) == (3, 3)
    buf.add(torch.tensor([[3.0], [4.0], [5.0]]), torch.tensor([[13.0], [14.0], [15.0]]))
    assert (len(buf), buf.next) == (5, 1)  # the oldest sample (0) overwritten by 5
    assert buf.obs.flatten().tolist() == [5.0, 1.0, 2.0, 3.0, 4.0]
    assert (buf.labels - buf.obs).flatten().tolist() == [10.0] * 5  # pairs stay together
    obs, labels = buf.sample(64)
    assert set(obs.flatten().tolist()) <= {1.0, 2.0, 3.0, 4.0, 5.0} and torch.equal(
        labels - obs, obs * 0 + 10
    )
    copy = DAggerBuffer(5, 1, 1, "cpu")
    copy.load_state_dict(buf.state_dict())
    assert torch.equal(copy.obs, buf.obs) and (len(copy), copy.next) == (5, 1)
    with pytest.raises(ValueError, match="does not fit"):
        DAggerBuffer(4, 1, 1, "cpu").load_state_dict(buf.state_dict())


def test_beta_schedule():
    cfg = DistillConfig(beta_start=0.8, beta_iterations=4)
    assert [cfg.beta(i) for i in range(6)] == pytest.approx([0.8, 0.6, 0.4, 0.2, 0.0, 0.0])
    assert DistillConfig(beta_iterations=0).beta(0) == 0.0
    with pytest.raises(ValueError, match="beta_start"):
        DistillConfig(beta_start=1.5)


def test_beta_one_acts_with_the_teacher_only(tmp_path):
    runner = make_runner(tmp_path, DistillConfig(beta_start=1.0, beta_iterations=5, buffer_rollouts=1))
    env, acted = runner.env, []
    step = env.step
    env.step = lambda a: (acted.append((env._obs.clone(), a.clone())), step(a))[1]
    record = runner.learn(1)[0]
    runner.close()
    assert record["Distill/teacher_fraction"] == 1.0 and record["Distill/beta"] == 1.0
    for obs, actions in acted:
        assert torch.allclose(actions, linear_teacher(obs))
    assert len(runner.alg.buffer) == 16 * 24


def test_dagger_moves_the_student_to_a_linear_teacher(tmp_path):
    """The on-policy imitation error falls by more than 10x in 12 iterations; the student file acts
    like the teacher on fresh states."""
    runner = make_runner(tmp_path)
    history = runner.learn(12)
    runner.close()
    first, last = history[0]["Loss/distillation_rollout"], history[-1]["Loss/distillation_rollout"]
    assert last < 0.1 * first, (first, last)
    assert history[-1]["Distill/beta"] == 0.0 and history[-1]["Distill/teacher_fraction"] == 0.0
    policy = load_policy(tmp_path / "model_11.pt")  # the PPO checkpoint reader takes it
    obs = PointMassEnv(num_envs=256, seed=11).reset()
    assert distillation_loss(policy(obs), linear_teacher(obs)).item() < 0.05


def test_critic_learns_on_the_rollouts(tmp_path):
    history = make_runner(tmp_path).learn(12)
    assert history[-1]["Critic/explained_variance"] > 0.3  # a critic of the student's returns
    off = make_runner(tmp_path / "off", DistillConfig(train_critic=False, buffer_rollouts=1)).learn(2)
    assert off[-1]["Loss/value"] == 0.0


def test_resume_continues_exactly(tmp_path):
    """2 + 2 iterations with a resume in between give the 4-iteration run's weights bit for bit:
    optimiser, normaliser, RNGs, env and the DAgger buffer all come back."""
    whole = make_runner(tmp_path / "a")
    expected = whole.learn(4)[3]
    whole.close()

    first = make_runner(tmp_path / "b")
    first.learn(2)
    first.close()
    assert sorted(p.name for p in (tmp_path / "b").glob("*.pt")) == [
        "dagger_buffer_1.pt",  # iteration 0's buffer went once iteration 1's checkpoint was there
        "model_0.pt",
        "model_1.pt",
    ]
    resumed = make_runner(tmp_path / "b")
    assert resumed.resume() == tmp_path / "b" / "model_1.pt" and resumed.buffer_restored
    got = resumed.learn(2)[1]
    resumed.close()
    for key in ("Loss/distillation", "Loss/distillation_rollout", "Loss/value", "Train/mean_reward"):
        assert got[key] == expected[key], key
    for name, tensor in whole.student.state_dict().items():
        assert torch.equal(tensor, resumed.student.state_dict()[name]), name
    # only the latest buffer is kept
    assert sorted(p.name for p in (tmp_path / "b").glob("dagger_buffer_*")) == ["dagger_buffer_3.pt"]


def test_resume_without_the_buffer_and_foreign_checkpoints(tmp_path):
    runner = make_runner(tmp_path, save_interval=1)
    runner.learn(2)
    runner.close()
    again = make_runner(tmp_path)
    again.load(tmp_path / "model_0.pt")  # its buffer was replaced by iteration 1's
    assert not again.buffer_restored and len(again.alg.buffer) == 0 and again.iteration == 1

    cfg = TrainConfig(policy=PolicyConfig(hidden_dims=(32, 32)), ppo=PPOConfig(mini_batch_size=96))
    ppo = OnPolicyRunner(PointMassEnv(num_envs=16), cfg, run_dir=tmp_path / "ppo")
    ppo.learn(1)
    ppo.close()
    with pytest.raises(CheckpointError, match="not a distillation checkpoint"):
        make_runner(tmp_path / "x").load(tmp_path / "ppo" / "model_0.pt")
