"""``python -m lease.budget interim``: the stored members' policy files at their checkpoint or at a
snapshot, with the multi-policy's manifest, read back as evaluate.py reads policies/multi; and its
refusals, before it writes anything."""

from __future__ import annotations

import json

import pytest
import torch
from ppo_toy import PointMassEnv

from lease.budget.__main__ import main
from lease.budget.packing import pack_bytes
from warpfall.ppo import OnPolicyRunner, PolicyConfig, PPOConfig, RunnerConfig, TrainConfig
from warpfall.study.protocol.manifest import read_manifest
from warpfall.study.protocol.methods import load_actor


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):
    """A real checkpoint of two iterations (model_1.pt) of a small PPO run."""
    run = tmp_path_factory.mktemp("run")
    cfg = TrainConfig(
        policy=PolicyConfig(hidden_dims=(8,)),
        ppo=PPOConfig(mini_batch_size=192),
        runner=RunnerConfig(seed=0, save_interval=1000),
    )
    runner = OnPolicyRunner(PointMassEnv(num_envs=16, seed=0), cfg, run_dir=run)
    runner.learn(2)
    runner.close()
    return run / "model_1.pt"


def store_with_members(root, checkpoint, k=2):
    """``checkpoints/multi/cluster_<c>/`` as the store keeps them: config, packed checkpoint, and a
    snapshot (a policy file made from the same checkpoint) at iteration 0 for member 0 only."""
    from warpfall.study.protocol.methods import save_policy_file

    snapshot = save_policy_file(checkpoint, root / "snapshot.pt")
    for c in range(k):
        folder = root / "checkpoints" / "multi" / f"cluster_{c}"
        folder.mkdir(parents=True)
        (folder / "config.json").write_text(json.dumps({"train_args": {"iterations": 300}}))
        (folder / "model_1.pt.bsz").write_bytes(pack_bytes(checkpoint.read_bytes()))
        if c == 0:
            (folder / "policy_0.pt.bsz").write_bytes(pack_bytes(snapshot.read_bytes()))
    return root / "checkpoints"


def test_members_at_their_checkpoint_read_as_a_multi_policy(tmp_path, checkpoint, capsys):
    store = store_with_members(tmp_path, checkpoint)
    out = tmp_path / "interim"
    assert main(["interim", "multi", "--store", str(store), "--out", str(out)]) == 0
    assert "manifest.json: the 2 members as one multi-policy" in capsys.readouterr().out
    manifest, files = read_manifest(out)
    assert manifest["members"] == {"0": "cluster_0.pt", "1": "cluster_1.pt"}
    assert files == [out / "cluster_0.pt", out / "cluster_1.pt"]
    for c in range(2):
        policy = torch.load(out / f"cluster_{c}.pt", weights_only=False)
        assert policy["iteration"] == 1 and policy["run_config"] == {"train_args": {"iterations": 300}}
        load_actor(out / f"cluster_{c}.pt")
    record = json.loads((out / "interim.json").read_text())
    assert record["files"]["cluster_1.pt"]["from"] == "model_1.pt.bsz"
    assert record["files"]["cluster_1.pt"]["iteration"] == 1


def test_refusals_name_the_fix_and_write_nothing(tmp_path, checkpoint, capsys):
    store = store_with_members(tmp_path, checkpoint)
    out = tmp_path / "interim"
    # member 1 has no snapshot 0: refused before member 0's is written
    assert main(["interim", "multi", "--store", str(store), "--out", str(out), "--at", "0"]) == 2
    err = capsys.readouterr().err
    assert "multi/cluster_1: no policy_0.pt.bsz in the store (it holds [])" in err and not out.exists()
    assert main(["interim", "multi", "--store", str(store), "--out", str(out), "--at", "last"]) == 2
    assert "--at 'last': give checkpoint" in capsys.readouterr().err
    assert main(["interim", "single", "--store", str(store), "--out", str(out)]) == 2
    assert "no stored run there" in capsys.readouterr().err
    out.mkdir()
    (out / "old.pt").write_bytes(b"x")
    assert main(["interim", "multi", "--store", str(store), "--out", str(out)]) == 2
    assert "holds files already" in capsys.readouterr().err
