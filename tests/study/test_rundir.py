"""``python -m warpfall.study.training.rundir``: a run's checkpoint as a policy file."""

import json
import shutil

import pytest
import torch

from warpfall import paths
from warpfall.study.methods import load_actor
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
