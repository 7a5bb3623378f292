"""train.py --randomize: the perturbations drawn per episode go into the run's config and stay there."""

from __future__ import annotations

import dataclasses
import json

import pytest
from short_sim import load_train

from warpfall.sim.config import EnvConfig
from warpfall.study import training
from warpfall.study.training import args as training_args
from warpfall.study.training.randomize import PRESETS, parse_randomize
from warpfall.study.training.rundir import env_config_from, read_config

train = load_train()
pytestmark = pytest.mark.usefixtures("no_git")


def test_specs_parse_to_env_settings():
    assert parse_randomize(None) == {}
    assert parse_randomize("robust") == PRESETS["robust"]
    spec = "mass_scale=0.9:1.1,friction=0.7,action_latency=0:1,tilt_deg=0.5:5"
    assert parse_randomize(spec) == {
        "mass_scale": (0.9, 1.1),
        "friction": 0.7,
        "action_latency": (0, 1),
        "tilt_deg": (0.5, 5.0),
    }
    for preset in PRESETS.values():
        assert EnvConfig(**preset).perturbed()


@pytest.mark.parametrize(
    "spec, match",
    [
        ("sturdy", "neither a preset"),
        ("mass=0.9:1.1", "unknown knob 'mass'"),
        ("friction=a:b", "friction='a:b'"),
        ("mass_scale=1.2:0.8", "mass_scale"),
        ("action_latency=0:2", "action_latency"),
    ],
)
def test_bad_specs_are_refused_by_name(spec, match, capsys):
    with pytest.raises(ValueError, match=match):
        parse_randomize(spec)
    assert train.main(["--mode", "single", "--randomize", spec, "--device", "cpu"]) == 2
    assert match.split("=")[0].strip("'") in capsys.readouterr().err


@pytest.mark.usefixtures("short_sim")
def test_a_randomized_run_stores_its_perturbations_and_keeps_them_on_resume(tmp_path):
    """One CPU iteration with --randomize robust: the run is named apart, its config.json holds
    the ranges, a resume keeps them and refuses another --randomize."""
    run = tmp_path / "run"
    argv = ["--mode", "single", "--randomize", "robust", "--iterations", "1", "--run-dir", str(run)]
    assert train.main([*argv, "--num-envs", "8", "--mini-batch-size", "48", "--device", "cpu"]) == 0
    record = read_config(run)
    assert record["train_args"]["randomize"] == "robust"
    env = env_config_from(record)
    assert env.mass_scale == (0.9, 1.1) and env.action_latency == (0, 1)
    assert set(env.perturbed()) == set(PRESETS["robust"]) - {"tilt_deg"}
    assert json.loads((run / "config.json").read_text())["env"]["push_speed"] == [0.0, 0.3]
    resumed = training.run.resume_args(run, {"iterations": 2})
    assert resumed.randomize == "robust"
    assert env_config_from(read_config(run)) == env
    with pytest.raises(training.TrainError, match="--randomize mass_scale=1.1"):
        training_args.refuse_changes(
            resumed, dataclasses.replace(resumed, randomize="mass_scale=1.1"), "--resume"
        )
    assert training.method_name(training.TrainArgs(mode="single", randomize="robust")) == "single_robust"
    assert training.method_name(training.TrainArgs(mode="single")) == "single"
