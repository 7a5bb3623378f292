"""``python -m warpfall.study.training.rundir``: a run's checkpoint as a policy file."""

import json
import shutil

import pytest
import torch

from warpfall import paths
from warpfall.sim.config import EnvConfig
from warpfall.study.protocol.methods import load_actor
from warpfall.study.training import rundir

RUN = paths.RESULTS / "ablation" / "gpu_h200" / "runs" / "default" / "single_j4"


@pytest.mark.skipif(
    not (RUN / "model_110.pt").is_file(), reason="the committed ablation checkpoint is absent"
)
def test_a_checkpoint_becomes_the_policy_file_of_its_run(tmp_path, capsys):
    run = tmp_path / "single_j4"
    shutil.copytree(RUN, run)
    out = tmp_path / "policies" / "single_j4.pt"
    rundir.main([str(run / "model_110.pt"), str(out)])
    assert capsys.readouterr().out.strip() == str(out)
    actor, meta = load_actor(out)
    record = json.loads((run / "config.json").read_text())
    assert meta["run_config"] == {k: v for k, v in record.items() if k != "resumes"}
    from_checkpoint, _ = load_actor(run / "model_110.pt")
    obs = torch.randn(64, meta["num_obs"])
    with torch.no_grad():
        assert torch.equal(actor(obs), from_checkpoint(obs))
    assert meta["iteration"] == 110


def test_a_missing_checkpoint_is_named(tmp_path, capsys):
    with pytest.raises(SystemExit):
        rundir.main([str(tmp_path / "model_7.pt"), str(tmp_path / "p.pt")])
    err = capsys.readouterr().err
    assert "model_7.pt does not exist" in err and "model_<it>.pt" in err
    stray = tmp_path / "model_7.pt"
    stray.write_bytes(b"")  # a file outside any run directory: named before torch reads it
    with pytest.raises(SystemExit):
        rundir.main([str(stray), str(tmp_path / "p.pt")])
    assert "is not a run directory of train.py" in capsys.readouterr().err
    assert not (tmp_path / "p.pt").exists()


def test_a_record_from_before_a_setting_gets_the_value_that_reproduces_it():
    """A run's config.json written before the ground rule's centre-of-mass bound existed resumes
    without it (None), as it was trained; a new config has the bound and refuses a bad one."""
    record = json.loads((RUN / "config.json").read_text()) if (RUN / "config.json").is_file() else None
    if record is not None:
        assert "ground_com_height" not in record["env"]
        cfg = rundir.env_config_from(record)
        assert cfg.ground_com_height is None and cfg.end_rule == "ground"
    assert EnvConfig().ground_com_height == 0.23
    with pytest.raises(ValueError, match="ground_com_height=0.0 must be a height > 0"):
        EnvConfig(ground_com_height=0.0)
