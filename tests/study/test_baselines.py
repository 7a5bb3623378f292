"""``train.py --baselines``: the three baselines in one simulation, each exactly as alone (CPU).

Three lone trainings and one joint training of 4 worlds each, 2 iterations (the curriculum switches
its scenario after the first), on the short simulation of tests/short_sim.py: the checkpoints must
agree bit for bit (weights, optimiser state, learning rate, RNG state) and so must the curriculum's
schedule.
"""

from __future__ import annotations

import json

import pytest
import torch
from short_sim import cli_runner, load_train

from warpfall.study import training

train = load_train()

CPU = ["--num-envs", "4", "--mini-batch-size", "24", "--device", "cpu", "--iterations", "2"]  # 4 * 24 / 4
pytestmark = pytest.mark.usefixtures("short_sim", "no_git")


run_cli = cli_runner(train)


def test_baselines_together_train_exactly_as_alone(clustering_file, tmp_path, capsys):
    common = [*CPU, "--clustering", clustering_file, "--curriculum-max-iterations", 1]
    code, out = run_cli(["--baselines", "--run-dir", tmp_path / "together", *common], capsys)
    assert code == 0, out
    names = ["single_cluster_info_k4", "single", "curriculum"]  # the fixture's clustering: k = 4
    assert f"3 baselines concurrently ({', '.join(names)})" in out and "3 x 4 worlds" in out
    for block, (mode, name) in enumerate(zip(training.MODES[1:], names, strict=True)):
        code, out = run_cli(["--mode", mode, "--run-dir", tmp_path / "alone" / name, *common], capsys)
        assert code == 0, out
        alone = torch.load(tmp_path / "alone" / name / "model_1.pt", weights_only=True)
        together = torch.load(tmp_path / "together" / name / "model_1.pt", weights_only=True)
        assert together["num_obs"] == alone["num_obs"] == (56 if block == 0 else 52)
        for key, value in alone["model_state_dict"].items():
            assert torch.equal(value, together["model_state_dict"][key]), (name, key)
        for a, b in zip(
            alone["optimizer_state_dict"]["state"].values(),
            together["optimizer_state_dict"]["state"].values(),
            strict=True,
        ):
            assert all(torch.equal(a[x], b[x]) for x in a), name
        assert alone["learning_rate"] == together["learning_rate"]
        assert torch.equal(alone["rng_state"]["torch"], together["rng_state"]["torch"])
        config = json.loads((tmp_path / "together" / name / "config.json").read_text())
        assert config["concurrent"] == {"members": 3, "block": block, "member": block}
        assert (tmp_path / "together" / name / "policy_file.pt").is_file()
    schedules = [
        json.loads((tmp_path / where / "curriculum" / training.CURRICULUM_FILE).read_text())["transitions"]
        for where in ("alone", "together")
    ]
    assert schedules[0] == schedules[1] and [t["scenario"] for t in schedules[0]] == [1, 2, 3]
    code, out = run_cli(["--baselines", "--run-dir", tmp_path / "together", *common], capsys)
    assert code == 0 and "all 3 baselines have finished" in out
    with pytest.raises(SystemExit):  # one method at a time (argparse)
        run_cli(["--baselines", "--mode", "single", *CPU], capsys)
    code, out = run_cli(["--baselines", "--randomized-joints", 2, *CPU], capsys)
    assert code == 2 and "--baselines trains" in out
