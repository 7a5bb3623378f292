"""warpfall.study.evaluation.oracle: the objectives' ranking on made-up falls, its refusals before
any simulation, and one short CPU search under the wrist objective."""

from __future__ import annotations

import json

import numpy as np
import pytest

from warpfall.sim import robot
from warpfall.study.evaluation import oracle

WRIST = robot.joint_group_slots()["wrist"]  # both arms' wrist joints, rated 6 N m


def falls(wrist_peaks: list[list[float]], mcf: list[list[float]]) -> tuple[np.ndarray, ...]:
    """One pose's plans ``(1, C, E)``: Mcf [N], joint peaks [N m] with 1 N m on every joint but the
    given wrist peak on one wrist joint (the left arm's for odd plans), and faults where Mcf is NaN."""
    m = np.asarray(mcf, np.float64)[None]
    peak = np.ones((*m.shape, len(robot.LOADED_JOINTS)))
    for c, row in enumerate(wrist_peaks):
        peak[0, c, :, WRIST[3] if c % 2 else WRIST[0]] = row
    fault = ~np.isfinite(m)
    peak[fault] = np.nan
    return m, peak, fault


def test_a_plan_within_the_wrist_limit_ranks_above_every_plan_that_breaks_it():
    mcf, peak, fault = falls(
        # wrist peak per fall [N m] (rating 6): 2x exactly keeps the limit
        [[12.0, 12.0], [18.0, 6.0], [6.0, 9.0], [6.0, 6.0], [24.0, 6.0]],
        [[3000.0, 3000.0], [1000.0, 1000.0], [2000.0, 2400.0], [100.0, np.nan], [500.0, 500.0]],
    )
    score = oracle.plan_scores(mcf, peak, fault, "mcf_wrist", 2.0)
    # compliant plans by mean Mcf; breakers by their mean excess over 2x: (1 + 0) / 2, (2 + 0) / 2
    np.testing.assert_allclose(score[0], [3000.0, oracle.BREACH + 0.5, 2200.0, np.inf, oracle.BREACH + 1.0])
    assert np.argsort(score[0]).tolist() == [2, 0, 1, 4, 3]  # the faulted plan stays last
    # the Mcf objective ignores the wrists: the lowest Mcf first, the fault still last
    assert np.argsort(oracle.plan_scores(mcf, peak, fault, "mcf")[0]).tolist() == [4, 1, 2, 0, 3]
    # a looser limit lets plan 1 (3x once) in; plan 4 (4x once) still breaks it
    loose = oracle.plan_scores(mcf, peak, fault, "mcf_wrist", 3.0)[0]
    assert np.argsort(loose).tolist() == [1, 2, 0, 4, 3]
    with pytest.raises(ValueError, match="objective must be one of"):
        oracle.plan_scores(mcf, peak, fault, "force")


def test_wrist_stats_leave_faulted_falls_out():
    _, peak, fault = falls([[18.0, 6.0, 9.0, 30.0]], [[1.0, 1.0, 1.0, np.nan]])
    share, median = oracle.wrist_stats(peak[0, 0], fault[0, 0])
    assert share == pytest.approx(1 / 3) and median == pytest.approx(1.5)
    assert all(np.isnan(oracle.wrist_stats(peak[0, 0, 3:], fault[0, 0, 3:])))


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--objective", "mcf_wrist", "--wrist-limit", "0"], "--wrist-limit must be a finite number > 0"),
        (["--objective", "mcf_wrist", "--wrist-limit", "-1.5"], "got -1.5"),
        (["--objective", "mcf_wrist", "--wrist-limit", "nan"], "got nan"),
        (["--wrist-limit", "3"], "--wrist-limit applies to --objective mcf_wrist only"),
        (["--eval-episodes", "0"], "--eval-episodes must be a positive integer, got 0"),
    ],
)
def test_bad_options_are_refused_before_any_simulation(argv, message, tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(oracle, "search", lambda *a, **k: pytest.fail("searched"))
    assert oracle.main([*argv, "--device", "cpu", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err, err
    assert not any(tmp_path.iterdir())


def test_an_unknown_objective_is_refused(capsys):
    with pytest.raises(SystemExit) as exc:
        oracle.main(["--objective", "force"])
    assert exc.value.code == 2 and "invalid choice: 'force'" in capsys.readouterr().err


class Stop(Exception):
    """Raised by a stand-in search: the options were read, nothing simulates."""


def test_the_wrist_objective_has_its_own_default_folder(tmp_path, monkeypatch, capsys):
    seen = []

    def search(poses, device, cfg):
        seen.append(cfg)
        raise Stop

    monkeypatch.setattr(oracle, "RESULTS", tmp_path)
    monkeypatch.setattr(oracle, "search", search)
    with pytest.raises(Stop):
        oracle.main(["--device", "cpu", "--objective", "mcf_wrist", "--wrist-limit", "1.5"])
    assert (tmp_path / "cpu" / "oracle_wrist").is_dir() and not (tmp_path / "cpu" / "oracle").exists()
    assert seen[0].objective == "mcf_wrist" and seen[0].wrist_limit == 1.5
    with pytest.raises(Stop):
        oracle.main(["--device", "cpu"])
    assert (tmp_path / "cpu" / "oracle").is_dir() and seen[1].objective == "mcf"


def test_a_short_cpu_search_under_the_wrist_objective_reports_the_wrists(tmp_path, capsys):
    argv = ["--device", "cpu", "--objective", "mcf_wrist", "--poses", "10"]
    argv += ["--candidates", "2", "--episodes", "1", "--generations", "1", "--eval-episodes", "1"]
    assert oracle.main([*argv, "--out", str(tmp_path)]) == 0
    doc = json.loads((tmp_path / "oracle.json").read_text())
    assert doc["config"]["objective"] == "mcf_wrist" and doc["config"]["wrist_limit"] == 2.0
    assert doc["pose_ids"] == [10] and len(doc["wrist_over_2x_oracle"]) == 1
    for k in ("free", "oracle"):
        s = doc["summary"][k]
        assert s["wrist_over_2x"] in (0.0, 1.0) and s["wrist_median"] > 0, s
    assert doc["summary"]["free"]["mean_delta_m"] == 0.0
    # the best plan's score says whether its search falls kept the wrists within the limit
    assert (doc["search_best_score"][0] < oracle.BREACH) == (doc["search_best_wrist_max"][0] <= 2.0)
    md = (tmp_path / "oracle.md").read_text()
    assert "| wrist > 2x free fall (%) | wrist > 2x oracle (%) |" in md and "`mcf_wrist`" in md
    assert "- all poses above, oracle: mean Mcf" in md and "a wrist over 2x its rating in" in md
    assert "within 2x in all its falls on" in md
    assert (tmp_path / "oracle_plans.npz").is_file()
