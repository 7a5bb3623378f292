"""scripts/make_report.py: the ten-iteration means its noise-bound tables and plot are read from."""

from __future__ import annotations

import importlib.util
import shutil
import sys
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "make_report.py"


@pytest.fixture(scope="module")
def make_report():
    spec = importlib.util.spec_from_file_location("make_report", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_trailing_means_by_hand(make_report):
    # n = 3: from iteration 0 + 2 on, the mean of the present values among i-2..i (4 is missing)
    curve = {0: 1.0, 1: 2.0, 2: 3.0, 3: 4.0, 5: 6.0}
    assert make_report.trailing_means(curve, n=3) == {2: 2.0, 3: 3.0, 5: 5.0}
    # a run that starts later (a resumed one) counts its window from its own first iteration
    assert make_report.trailing_means({10: 1.0, 11: 3.0}, n=2) == {11: 2.0}
    assert make_report.trailing_means({10: 1.0}, n=2) == {}


def test_committed_report_is_what_the_script_makes_of_the_committed_results(make_report, tmp_path,
                                                                          monkeypatch):
    """results/REPORT.md is regenerated, not edited: the script on the committed runs, results and
    policies (README: `python scripts/make_report.py --runs results/training_runs ...`) writes it
    again byte for byte."""
    root = SCRIPT.parents[1]
    res = tmp_path / "results"  # the same folder name: the report names its files under it
    shutil.copytree(root / "results", res, ignore=shutil.ignore_patterns("videos"))
    (res / "REPORT.md").unlink()
    monkeypatch.setattr(sys, "argv", ["make_report.py", "--runs", str(res / "training_runs"),
                                      "--results", str(res), "--policies", str(root / "policies")])
    make_report.main()
    assert (res / "REPORT.md").read_text() == (root / "results" / "REPORT.md").read_text()
