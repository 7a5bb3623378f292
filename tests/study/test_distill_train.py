"""``train.py --distill``: the gate, the refusals before any simulation, one tiny run on the FallEnv.

The teachers are fake 2-member sets of constant-action actors on the session's random clustering
(conftest ``clustering_file``, k in {2, 4}); only :func:`test_distill_run_and_resume` steps the
physics (8 worlds, 1 + 1 iterations, the short simulation of tests/short_sim.py).
"""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from short_sim import cli_runner, load_train
from torch import nn

from warpfall.ppo import PolicyConfig, TrainConfig
from warpfall.ppo.model import EmpiricalNormalization, mlp
from warpfall.study import training
from warpfall.study.clustering import load_clustering
from warpfall.study.protocol.methods import POLICY_FORMAT, load_actor
from warpfall.study.training import distill as training_distill
from warpfall.study.training.teacher import GatedTeacher

train = load_train()
pytestmark = pytest.mark.usefixtures("no_git")

CPU = ["--num-envs", "8", "--mini-batch-size", "48", "--device", "cpu"]
CONSTANTS = (0.5, -0.25)  # member c acts CONSTANTS[c] on every joint


def fake_member(path, constant, pose_ids=None, num_obs=52):
    """A policy file whose actor outputs ``constant`` everywhere (last layer's weights zero)."""
    hidden = (8,)
    holder = nn.Module()
    holder.obs_normalizer, holder.actor = EmpiricalNormalization(num_obs), mlp(num_obs, hidden, 14, "elu")
    with torch.no_grad():
        holder.actor[-1].weight.zero_()
        holder.actor[-1].bias.fill_(constant)
    data = {
        "format": POLICY_FORMAT,
        "actor_state_dict": holder.state_dict(),
        "num_obs": num_obs,
        "num_actions": 14,
        "config": TrainConfig(policy=PolicyConfig(hidden_dims=hidden)).to_dict(),
        "iteration": 0,
    }
    if pose_ids is not None:
        data["run_config"] = {"scenario": {"pose_ids": [int(p) for p in pose_ids]}}
    torch.save(data, path)
    return path


def fake_set(folder, clustering_file, k=2, swap=False, num_obs=52):
    """A k-member multi-policy folder trained (as its files say) on the clustering's clusters."""
    clustering = load_clustering(clustering_file)
    folder.mkdir(parents=True, exist_ok=True)
    for c in range(k):
        poses = clustering.poses_of(2, (1 - c) if swap else c) if k == 2 else None
        fake_member(folder / f"cluster_{c}.pt", CONSTANTS[c % 2], poses, num_obs)
    members = {str(c): f"cluster_{c}.pt" for c in range(k)}
    (folder / "manifest.json").write_text(json.dumps({"k": k, "members": members}))
    return folder


run_cli = cli_runner(train)


def test_gate_routes_each_world_to_its_member(tmp_path):
    members = [load_actor(fake_member(tmp_path / f"m{c}.pt", v))[0] for c, v in enumerate((*CONSTANTS, 2.0))]
    cluster_id = torch.tensor([0, 1, 1, 0, 2], dtype=torch.int32)
    gate = GatedTeacher(members, cluster_id, clip=1.0)
    labels = gate(torch.randn(5, 52))
    assert labels[:, 0].tolist() == [0.5, -0.25, -0.25, 0.5, 1.0]  # member 2's 2.0 clipped to the env's 1
    assert torch.equal(labels, labels[:, :1].expand(5, 14))
    cluster_id.copy_(torch.tensor([1, 1, 0, 0, 0]))  # a reset rewrites the env's ids in place
    assert gate(torch.randn(5, 52))[:, 0].tolist() == [-0.25, -0.25, 0.5, 0.5, 0.5]


@pytest.mark.parametrize("case", ["file", "no_manifest", "no_such_k", "wrong_poses", "one_hot"])
def test_bad_teachers_are_refused_before_any_simulation(case, clustering_file, tmp_path, capsys):
    folder = tmp_path / "multi"
    expected = {
        "file": "not a folder; it takes a multi-policy folder",
        "no_manifest": "manifest.json not found",
        "no_such_k": "has k=3 members but the clustering",
        "wrong_poses": "the clustering does not match the multi-policy",
        "one_hot": "takes 56 observations but this environment gives 52",
    }[case]
    if case == "file":
        folder = fake_member(tmp_path / "single.pt", 0.1)
    elif case == "no_manifest":
        folder.mkdir()
    else:
        fake_set(
            folder,
            clustering_file,
            k=3 if case == "no_such_k" else 2,
            swap=case == "wrong_poses",
            num_obs=56 if case == "one_hot" else 52,
        )
    run = tmp_path / "run"
    argv = ["--distill", folder, "--clustering", clustering_file, "--run-dir", run, *CPU]
    code, out = run_cli(argv, capsys)
    assert code == 2 and expected in out and "Traceback" not in out, out
    assert not run.exists()


def test_distill_flag_combinations(clustering_file, tmp_path, capsys):
    folder = fake_set(tmp_path / "multi", clustering_file)
    with pytest.raises(SystemExit) as exc:  # argparse: one method
        train.main(["--distill", str(folder), "--mode", "curriculum"])
    assert exc.value.code == 2
    code, out = run_cli(["--distill", folder, "--randomized-joints", 2, *CPU], capsys)
    assert code == 2 and "--distill trains one student" in out
    code, out = run_cli(["--distill", folder, "--beta-iterations", -1, *CPU], capsys)
    assert code == 2 and "--beta-iterations must be 0 or more" in out
    args, teacher = training_distill.resolve_distill_args(
        training.TrainArgs(distill=folder, clustering=clustering_file, randomize="robust", device="cpu")
    )
    assert teacher.k == 2 and args.iterations == training.DISTILL_ITERATIONS
    assert args.run_dir == training.RUNS / "student_k2_robust" and args.num_envs == 16
    env_cfg, _ = training.run_configs(args)
    assert env_cfg.action_latency == (0, 1) and env_cfg.num_clusters == 0  # the preset, no one-hot


@pytest.mark.usefixtures("short_sim")
def test_distill_run_and_resume(clustering_file, tmp_path, capsys, monkeypatch):
    """1 iteration, then --resume to 2: the run directory, the gate on the real env's lookup, the
    policy file evaluate.py reads, TensorBoard's distillation loss; a changed teacher is refused."""
    seen = []

    class Recording(GatedTeacher):
        def forward(self, obs):
            out = super().forward(obs)
            if not seen:
                seen.append((obs.clone(), self.cluster_id.clone(), out.clone()))
            return out

    monkeypatch.setattr(training_distill, "GatedTeacher", Recording)
    folder = fake_set(tmp_path / "multi", clustering_file)
    run = tmp_path / "student"
    argv = ["--distill", folder, "--clustering", clustering_file, "--run-dir", run, "--iterations", 1]
    code, out = run_cli([*argv, *CPU], capsys)
    assert code == 0, out
    config = json.loads((run / "config.json").read_text())
    assert config["method"] == "student_k2" and config["teacher"]["k"] == 2
    assert config["distill"]["beta_iterations"] == 10 and config["env"]["num_clusters"] == 0
    # each world's label is its start pose's cluster member: the clustering's own interval rule
    obs, cluster_id, labels = seen[0]
    clusters = load_clustering(clustering_file).cluster_of(obs[:, :4].double().numpy(), 2)
    assert np.array_equal(cluster_id.numpy(), clusters)
    assert torch.equal(labels[:, 0], torch.tensor(CONSTANTS)[cluster_id.long()])

    code, out = run_cli(["--resume", run, "--iterations", 2], capsys)
    assert code == 0 and "resuming from" in out and "warning" not in out, out
    assert sorted(p.name for p in run.glob("*.pt")) == [
        "dagger_buffer_1.pt",
        "model_0.pt",
        "model_1.pt",
        "policy.pt",
        "policy_file.pt",
    ]
    actor, meta = load_actor(run / "policy_file.pt", num_obs=52)
    assert meta["iteration"] == 1 and meta["run_config"]["teacher"]["k"] == 2
    assert tuple(meta["config"]["policy"]["hidden_dims"]) == (512, 256, 128)  # the paper's network
    events = b"".join(p.read_bytes() for p in run.glob("events.out.tfevents.*"))
    assert b"Loss/distillation" in events and b"Distill/beta" in events

    fake_member(folder / "cluster_0.pt", 0.3, load_clustering(clustering_file).poses_of(2, 0))
    code, out = run_cli(["--resume", run, "--iterations", 3], capsys)
    assert code == 2 and "are not the ones this student was distilled from" in out
