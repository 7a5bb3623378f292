"""scripts/gpu_train.sh's ``robustness`` stage in a scratch device tree: which policy files the
table gets. ``python -m warpfall.study.evaluation.robustness`` is replaced by a stand-in that logs
its arguments (the real one is tested in tests/study/)."""

from __future__ import annotations

from pathlib import Path

import pytest
from gpu_train_stage import device_tree, run_stage

from warpfall import paper

SHIM = """#!/bin/sh
if [ "$1" = -m ] && [ "$2" = warpfall.study.evaluation.robustness ]; then
  shift 2; for a in "$@"; do echo "$a"; done >> "$SHIM_LOG"
  while [ $# -gt 0 ]; do [ "$1" = --out ] && mkdir -p "$2"; shift; done
  exit 0
fi
exec {python} "$@"
"""


@pytest.fixture
def tree(tmp_path: Path) -> Path:
    """A device tree slimmed for ``robustness``: the committed policies of the table only."""
    root = device_tree(tmp_path, SHIM)
    names = [m.policy for m in paper.METHODS if m.policy.endswith(".pt")]
    names += ["multi/cluster_0.pt", "motivating/single_j4.pt", "randomized/single_j4.pt"]
    for name in names:
        (root / "policies" / name).parent.mkdir(parents=True, exist_ok=True)
        (root / "policies" / name).write_text("committed")
    return root


def methods(calls: list[str]) -> dict[str, str]:
    """NAME -> PATH of the logged ``--method NAME=PATH`` arguments."""
    specs = [calls[i + 1] for i, a in enumerate(calls) if a == "--method"]
    return dict(spec.split("=", 1) for spec in specs)


def test_the_committed_randomised_policy_is_a_row_on_a_fresh_machine(tree: Path) -> None:
    """A fresh machine trained no `randomized`: the table takes the committed file."""
    _, out, calls = run_stage(tree, ["robustness", "10"], 540)
    got = methods(calls)
    assert got["Single policy, 4 joints, randomised"] == "policies/randomized/single_j4.pt"
    assert got["Single policy, 4 joints (§IV-D)"] == "policies/motivating/single_j4.pt"
    assert {m.name for m in paper.METHODS} <= set(got)
    assert calls[calls.index("--episodes") + 1] == "10" and "--continue" not in calls
    assert (out / "robustness.tgz").is_file()


def test_this_machines_randomised_policy_comes_first(tree: Path) -> None:
    trained = tree / "runs" / "policies" / "randomized" / "single_j4.pt"
    trained.parent.mkdir(parents=True)
    trained.write_text("trained here")
    (tree / "runs" / "robustness").mkdir()
    (tree / "runs" / "robustness" / "robustness.json").write_text("{}")  # an unfinished table
    _, _, calls = run_stage(tree, ["robustness", "10"], 540)
    assert methods(calls)["Single policy, 4 joints, randomised"] == "runs/policies/randomized/single_j4.pt"
    assert "--continue" in calls
