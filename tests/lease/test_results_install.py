"""lease/results.py: a call's results.tgz into results/, the replaced tables kept or refused."""

from __future__ import annotations

import io
import tarfile
from pathlib import Path

import pytest

from lease import results as lr


def make_tgz(path: Path, files: dict[str, str]) -> Path:
    """A results.tgz with ``files`` (names under runs/results/) as gpu_train.sh's evaluate_all packs it."""
    with tarfile.open(path, "w:gz") as tar:
        for name, text in files.items():
            data = text.encode()
            info = tarfile.TarInfo(f"runs/results/{name}")
            info.size = len(data)
            tar.addfile(info, io.BytesIO(data))
    return path


NEW = {"table_iv.md": "new iv", "table_iv.json": "new json", "motivating/j4/table_iv.md": "new j4"}


@pytest.fixture
def repo(tmp_path: Path) -> Path:
    root = tmp_path / "repo"
    (root / "results" / "motivating" / "j4").mkdir(parents=True)
    (root / "results" / "table_iv.md").write_text("old iv")
    (root / "results" / "motivating" / "j4" / "table_iv.md").write_text("old j4")
    (root / "results" / "freefall.csv").write_text("kept")
    return root


def test_refused_before_anything_changes_where_a_table_would_be_lost(repo: Path, tmp_path: Path) -> None:
    tgz = make_tgz(tmp_path / "results.tgz", NEW)
    with pytest.raises(lr.InstallError, match=r"motivating, table_iv.md already: pass --archive NAME"):
        lr.install(tgz, repo)
    assert (repo / "results" / "table_iv.md").read_text() == "old iv"
    assert not (repo / "results" / "table_iv.json").exists()


def test_archive_keeps_the_first_version_of_each_replaced_entry(repo: Path, tmp_path: Path) -> None:
    tgz = make_tgz(tmp_path / "results.tgz", NEW)
    lines = lr.install(tgz, repo, keep_as="legacy")
    res = repo / "results"
    assert (res / "table_iv.md").read_text() == "new iv" and (res / "table_iv.json").read_text() == "new json"
    assert (res / "motivating" / "j4" / "table_iv.md").read_text() == "new j4"
    assert (res / "legacy" / "table_iv.md").read_text() == "old iv"
    assert (res / "legacy" / "motivating" / "j4" / "table_iv.md").read_text() == "old j4"
    assert (res / "freefall.csv").read_text() == "kept"
    assert "results/table_iv.md -> results/legacy/table_iv.md" in lines
    # a second install keeps the archived first version, not the one it replaces now
    lr.install(make_tgz(tmp_path / "again.tgz", {"table_iv.md": "newer"}), repo, keep_as="legacy")
    assert (res / "table_iv.md").read_text() == "newer"
    assert (res / "legacy" / "table_iv.md").read_text() == "old iv"


def test_into_a_new_folder_and_overwrite(repo: Path, tmp_path: Path) -> None:
    tgz = make_tgz(tmp_path / "results.tgz", NEW)
    into = Path("results/legacy/remeasured")
    lr.install(tgz, repo, into=into)
    assert (repo / into / "motivating" / "j4" / "table_iv.md").read_text() == "new j4"
    with pytest.raises(lr.InstallError, match="--overwrite"):
        lr.install(make_tgz(tmp_path / "b.tgz", {"table_iv.md": "b"}), repo, into=into)
    lr.install(make_tgz(tmp_path / "b.tgz", {"table_iv.md": "b"}), repo, into=into, overwrite=True)
    assert (repo / into / "table_iv.md").read_text() == "b"


def test_refuses_an_archive_that_is_not_an_evaluations(repo: Path, tmp_path: Path) -> None:
    bad = tmp_path / "bad.tgz"
    with tarfile.open(bad, "w:gz") as tar:
        info = tarfile.TarInfo("runs/robustness/robustness.json")
        tar.addfile(info, io.BytesIO(b""))
    with pytest.raises(lr.InstallError, match="not under runs/results/"):
        lr.install(bad, repo)
    assert lr.main(["install", str(tmp_path / "missing.tgz"), "--repo", str(repo)]) == 2
