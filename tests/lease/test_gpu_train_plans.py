"""scripts/gpu_train.sh's ``study`` stage with ``PLAN=<name>``, run here in a scratch device tree:
``--plan`` reaches every lease.budget call, a regime's free-fall study and clustering come first
where the tree has none (returned in $OUT), the student plan's four runs go in order (the speed
flag only to its PPO runs), and ``EVALUATE=<E>`` gives a finished plan's Table IV.
``train.py``, ``evaluate.py`` and the free-fall study are stand-ins that log their arguments."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import tarfile
from pathlib import Path

import pytest
from gpu_train_stage import device_tree, run_study
from test_budget import clusters_json

from warpfall import paths

# A stand-in for `python`: train.py, evaluate.py and the free-fall study log their arguments (the
# free fall writes what it would: freefall.csv, or clusters.json with --cluster); the rest is real.
SHIM = """#!/bin/sh
case "$1 $2" in
  "train.py "*|"evaluate.py "*) echo "$*" >> "$SHIM_LOG"; exit 0 ;;
  "-m warpfall.study.freefall")
    echo "$*" >> "$SHIM_LOG"; shift 2; d=results/regimes/$2; mkdir -p "$d"
    case "$*" in
      *--cluster*) cp "$SHIM_CLUSTERS" "$d/clusters.json" ;;
      *) echo csv > "$d/freefall.csv" ;;
    esac
    exit 0 ;;
esac
exec {python} "$@"
"""


@pytest.fixture
def tree(tmp_path: Path) -> Path:
    root = device_tree(tmp_path, SHIM)
    clusters_json(root / "results" / "clusters.json", 12)
    clusters_json(tmp_path / "clusters.json", 12)
    return root


def study(root: Path, plan: str, **extra: str) -> tuple[str, Path, list[str]]:
    """Run the study stage with PLAN=plan; (output, $OUT, the stand-ins' logged calls)."""
    return run_study(root, 540, SHIM_CLUSTERS=str(root.parent / "clusters.json"), PLAN=plan, **extra)


def test_a_regime_plan_makes_its_clustering_then_trains_its_units(tree: Path) -> None:
    text, out, calls = study(tree, "regime:coupled_ball", TRAIN_FLAGS="")
    assert calls[0] == "-m warpfall.study.freefall --regime coupled_ball --episodes 20"
    assert calls[1] == "-m warpfall.study.freefall --regime coupled_ball --cluster"
    assert calls[2].startswith("train.py --all-clusters --concurrent --iterations 75 ")
    assert calls[2].endswith("--regime coupled_ball") and "runs/regimes/coupled_ball/multi" in calls[2]
    assert calls[3].startswith(
        "train.py --mode single --iterations 1300 --run-dir runs/regimes/coupled_ball/single"
    )
    with tarfile.open(out / "regime_coupled_ball_freefall.tgz") as tar:
        assert "results/regimes/coupled_ball/clusters.json" in tar.getnames()
    manifest = json.loads((out / "study.json").read_text())
    assert manifest["plan"] == "regime:coupled_ball"
    assert all(name.startswith("regimes/coupled_ball/") for name in manifest["runs"])
    # the next call: the clustering is there, so no free fall and no tarball
    text, out, calls = study(tree, "regime:coupled_ball", TRAIN_FLAGS="")
    assert not any("freefall" in c for c in calls) and not (out / "regime_coupled_ball_freefall.tgz").exists()


def test_a_finished_seed_plan_evaluates_its_table_iv(tree: Path) -> None:
    names = [*(f"seeds/seed2/multi/cluster_{m}" for m in range(12)), "seeds/seed2/single"]
    its = {n: 75 for n in names[:12]} | {names[-1]: 1300}
    (tree / "checkpoints").mkdir()
    finished = {n: {"iterations": i, "fraction": 0.25} for n, i in its.items()}
    (tree / "checkpoints" / "finished.json").write_text(json.dumps(finished))
    (tree / "policies" / "seeds" / "seed2" / "multi").mkdir(parents=True)
    (tree / "policies" / "seeds" / "seed2" / "multi" / "manifest.json").write_text("{}")
    (tree / "policies" / "seeds" / "seed2" / "single.pt").write_text("old")
    text, out, calls = study(tree, "seed:2", EVALUATE="20")
    assert calls == [
        "evaluate.py --all-poses --out runs/results/seeds/seed2 --episodes 20 "
        "--method Multi-policy with clustering=runs/merged/policies/seeds/seed2/multi "
        "--method Single-policy w/o clustering information=runs/merged/policies/seeds/seed2/single.pt "
        "--no-progress"
    ]
    assert (out / "results_seeds_seed2.tgz").is_file() and "[table iv of seed:2:" in text
    # without its policies in the tree (slimmed for training) it says which slim to use
    shutil.rmtree(tree / "policies")
    text, out, calls = study(tree, "seed:2", EVALUATE="20")
    assert calls == [] and "slim study-evaluate:seed:2" in text


def status(tree: Path, plan: str) -> subprocess.CompletedProcess:
    """``PLAN=plan FRACTION=0.25 bash scripts/gpu_train.sh status`` in the tree, with a bench rate."""
    (tree / "results" / "bench.json").write_text(json.dumps([{"worlds": 4096, "ppo_iteration_s": 1.0}]))
    env = {**os.environ, "PYTHONPATH": str(paths.ROOT), "FRACTION": "0.25", "PLAN": plan}
    return subprocess.run(
        ["bash", "scripts/gpu_train.sh", "status"], cwd=tree, env=env, capture_output=True, text=True
    )


def test_status_names_the_plan(tree: Path) -> None:
    r = status(tree, "seed:3")
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith("plan seed:3 at 0.25") and "PLAN=seed:3 bash scripts/gpu_train.sh" in r.stdout
    r = status(tree, "seed:1")
    assert r.returncode == 2 and "seed 1 is the study's own" in r.stderr


STUDENT = ["student/student", "student/student_ft", "student/student_robust", "student/single_robust"]


def test_the_student_plan_trains_its_runs_in_order_then_evaluates_them(tree: Path) -> None:
    text, out, calls = study(tree, "student")  # TRAIN_FLAGS unset: --graph-update, not to a student
    assert calls == [
        "train.py --distill policies/multi --iterations 75 --run-dir runs/student/student --policy-out "
        "runs/policies/student/student.pt --save-interval 10 --clustering results/clusters.json",
        "train.py --finetune runs/student/student --iterations 75 --run-dir runs/student/student_ft "
        "--policy-out runs/policies/student/student_ft.pt --save-interval 10 --snapshots 0.25,0.5,0.75 "
        "--graph-update",
        "train.py --distill policies/multi --randomize robust --iterations 75 --run-dir "
        "runs/student/student_robust --policy-out runs/policies/student/student_robust.pt --save-interval 10 "
        "--clustering results/clusters.json",
        "train.py --mode single --randomize robust --iterations 1300 --run-dir runs/student/single_robust "
        "--policy-out runs/policies/student/single_robust.pt --save-interval 10 --clustering "
        "results/clusters.json --snapshots 0.25,0.5,0.75 --graph-update",
    ]
    manifest = json.loads((out / "study.json").read_text())
    assert manifest["plan"] == "student" and list(manifest["runs"]) == STUDENT
    assert [line.split(":")[0] for line in text.splitlines() if ": rc 0 at" in line] == [
        n.replace("/", "_") for n in STUDENT
    ]

    # every run finished in earlier leases: EVALUATE gives its Table IV beside free fall
    (tree / "checkpoints").mkdir()
    its = dict(zip(STUDENT, (75, 75, 75, 1300), strict=True))
    finished = {n: {"iterations": i, "fraction": 0.25} for n, i in its.items()}
    (tree / "checkpoints" / "finished.json").write_text(json.dumps(finished))
    (tree / "policies" / "student").mkdir(parents=True)
    for name in STUDENT[:3]:
        (tree / "policies" / f"{name}.pt").write_text("old")
    text, out, calls = study(tree, "student", EVALUATE="20")
    assert calls == [] and "(no student/single_robust.pt): slim study-evaluate:student" in text
    (tree / "runs" / "policies" / "student").mkdir(parents=True)
    (tree / "runs" / "policies" / "student" / "single_robust.pt").write_text("new")  # this machine's
    text, out, calls = study(tree, "student", EVALUATE="20")
    p = "runs/merged/policies/student"
    assert calls == [
        "evaluate.py --all-poses --out runs/results/student --episodes 20 "
        f"--method Student (DAgger of the multi-policy)={p}/student.pt "
        f"--method Student, PPO fine-tuned={p}/student_ft.pt "
        f"--method Student, randomised (robust)={p}/student_robust.pt "
        f"--method Single-policy w/o clustering information, randomised (robust)={p}/single_robust.pt "
        "--no-progress"
    ]
    assert (out / "results_student.tgz").is_file() and "[table iv of student:" in text


def test_a_student_starts_only_where_it_can_finish_in_the_call(tree: Path) -> None:
    """A DAgger student resumes without its buffer, so with 150 s left (over the 120 s any unit
    needs, under the student's 60 + 1.5 x 75 = 172 s) it waits for the next call; with
    DISTILL_S_PER_IT=1 (135 s) it starts."""
    clusters = str(tree.parent / "clusters.json")
    text, _, calls = run_study(tree, 150, SHIM_CLUSTERS=clusters, PLAN="student")
    assert calls == [] and "deadline: student_student needs ~172 s to finish in one call" in text
    text, _, calls = run_study(tree, 150, SHIM_CLUSTERS=clusters, PLAN="student", DISTILL_S_PER_IT="1")
    assert calls[0].startswith("train.py --distill policies/multi --iterations 75 ")


def test_status_of_the_student_plan(tree: Path) -> None:
    r = status(tree, "student")
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith("plan student at 0.25")
    assert (
        "| student/single_robust | single, no cluster information, --randomize robust | not started"
        in r.stdout
    )
    assert "next: student/student: iterations 0..74; student/student_ft: iterations 0..74" in r.stdout
    assert "PLAN=student bash scripts/gpu_train.sh" in r.stdout and "GPU time left: 25 min" in r.stdout
