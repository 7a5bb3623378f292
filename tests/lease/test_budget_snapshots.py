"""The runs' snapshots through the checkpoint store (lease/budget/snapshots.py): an unfinished run's
go into its store part and come back with restore, one the store already holds is not sent again,
a finished run's land in policies/snapshots/, and unpack refuses, before changing anything, a
call whose unsent snapshot the store here lacks. Fake runs: no training."""

from __future__ import annotations

import hashlib
import io
import json
import shutil
import tarfile

import numpy as np
import pytest
from test_budget import clusters_json, fake_policy, fake_run

from lease.budget.plan import BudgetError, study_plan
from lease.budget.store import restore, save, unpack


@pytest.fixture
def plan(tmp_path):
    return study_plan(1.0, clusters_json(tmp_path / "clusters.json", 12))


def snapshot(folder, it):
    """A made-up snapshot ``policy_<it>.pt`` of ``folder`` (random bytes); returns them."""
    data = np.random.default_rng(it).bytes(3000)
    (folder / f"policy_{it}.pt").write_bytes(data)
    return data


def part_names(out):
    names = []
    for p in sorted(out.glob("store_*.tar")):
        with tarfile.open(p) as tar:
            names += tar.getnames()
    return names


def done_names(out):
    with tarfile.open(fileobj=io.BytesIO((out / "done.tgz").read_bytes())) as tar:
        return tar.getnames()


def test_snapshots_go_through_the_store_and_land_in_policies(plan, tmp_path):
    runs, out, repo, device = (tmp_path / n for n in ("runs", "out", "repo", "device"))
    # single: unfinished at 1309 of 5200 with its 25 % snapshot; t3_large finished with all three
    single = fake_run(runs, "single", 5200, [1309], [1.0])
    s1299 = snapshot(single, 1299)
    large = fake_run(runs, "t3_large", 300, [299], [1.0])
    made = {it: snapshot(large, it) for it in (74, 149, 224)}
    fake_policy(runs / "policies" / "table_iii" / "large.pt", 300)

    manifest = save(plan, runs, out, 1.0)
    assert manifest["runs"]["single"]["snapshots"]["policy_1299.pt"]["sent"] is True
    assert "single/policy_1299.pt.bsz" in part_names(out)
    assert {f"snapshots/t3_large/policy_{it}.pt" for it in made} <= set(done_names(out))
    progress = json.loads(tarfile.open(out / "store_0.tar").extractfile("single/progress.json").read())
    assert progress["snapshots"] == [1299]
    lines = unpack(out, repo)
    assert "t3_large: snapshots it74.pt, it149.pt, it224.pt in policies/snapshots/table_iii/large/" in lines
    for it, data in made.items():
        assert (repo / "policies" / "snapshots" / "table_iii" / "large" / f"it{it}.pt").read_bytes() == data
    assert (repo / "checkpoints" / "single" / "policy_1299.pt.bsz").is_file()

    # the next lease: restore puts the snapshot back and records that the store holds it
    assert restore(repo / "checkpoints", device)[-1] == "single: restored at iteration 1309, 1 snapshot(s)"
    assert (device / "single" / "policy_1299.pt").read_bytes() == s1299
    (device / "single" / "model_2609.pt").write_bytes(b"later")
    s2599 = snapshot(device / "single", 2599)
    manifest = save(plan, device, out, 1.0)
    listed = manifest["runs"]["single"]["snapshots"]
    assert {f: s["sent"] for f, s in listed.items()} == {"policy_1299.pt": False, "policy_2599.pt": True}
    assert listed["policy_1299.pt"]["sha256"] == hashlib.sha256(s1299).hexdigest()
    assert [n for n in part_names(out) if "policy_" in n] == ["single/policy_2599.pt.bsz"]  # not sent again

    # a call whose unsent snapshot the store here lacks is refused, and nothing changes
    kept = repo / "checkpoints" / "single" / "policy_1299.pt.bsz"
    packed = kept.read_bytes()
    kept.unlink()
    with pytest.raises(BudgetError, match="unpack the earlier calls' files first"):
        unpack(out, repo)
    assert sorted(p.name for p in (repo / "checkpoints" / "single").glob("model_*")) == ["model_1309.pt.bsz"]
    kept.write_bytes(packed)
    unpack(out, repo)
    assert sorted(p.name for p in (repo / "checkpoints" / "single").glob("*.bsz")) == [
        "model_2609.pt.bsz",
        "policy_1299.pt.bsz",
        "policy_2599.pt.bsz",
    ]

    # a warm machine (runs/ kept) learns that the store holds 2599 now; the run finishes
    assert restore(repo / "checkpoints", device)[-1].endswith("kept, 2 snapshot(s)")
    (device / "single" / "model_5199.pt").write_bytes(b"end")
    s3899 = snapshot(device / "single", 3899)
    fake_policy(device / "policies" / "single.pt", 5200)
    old = repo / "policies" / "snapshots" / "single"
    old.mkdir(parents=True)
    (old / "it99.pt").write_bytes(b"an older study's")
    save(plan, device, out, 1.0)
    assert [n for n in done_names(out) if n.startswith("snapshots/")] == ["snapshots/single/policy_3899.pt"]
    lines = unpack(out, repo, archive="legacy")
    assert "policies/snapshots/single: kept as policies/legacy/snapshots/single" in lines
    assert (repo / "policies" / "legacy" / "snapshots" / "single" / "it99.pt").is_file()
    assert sorted(p.name for p in old.iterdir()) == ["it1299.pt", "it2599.pt", "it3899.pt"]
    assert [(old / f"it{i}.pt").read_bytes() for i in (1299, 2599, 3899)] == [s1299, s2599, s3899]
    assert not (repo / "checkpoints" / "single").exists()
    # the warm machine's next call lists the finished run again: its unsent snapshots are found
    # in policies/snapshots/ now that the store has let it go
    save(plan, device, out, 1.0)
    unpack(out, repo)
    assert [(old / f"it{i}.pt").read_bytes() for i in (1299, 2599, 3899)] == [s1299, s2599, s3899]


def test_snapshots_that_would_overfill_a_call_wait_for_the_next(plan, tmp_path, monkeypatch, capsys):
    """Where the store's parts would pass what a call returns, the latest snapshot stays on the
    device: unpack says so and keeps the rest; the next call of that machine sends it."""
    from lease.budget import store

    runs, repo = tmp_path / "runs", tmp_path / "repo"
    single = fake_run(runs, "single", 5200, [2609], [1.0])
    data = {it: snapshot(single, it) for it in (1299, 2599)}
    save(plan, runs, tmp_path / "full", 1.0)
    with tarfile.open(tmp_path / "full" / "store_0.tar") as tar:
        stored = sum(m.size for m in tar.getmembers())
    monkeypatch.setattr(store, "OUT_MARGIN", 0)  # one byte short of everything
    monkeypatch.setattr(store, "OUT_BYTES", (tmp_path / "full" / "done.tgz").stat().st_size + stored - 1)
    manifest = save(plan, runs, tmp_path / "out", 1.0)
    assert "single: snapshot policy_2599.pt waits on the device" in capsys.readouterr().out
    assert manifest["runs"]["single"]["snapshots"]["policy_2599.pt"]["deferred"] is True
    assert [n for n in part_names(tmp_path / "out") if "policy_" in n] == ["single/policy_1299.pt.bsz"]
    lines = unpack(tmp_path / "out", repo)
    assert any(line.startswith("single: snapshot policy_2599.pt is still on the device") for line in lines)
    assert sorted(p.name for p in (repo / "checkpoints" / "single").glob("policy_*")) == [
        "policy_1299.pt.bsz"
    ]

    monkeypatch.undo()  # the next call of the warm machine
    restore(repo / "checkpoints", runs)
    manifest = save(plan, runs, tmp_path / "next", 1.0)
    assert {f: s["sent"] for f, s in manifest["runs"]["single"]["snapshots"].items()} == {
        "policy_1299.pt": False,
        "policy_2599.pt": True,
    }
    unpack(tmp_path / "next", repo)
    restore(repo / "checkpoints", tmp_path / "fresh")
    assert {it: (tmp_path / "fresh" / "single" / f"policy_{it}.pt").read_bytes() for it in data} == data


def test_a_finished_run_sent_again_is_not_archived_as_the_old_one(plan, tmp_path):
    """A warm machine's later calls send a finished run again: unpacking them with an archive keeps
    the committed run's policy, snapshots and record there, never this study's own (the committed
    run had no snapshots, so the first unpack archives none)."""
    runs, out, repo = tmp_path / "runs", tmp_path / "out", tmp_path / "repo"
    large = fake_run(runs, "t3_large", 300, [299], [1.0])
    made = {it: snapshot(large, it) for it in (74, 149, 224)}
    fake_policy(runs / "policies" / "table_iii" / "large.pt", 300)
    fake_policy(repo / "policies" / "table_iii" / "large.pt", 75)  # the committed, legacy one
    save(plan, runs, out, 1.0)
    first = unpack(out, repo, archive="legacy")
    assert "policies/table_iii/large.pt: kept as policies/legacy/table_iii/large.pt" in first
    legacy = (repo / "policies" / "legacy" / "table_iii" / "large.pt").read_bytes()
    again = unpack(out, repo, archive="legacy")  # the next call's files: the same finished run
    assert not [line for line in again if "kept as" in line]
    assert not (repo / "policies" / "legacy" / "snapshots").exists()
    assert (repo / "policies" / "legacy" / "table_iii" / "large.pt").read_bytes() == legacy
    new = repo / "policies" / "snapshots" / "table_iii" / "large"
    assert {p.name: p.read_bytes() for p in new.iterdir()} == {f"it{it}.pt": d for it, d in made.items()}


def test_a_call_that_leaves_the_snapshots_here_loses_none(plan, tmp_path):
    """The members' store with its snapshots passes what a call carries, so ``slim`` leaves the
    packed snapshots here: progress.json records their hashes, a fresh machine lists them unsent,
    and unpack takes them from the stash, until the finished run's folder gets all of them (a
    finished run unpacks only into a restored tree)."""
    from lease.budget import snapshots
    from lease.device_tree import STASH

    runs, out, repo = tmp_path / "runs", tmp_path / "out", tmp_path / "repo"
    single = fake_run(runs, "single", 5200, [1309], [1.0])
    made = {1299: snapshot(single, 1299)}
    save(plan, runs, out, 1.0)
    unpack(out, repo)
    stored = repo / "checkpoints" / "single"
    progress = json.loads((stored / "progress.json").read_text())
    assert progress["snapshot_sha256"] == {"policy_1299.pt": hashlib.sha256(made[1299]).hexdigest()}

    def slim_and_restore_on_a_fresh_machine(device):
        """What ``slim study`` and the next call's ``restore`` do: the snapshots stay here."""
        stash = repo / STASH / "checkpoints" / "single"
        stash.mkdir(parents=True, exist_ok=True)
        for packed in snapshots.left_here(stored):
            packed.replace(stash / packed.name)
        assert not list(stored.glob("policy_*"))
        line = restore(repo / "checkpoints", device)[-1]
        assert not list((device / "single").glob("policy_*"))  # nothing to write back
        return line

    device = tmp_path / "fresh"
    assert slim_and_restore_on_a_fresh_machine(device).endswith("restored at iteration 1309, 1 snapshot(s)")
    (device / "single" / "model_2609.pt").write_bytes(b"later")
    made[2599] = snapshot(device / "single", 2599)
    manifest = save(plan, device, out, 1.0)
    listed = manifest["runs"]["single"]["snapshots"]
    assert {f: s["sent"] for f, s in listed.items()} == {"policy_1299.pt": False, "policy_2599.pt": True}
    assert [n for n in part_names(out) if "policy_" in n] == ["single/policy_2599.pt.bsz"]
    unpack(out, repo)  # the 1299 one comes from the stash
    assert sorted(p.name for p in stored.glob("policy_*")) == ["policy_1299.pt.bsz", "policy_2599.pt.bsz"]
    assert sorted(json.loads((stored / "progress.json").read_text())["snapshot_sha256"]) == [
        "policy_1299.pt",
        "policy_2599.pt",
    ]

    # the run finishes on another fresh machine: its folder in policies/ gets all three
    shutil.rmtree(repo / STASH)  # what ``restore`` does once unpack wrote the same files
    device = tmp_path / "fresh2"
    assert slim_and_restore_on_a_fresh_machine(device).endswith("2 snapshot(s)")
    (device / "single" / "model_5199.pt").write_bytes(b"end")
    made[3899] = snapshot(device / "single", 3899)
    fake_policy(device / "policies" / "single.pt", 5200)
    save(plan, device, out, 1.0)
    assert [n for n in done_names(out) if n.startswith("snapshots/")] == ["snapshots/single/policy_3899.pt"]
    # a finished run replaces committed files, which a slimmed tree has stashed: restore first
    with pytest.raises(BudgetError, match="run `python -m lease.device_tree restore` first"):
        unpack(out, repo)
    assert sorted(p.name for p in stored.glob("*.bsz")) == ["model_2609.pt.bsz"]  # nothing changed
    for packed in (repo / STASH / "checkpoints" / "single").iterdir():  # what restore does
        packed.replace(stored / packed.name)
    shutil.rmtree(repo / STASH)
    unpack(out, repo)
    folder = repo / "policies" / "snapshots" / "single"
    assert {p.name: p.read_bytes() for p in folder.iterdir()} == {f"it{i}.pt": d for i, d in made.items()}


def test_a_deferred_snapshot_is_not_recorded_as_held_here(plan, tmp_path, monkeypatch):
    """A snapshot left on the device because the call's files were full is not in the store here, so
    progress.json does not record it and a fresh machine's call is not told it is held."""
    from lease.budget import store

    runs, repo = tmp_path / "runs", tmp_path / "repo"
    single = fake_run(runs, "single", 5200, [2609], [1.0])
    for it in (1299, 2599):
        snapshot(single, it)
    save(plan, runs, tmp_path / "full", 1.0)
    with tarfile.open(tmp_path / "full" / "store_0.tar") as tar:
        stored = sum(m.size for m in tar.getmembers())
    monkeypatch.setattr(store, "OUT_MARGIN", 0)
    monkeypatch.setattr(store, "OUT_BYTES", (tmp_path / "full" / "done.tgz").stat().st_size + stored - 1)
    save(plan, runs, tmp_path / "out", 1.0)
    unpack(tmp_path / "out", repo)
    progress = json.loads((repo / "checkpoints" / "single" / "progress.json").read_text())
    assert list(progress["snapshot_sha256"]) == ["policy_1299.pt"]
    assert progress["snapshots"] == [1299, 2599]
