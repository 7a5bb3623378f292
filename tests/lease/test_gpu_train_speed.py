"""scripts/gpu_train.sh's ``speed_ab`` and ``variants`` stages in a scratch device tree: the commands
the GPU call runs. The bench and the accuracy are replaced by a stand-in that logs its arguments
(the real ones are tested in tests/study/test_bench.py and test_accuracy.py)."""

from __future__ import annotations

import tarfile
from pathlib import Path

from gpu_train_stage import device_tree, run_stage

SHIM = """#!/bin/sh
case "$2" in
  warpfall.study.evaluation.bench|warpfall.study.evaluation.accuracy)
    echo "$2 $(printf '<%s>' "$@")" >> "$SHIM_LOG"
    while [ $# -gt 0 ]; do [ "$1" = --out ] && mkdir -p "$2" && echo made > "$2/marker"; shift; done
    exit 0;;
esac
exec {python} "$@"
"""


def test_speed_ab_times_the_checked_sampler_then_todays(tmp_path: Path) -> None:
    root = device_tree(tmp_path, SHIM)
    text, out, calls = run_stage(root, ["speed_ab"], 540)
    before, after = calls
    for call in (before, after):
        assert call.startswith("warpfall.study.evaluation.bench ")
        for flag in ("--members", "--baselines", "--graph-update", "--step-series", "--profile"):
            assert f"<{flag}>" in call
    assert "<--checked-sampler>" in before and "<runs/speed_ab/before>" in before
    assert "<--checked-sampler>" not in after and "<runs/speed_ab/after>" in after
    with tarfile.open(out / "speed_ab.tgz") as tar:
        assert {"runs/speed_ab/before/marker", "runs/speed_ab/after/marker"} <= set(tar.getnames())
    assert "[before:" in text and "[after:" in text


def test_variants_times_and_checks_the_same_variants(tmp_path: Path) -> None:
    root = device_tree(tmp_path, SHIM)
    _, out, calls = run_stage(root, ["variants"], 540)
    speed, accuracy = calls
    variants = "<--variant><exclude_pairs=left_right><--variant><joint_friction=damping>"
    variants += "<--variant><cone=elliptic><--variant><njmax=160;nconmax=32>"  # one argument
    assert speed.startswith("warpfall.study.evaluation.bench ") and variants in speed
    assert accuracy.startswith("warpfall.study.evaluation.accuracy ") and variants in accuracy
    assert "<--policy><policies/single.pt><--policy-episodes><4>" in accuracy
    with tarfile.open(out / "variants.tgz") as tar:
        assert {"runs/variants/bench/marker", "runs/variants/accuracy/marker"} <= set(tar.getnames())
