"""lease/device_tree.py on a small git repository: ``slim`` leaves exactly what a stage reads,
``restore`` brings back every byte and keeps a file written meanwhile, dirty trees are refused."""

from __future__ import annotations

import hashlib
import subprocess
from pathlib import Path

import pytest

from lease import device_tree as dt

FILES = {
    "warpfall/core.py": b"x = 1\n",
    "results/clusters.json": b"{}",
    "results/table_iv.csv": b"a" * 1000,
    "results/videos/fall.mp4": b"v" * 3000,
    "policies/single.pt": b"p" * 2000,
    "policies/multi/cluster_0.pt": b"m" * 500,
    "policies/multi_deployed.pt": b"d" * 100,
    "policies/table_iii/large.pt": b"l" * 100,
    "policies/snapshots/multi/cluster_0/it74.pt": b"s" * 50,
    "policies/snapshots/single/it1299.pt": b"s" * 60,
    "policies/snapshots/single_j4/it99.pt": b"s" * 70,
    "checkpoints/single/model_10.pt.bsz": b"c" * 700,
}


def _git(repo: Path, *args: str) -> None:
    subprocess.run(["git", "-C", str(repo), *args], check=True, capture_output=True)


def committed_repo(repo: Path, files: dict[str, bytes]) -> None:
    """A git repository at ``repo`` with ``files`` committed."""
    _git(repo, "init", "-q")
    for name, data in files.items():
        (repo / name).parent.mkdir(parents=True, exist_ok=True)
        (repo / name).write_bytes(data)
    _git(repo, "add", "-A")
    _git(repo, "-c", "user.name=t", "-c", "user.email=t@t", "commit", "-qm", "files")


def kept(repo: Path, stage: str) -> set[str]:
    """The carried files that ``slim stage`` leaves in the tree (restored after)."""
    dt.slim(repo, stage)
    left = {n for n in dt.carried_files(repo) if not n.startswith(dt.STASH)}
    dt.restore(repo)
    return left


@pytest.fixture
def repo(tmp_path: Path) -> Path:
    _git(tmp_path, "init", "-q")
    (tmp_path / ".gitignore").write_text(f"/{dt.STASH}/\n/runs/\n")
    for name, data in FILES.items():
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / name).write_bytes(data)
    (tmp_path / "runs").mkdir()
    (tmp_path / "runs" / "ignored.bin").write_bytes(b"i" * 9999)  # ignored: never carried
    _git(tmp_path, "add", "-A")
    _git(tmp_path, "-c", "user.name=t", "-c", "user.email=t@t", "commit", "-qm", "files")
    return tmp_path


def test_size_counts_tree_and_carry_not_ignored(repo: Path) -> None:
    tree = sum(len(d) for d in FILES.values()) + len((repo / ".gitignore").read_bytes())
    assert dt.call_size(repo, []) == tree
    assert dt.call_size(repo, ["runs"]) == tree + 9999  # a carried ignored folder counts
    with pytest.raises(dt.TreeError, match="nope"):
        dt.call_size(repo, ["nope"])


def test_slim_study_keeps_what_it_reads_and_restore_brings_all_back(repo: Path) -> None:
    moved = dt.slim(repo, "study")
    assert sorted(moved) == sorted(
        n for n in FILES if n.startswith(("results/", "policies/")) and n != "results/clusters.json"
    )
    assert (repo / "results/clusters.json").is_file() and (repo / "checkpoints/single").is_dir()
    assert not (repo / "policies").exists()  # emptied folders go too
    assert dt.call_size(repo, []) == 6 + 2 + 700 + len((repo / ".gitignore").read_bytes())
    restored, superseded = dt.restore(repo)
    assert sorted(restored) == sorted(moved) and superseded == []
    assert {n: (repo / n).read_bytes() for n in FILES} == FILES
    assert not (repo / dt.STASH).exists()


def test_slim_boot_leaves_checkpoints_too(repo: Path) -> None:
    moved = dt.slim(repo, "boot")
    assert "checkpoints/single/model_10.pt.bsz" in moved and "results/clusters.json" not in moved


def test_slim_study_evaluate_keeps_the_store_and_the_tables_policies(repo: Path) -> None:
    """The study call that evaluates once the study is done (``EVALUATE=<E>``) reads both: the
    policies of Tables IV and III and §IV-D, not the deployed gate or the snapshots."""
    moved = dt.slim(repo, "study-evaluate")
    snapshots = sorted(n for n in FILES if n.startswith("policies/snapshots/"))
    left = ["results/table_iv.csv", "results/videos/fall.mp4", "policies/multi_deployed.pt", *snapshots]
    assert sorted(moved) == sorted(left)
    assert (repo / "policies/multi/cluster_0.pt").is_file() and (repo / "checkpoints/single").is_dir()
    assert (repo / "policies/table_iii/large.pt").is_file()


def test_slim_curves_keeps_table_ivs_policies_and_their_snapshots(repo: Path) -> None:
    moved = dt.slim(repo, "curves")
    assert sorted(moved) == sorted(
        [
            "results/table_iv.csv",
            "results/videos/fall.mp4",
            "policies/multi_deployed.pt",
            "policies/table_iii/large.pt",
            "policies/snapshots/single_j4/it99.pt",  # not a Table IV method's
            "checkpoints/single/model_10.pt.bsz",
        ]
    )
    assert (repo / "policies/snapshots/single/it1299.pt").is_file()
    assert (repo / "policies/snapshots/multi/cluster_0/it74.pt").is_file()


def test_slim_for_an_archived_set_keeps_its_tables_policies_and_clustering(tmp_path: Path) -> None:
    """``evaluate:NAME`` (EVAL_POLICIES=policies/NAME EVAL_CLUSTERING=results/NAME/clusters.json):
    that set's table policies and clustering, not today's policies or the set's deployed gate."""
    legacy = {
        "results/clusters.json": b"{}",
        "results/study_s025_legacy/clusters.json": b"{}",
        "results/study_s025_legacy/freefall.csv": b"f" * 100,
        "policies/single.pt": b"p",
        "policies/study_s025_legacy/single.pt": b"p",
        "policies/study_s025_legacy/multi/cluster_0.pt": b"m",
        "policies/study_s025_legacy/table_iii/large.pt": b"l",
        "policies/study_s025_legacy/motivating/single_j4.pt": b"j",
        "policies/study_s025_legacy/multi_deployed.pt": b"d",
        "checkpoints/single/model_10.pt.bsz": b"c",
    }
    committed_repo(tmp_path, legacy)
    assert kept(tmp_path, "evaluate:study_s025_legacy") == {
        "results/clusters.json",
        "results/study_s025_legacy/clusters.json",
        "policies/study_s025_legacy/single.pt",
        "policies/study_s025_legacy/multi/cluster_0.pt",
        "policies/study_s025_legacy/table_iii/large.pt",
        "policies/study_s025_legacy/motivating/single_j4.pt",
    }
    with pytest.raises(dt.TreeError, match="not a folder under policies/"):
        dt.slim(tmp_path, "evaluate:../results")


def test_slim_robustness_keeps_its_methods(tmp_path: Path) -> None:
    files = {
        "results/clusters.json": b"{}",
        "policies/single.pt": b"p",
        "policies/multi/cluster_0.pt": b"m",
        "policies/motivating/single_j1.pt": b"j",
        "policies/motivating/single_j4.pt": b"j",
        "policies/randomized/single_j4.pt": b"r",
        "policies/table_iii/large.pt": b"l",
    }
    committed_repo(tmp_path, files)
    left = {"policies/motivating/single_j1.pt", "policies/table_iii/large.pt"}
    assert kept(tmp_path, "robustness") == set(files) - left


def test_restore_keeps_a_file_written_meanwhile(repo: Path) -> None:
    dt.slim(repo, "study")
    (repo / "policies/multi").mkdir(parents=True)
    (repo / "policies/multi/cluster_0.pt").write_bytes(b"new")  # e.g. written by budget unpack
    restored, superseded = dt.restore(repo)
    assert superseded == ["policies/multi/cluster_0.pt"]
    assert (repo / "policies/multi/cluster_0.pt").read_bytes() == b"new"
    assert (repo / "policies/single.pt").read_bytes() == FILES["policies/single.pt"]


def test_refusals(repo: Path) -> None:
    with pytest.raises(dt.TreeError, match="unknown"):
        dt.slim(repo, "train")
    (repo / "policies/single.pt").write_bytes(b"changed")
    with pytest.raises(dt.TreeError, match="uncommitted"):
        dt.slim(repo, "study")
    _git(repo, "checkout", "--", "policies/single.pt")
    dt.slim(repo, "study")
    with pytest.raises(dt.TreeError, match="restore"):
        dt.slim(repo, "study")


def test_slim_for_an_extra_plan_keeps_its_clustering_store_and_policies(tmp_path: Path) -> None:
    """``study:<plan>`` carries the plan's clustering, finished.json and store folder, not the study's
    store; ``study-evaluate:<plan>`` its policies too; the study's own call leaves the plans' stores."""
    extra = {
        "results/regimes/push/clusters.json": b"{}",
        "checkpoints/finished.json": b"{}",
        "checkpoints/regimes/push/single/model_9.pt.bsz": b"r" * 300,
        "policies/regimes/push/single.pt": b"q" * 40,
    }
    committed_repo(tmp_path, {**FILES, **extra})
    carried = {"warpfall/core.py", *extra}

    assert kept(tmp_path, "study:regime:push") == carried - {"policies/regimes/push/single.pt"}
    assert kept(tmp_path, "study-evaluate:regime:push") == carried
    study = kept(tmp_path, "study")
    assert "checkpoints/single/model_10.pt.bsz" in study
    assert "checkpoints/regimes/push/single/model_9.pt.bsz" not in study
    with pytest.raises(dt.TreeError, match="regime:windy"):
        dt.slim(tmp_path, "study:regime:windy")


def test_slim_for_the_student_plan_carries_its_teachers(tmp_path: Path) -> None:
    """``study:student`` carries what the student plan reads on the device: the clustering, the
    teachers ``policies/multi``, ``finished.json`` and its store folder; not the study's store, nor
    the other policies; ``study-evaluate:student`` its own policies too; the study's call leaves it."""
    extra = {
        "checkpoints/finished.json": b"{}",
        "checkpoints/student/student/model_74.pt.bsz": b"r" * 300,
        "policies/multi/manifest.json": b"{}",
        "policies/student/student.pt": b"q" * 40,
        "policies/snapshots/student/student_ft/it18.pt": b"s" * 10,
    }
    committed_repo(tmp_path, {**FILES, **extra})

    training = {
        "warpfall/core.py",
        "results/clusters.json",
        "policies/multi/cluster_0.pt",
        "policies/multi/manifest.json",
        "checkpoints/finished.json",
        "checkpoints/student/student/model_74.pt.bsz",
    }
    assert kept(tmp_path, "study:student") == training  # not policies/multi_deployed.pt: not under multi/
    assert kept(tmp_path, "study-evaluate:student") == training | {"policies/student/student.pt"}
    assert "checkpoints/student/student/model_74.pt.bsz" not in kept(tmp_path, "study")


def test_the_student_plans_call_is_well_under_the_limit_in_this_repository() -> None:
    """On the committed tree: what `slim study:student` leaves is the code, the clustering, the
    twelve teachers and the plan's store, well under the 64 MiB a call carries (a kernel cache goes
    on top)."""
    from warpfall import paths

    repo = paths.ROOT
    try:
        files = dt.carried_files(repo)
    except (subprocess.CalledProcessError, FileNotFoundError):
        pytest.skip("not a git checkout")
    moved = set(dt.left_behind(repo, "study:student"))
    kept = [n for n in files if n not in moved]
    assert "results/clusters.json" in kept and "policies/multi/manifest.json" in kept
    assert {f"policies/multi/cluster_{m}.pt" for m in range(12)} <= set(kept)
    assert not [
        n for n in kept if n.startswith(("policies/snapshots/", "policies/single", "results/training_runs/"))
    ]
    size = sum((repo / n).stat().st_size for n in kept if not n.startswith("checkpoints/student/"))
    store = sum((repo / n).stat().st_size for n in kept if n.startswith("checkpoints/student/"))
    assert size < 24 * 2**20, f"{size / 2**20:.1f} MiB without the plan's store"
    assert size + store < 48 * 2**20, f"{(size + store) / 2**20:.1f} MiB with it"


def test_every_stage_leaves_the_snapshots_whose_hashes_the_store_records(tmp_path: Path) -> None:
    """A stored run's packed snapshot that its progress.json records (same hash as the packed header)
    stays here, even for the study, which carries the store; one it does not record is carried."""
    import json

    from lease.budget.packing import pack_bytes

    recorded, unrecorded = pack_bytes(b"snapshot 74"), pack_bytes(b"snapshot 149")
    digest = hashlib.sha256(b"snapshot 74").hexdigest()
    progress = {"iteration": 160, "snapshot_sha256": {"policy_74.pt": digest}}
    files = {
        **FILES,
        "checkpoints/multi/cluster_0/config.json": b"{}",
        "checkpoints/multi/cluster_0/model_160.pt.bsz": b"c" * 100,
        "checkpoints/multi/cluster_0/progress.json": json.dumps(progress).encode(),
        "checkpoints/multi/cluster_0/policy_74.pt.bsz": recorded,
        "checkpoints/multi/cluster_0/policy_149.pt.bsz": unrecorded,
    }
    committed_repo(tmp_path, files)
    for stage in ("study", "study-evaluate"):
        left = kept(tmp_path, stage)
        assert "checkpoints/multi/cluster_0/policy_74.pt.bsz" not in left
        assert {f"checkpoints/multi/cluster_0/{f}" for f in ("model_160.pt.bsz", "policy_149.pt.bsz")} <= left
    assert (tmp_path / "checkpoints/multi/cluster_0/policy_74.pt.bsz").read_bytes() == recorded
