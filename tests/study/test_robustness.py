"""The robustness evaluation (issue #22): its rows, its refusals and one small paired run."""

from __future__ import annotations

import json

import numpy as np
import pytest

from warpfall import paths
from warpfall.sim.config import PERTURBATIONS, EnvConfig
from warpfall.study import robustness


def test_every_row_is_a_valid_perturbation():
    """Each row is an EnvConfig that differs from the model in exactly what its settings name."""
    default = EnvConfig()
    for name, settings in robustness.ROWS.items():
        cfg = EnvConfig(**settings)
        assert set(settings) <= set(PERTURBATIONS) | {"obs_noise_std", "tilt_deg"}, name
        changed = {k for k in settings if getattr(cfg, k) != getattr(default, k)}
        assert changed == set(settings), name
    assert robustness.ROWS["nominal"] == {}
    assert set(robustness.CPU_ROWS) <= set(robustness.ROWS)


def test_rows_are_checked_and_nominal_goes_first():
    assert robustness.check_rows(["push 0.3 m/s", "nominal"]) == ["nominal", "push 0.3 m/s"]
    with pytest.raises(ValueError, match=r"unknown robustness rows \['mass \+20 %'\].*accepted"):
        robustness.check_rows(["nominal", "mass +20 %"])


@pytest.mark.parametrize(
    "argv, match",
    [
        (["--rows", "bogus"], "unknown robustness rows"),
        (["--episodes", "0"], "--episodes"),
        (["--poses", "700"], "--poses"),
    ],
)
def test_bad_input_is_refused_before_any_simulation(argv, match, capsys, tmp_path):
    assert robustness.main([*argv, "--device", "cpu", "--out", str(tmp_path)]) == 2
    assert match in capsys.readouterr().err
    assert not any(tmp_path.iterdir())


def test_a_latency_row_pairs_free_fall_and_the_policy(tmp_path, monkeypatch):
    """One pose, the nominal model and one step of latency: free fall does not act, so its falls
    are the same under both rows (ratio 1, bit for bit), while the policy's change; both documents
    are complete and carry their provenance. (Episodes cut at 1.2 s, after the impact at ~0.85 s,
    to keep the test short.)"""
    short = {"episode_length_s": 1.2}
    rows = {"nominal": short, "latency 1 step": {"action_latency": 1, **short}}
    monkeypatch.setattr(robustness, "ROWS", rows)
    single = paths.POLICIES / "single.pt"
    argv = ["--rows", "nominal", "latency 1 step", "--poses", "260", "--episodes", "1", "--device", "cpu"]
    argv += ["--method", f"single={single}", "--out", str(tmp_path), "--no-progress"]
    assert robustness.main(argv) == 0
    doc = json.loads((tmp_path / "robustness.json").read_text())
    assert doc["complete"] and doc["provenance"]["device"] == "cpu" and doc["poses"] == 1
    nominal, late = doc["rows"]
    assert (nominal["name"], late["name"]) == ("nominal", "latency 1 step")
    assert late["settings"] == {"action_latency": 1, **short}
    assert late["free_fall"]["pose_mcf_N"] == nominal["free_fall"]["pose_mcf_N"]
    assert late["free_fall"]["mcf_ratio_to_nominal"] == 1.0
    d0, d1 = (r["methods"]["single"]["delta"][0] for r in (nominal, late))
    assert np.isfinite(d0) and np.isfinite(d1) and d0 != d1
    md = (tmp_path / "robustness.md").read_text()
    assert "| latency 1 step | single |" in md and "Incomplete" not in md
