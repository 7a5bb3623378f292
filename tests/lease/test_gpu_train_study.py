"""scripts/gpu_train.sh's ``study`` stage with ``EVALUATE=<E>``, run here in a scratch folder laid
out as the device's tree: the evaluation comes after the save only when every run is done and time
is left, on the committed policies with the machine's new ones over them. ``evaluate.py`` is
replaced by a stand-in that logs its arguments (the real one is tested in test_evaluation.py)."""

from __future__ import annotations

import json
import shutil
import subprocess
import tarfile
from pathlib import Path

import pytest
from gpu_train_stage import device_tree, run_study
from test_budget import BASELINES, MEMBERS, MOTIVATING, clusters_json

from warpfall.study.report.sources import committed_path

# A stand-in for `python`: `python evaluate.py ...` logs its arguments and writes a marker in
# --out; anything else goes to this interpreter.
SHIM = """#!/bin/sh
if [ "$1" = evaluate.py ]; then
  shift; echo "$*" >> "$SHIM_LOG"
  while [ $# -gt 0 ]; do [ "$1" = --out ] && mkdir -p "$2" && echo made > "$2/marker"; shift; done
  exit 0
fi
exec {python} "$@"
"""


@pytest.fixture
def tree(tmp_path: Path) -> Path:
    """A device tree at s = 0.25: every run finished except what a test removes from
    ``checkpoints/finished.json``; committed policies (``old``) and one new policy of this machine."""
    root = device_tree(tmp_path, SHIM)
    clusters_json(root / "results" / "clusters.json", 12)
    its = {**{m: 75 for m in MEMBERS}, "t3_large": 75, "t3_small": 75, **{m: 125 for m in MOTIVATING}}
    its.update({b: 1300 for b in BASELINES})
    (root / "checkpoints").mkdir()
    finished = {name: {"iterations": n, "fraction": 0.25} for name, n in its.items()}
    (root / "checkpoints" / "finished.json").write_text(json.dumps(finished))
    for name in ["multi/cluster_0", "single", "single_cluster_info", *MOTIVATING]:
        (root / "policies" / f"{name}.pt").parent.mkdir(parents=True, exist_ok=True)
        (root / "policies" / f"{name}.pt").write_text("old")
    (root / "runs" / "policies").mkdir(parents=True)
    (root / "runs" / "policies" / "single.pt").write_text("new")  # trained on this machine
    return root


def study(root: Path, seconds_to_deadline: int) -> tuple[str, Path, list[str]]:
    """Run the study stage with EVALUATE=20; (output, $OUT, the stand-in's logged calls)."""
    return run_study(root, seconds_to_deadline, EVALUATE="20")


def test_the_call_that_ends_the_study_evaluates_the_merged_policies(tree: Path) -> None:
    text, out, calls = study(tree, 540)
    assert (out / "study.json").is_file() and (out / "results.tgz").is_file()
    merged = tree / "runs" / "merged" / "policies"
    assert (merged / "single.pt").read_text() == "new"  # this machine's policy wins
    assert (merged / "multi" / "cluster_0.pt").read_text() == "old"
    assert (merged / "single_cluster_info.pt").read_text() == "old"
    rest = "--episodes 20 --policies runs/merged/policies --out runs/results --no-progress"
    assert calls[:2] == [f"--all-poses {rest}", f"--cluster-groups {rest}"]
    j1, j4 = calls[2:]  # §IV-D: j1 on scenario 1's 5 poses, j4 on all 625
    assert "single_j1=runs/merged/policies/motivating/single_j1.pt" in j1 and "--poses" in j1
    assert "single_j4=runs/merged/policies/motivating/single_j4.pt" in j4 and "--poses" not in j4
    assert "--episodes 20 --out runs/results/motivating/j4" in j4
    with tarfile.open(out / "results.tgz") as tar:
        assert {"runs/results/marker", "runs/results/motivating/j4/marker"} <= set(tar.getnames())
    assert "[section iv-d:" in text
    # the report finds the committed twin of each evaluated file (its `policies` folder's part)
    assert committed_path("runs/merged/policies/single.pt", Path("policies")) == Path("policies/single.pt")


def test_no_evaluation_while_runs_are_left_or_time_is_short(tree: Path) -> None:
    text, out, calls = study(tree, 200)  # every run done, but under EVAL_NEEDS (240 s) left
    assert "under EVAL_NEEDS=240: the next call" in text
    assert calls == [] and not (out / "results.tgz").exists() and (out / "study.json").is_file()

    finished = tree / "checkpoints" / "finished.json"
    data = json.loads(finished.read_text())
    for name in BASELINES:
        del data[name]  # not started: the loop stops before them (under 120 s to DEADLINE)
    finished.write_text(json.dumps(data))
    shutil.rmtree(tree / "runs")
    text, out, calls = study(tree, 60)
    assert "deadline: baselines and the rest wait for the next call" in text
    assert "evaluate: the study is not done yet (baselines)" in text
    assert calls == [] and not (out / "results.tgz").exists()


def test_no_evaluation_without_the_committed_policies(tree: Path) -> None:
    shutil.rmtree(tree / "policies")  # a tree slimmed with `study`, not `study-evaluate`
    text, out, calls = study(tree, 540)
    assert "no committed policies/ in the tree: slim study-evaluate" in text
    assert calls == [] and not (out / "results.tgz").exists()


@pytest.mark.parametrize("commit", ["C", "", "HEAD", "abc12"])
def test_a_commit_that_is_not_a_hash_is_refused(tmp_path: Path, commit: str) -> None:
    """The commit goes into every table's provenance, so a placeholder is refused before any work."""
    root = device_tree(tmp_path, SHIM)
    res = subprocess.run(
        ["bash", "scripts/gpu_train.sh", commit, "robustness", "4"], cwd=root, capture_output=True, text=True
    )
    assert res.returncode == 2
    assert f"COMMIT '{commit}' is not a commit hash" in res.stderr
    assert "git rev-parse --short HEAD" in res.stderr
    assert not (root / "runs").exists()
