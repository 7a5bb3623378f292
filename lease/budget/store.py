"""The checkpoint store ``checkpoints/<run>/``: the latest full checkpoint of each unfinished run,
committed, so that the next GPU lease continues it (``checkpoints/README.md``).

A stored run holds ``config.json`` (and ``curriculum.json``), ``progress.json`` (iteration reached,
measured seconds per iteration), its TensorBoard events as ``events.out.tfevents.*.xz`` and one
checkpoint ``model_<it>.pt.bsz``: the runner's ``model_<it>.pt`` byte-shuffled (the 4 bytes of every
float32 side by side, so that the exponents compress) and zlib-compressed, with its length and
SHA-256 (3.9 MB for a 4.65 MB checkpoint). :func:`restore` writes back the very bytes. Its
snapshots (``policy_<it>.pt.bsz``, packed alike) go with it; a finished run's go to
``policies/snapshots/`` (:mod:`lease.budget.snapshots`).
``finished.json`` names the runs that finished in earlier leases (their folders have left the store,
their policies are in ``policies/``, which the device does not get), so that the device does not
train them again.

Three steps move it (``python -m lease.budget ...``): ``restore`` (device, start of a call:
store -> ``runs/``), ``save`` (device, end of a call: ``runs/`` -> ``$OUT``: ``study.json``, the
store in ``store_<i>.tar`` parts, finished runs in ``done.tgz``) and ``unpack`` (here: ``$OUT`` ->
``checkpoints/``, ``policies/``, ``results/training_runs/``).
"""

from __future__ import annotations

import io
import json
import lzma
import shutil
import tarfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from lease.budget.packing import PACKED_SUFFIX, pack_bytes, unpack_bytes
from lease.budget.plan import MEMBERS, BudgetError, PlannedRun, Progress
from lease.budget.plans import EXTRA_ROOTS, STUDY, Plan, parse_plan
from lease.budget.snapshots import (
    SNAPSHOTS,
    defer_snapshots,
    deferred_lines,
    install_snapshots,
    iteration_of,
    kept_snapshots,
    put_back,
    restore_snapshots,
    run_snapshots,
)
from warpfall.io import atomic_write_bytes, atomic_write_text

STORE = "checkpoints"
FINISHED = "finished.json"  # in the store: {run: {"iterations": n, "fraction": s}} of the finished runs
DEVICE_FINISHED = "study_finished.json"  # its copy in runs/, made by restore (a warm machine keeps it)
RUN_FILES = ("config.json", "curriculum.json")
PART_BYTES = 15 * 2**20  # a file from $OUT may have 16 MiB
OUT_FILES, OUT_BYTES = 8, 64 * 2**20  # what one device call returns at most
OUT_MARGIN = 2**18  # of OUT_BYTES, for study.json and the tar headers
RATE_WINDOW = 20  # iterations whose logged time gives the measured rate


# ---------------------------------------------------------------------------- one checkpoint


def checkpoint_iterations(folder: Path, suffix: str = "") -> list[int]:
    """The ``it`` of every ``model_<it>.pt<suffix>`` in ``folder``, ascending."""
    found = []
    for p in folder.glob(f"model_*.pt{suffix}") if folder.is_dir() else []:
        stem = p.name[len("model_") : len(p.name) - len(".pt" + suffix)]
        if stem.isdigit():
            found.append(int(stem))
    return sorted(found)


def stored_runs(store: Path) -> dict[str, Path]:
    """``{run name: folder}`` of every run in the store (a folder with a ``config.json``)."""
    store = Path(store)
    return {str(c.parent.relative_to(store)): c.parent for c in sorted(store.glob("**/config.json"))}


def read_progress(folder: Path) -> dict[str, Any]:
    path = folder / "progress.json"
    return json.loads(path.read_text()) if path.is_file() else {}


def read_finished(path: Path) -> dict[str, dict[str, Any]]:
    """``finished.json``: ``{run: {"iterations": n, "fraction": s}}``; {} where there is none."""
    path = Path(path)
    return json.loads(path.read_text()) if path.is_file() else {}


# ---------------------------------------------------------------------------- restore (device)


def decompress_events(folder: Path, target: Path) -> bool:
    """Write a stored run's ``events.out.tfevents.*.xz`` (every lease's file) decompressed into
    ``target``; False when it has none."""
    files = sorted(Path(folder).glob("events.out.tfevents.*.xz"))
    for ev in files:
        atomic_write_bytes(Path(target) / ev.name[: -len(".xz")], lzma.decompress(ev.read_bytes()))
    return bool(files)


def restore(store: Path, runs: Path, plan: Plan | None = None) -> list[str]:
    """Copy every stored run (of ``plan`` only, where given) into ``runs/<name>/`` (its checkpoint
    unpacked, its events decompressed);
    a run that ``runs/`` holds at a later or the same checkpoint (a warm machine) is kept; either way
    the run's stored snapshots are written where ``runs/`` lacks them and recorded as held by the
    store. Returns one line per run. The store's ``finished.json`` (shared by the plans: keyed by run
    name) becomes ``runs/study_finished.json``."""
    lines = []
    finished = Path(store) / FINISHED
    if finished.is_file():
        Path(runs).mkdir(parents=True, exist_ok=True)
        shutil.copy2(finished, Path(runs) / DEVICE_FINISHED)
        lines.append(f"{FINISHED}: {len(read_finished(finished))} finished in earlier leases")
    for name, folder in stored_runs(store).items():
        if plan is not None and not plan.owns(name):
            continue
        its = checkpoint_iterations(folder, PACKED_SUFFIX)
        if len(its) != 1:
            raise BudgetError(f"{folder}: expected one model_<it>.pt{PACKED_SUFFIX}, found {len(its)}")
        target = Path(runs) / name
        have = checkpoint_iterations(target)
        if have and have[-1] >= its[0]:
            held = restore_snapshots(folder, target, runs, name)
            lines.append(
                f"{name}: runs/ holds iteration {have[-1]} already (store: {its[0]}), kept{_count(held)}"
            )
            continue
        if target.exists():
            shutil.rmtree(target)
        target.mkdir(parents=True)
        for f in RUN_FILES:
            if (folder / f).is_file():
                shutil.copy2(folder / f, target / f)
        decompress_events(folder, target)
        packed = folder / f"model_{its[0]}.pt{PACKED_SUFFIX}"
        atomic_write_bytes(target / f"model_{its[0]}.pt", unpack_bytes(packed.read_bytes(), str(packed)))
        held = restore_snapshots(folder, target, runs, name)
        lines.append(f"{name}: restored at iteration {its[0]}{_count(held)}")
    return lines


def _count(snapshots: int) -> str:
    return f", {snapshots} snapshot(s)" if snapshots else ""


# ---------------------------------------------------------------------------- save (device)


def measured_rate(run_dir: Path) -> float | None:
    """Seconds per iteration of a run, from its last :data:`RATE_WINDOW` logged iterations
    (``Perf/collection_s + Perf/learning_s``; a concurrent member's collection is its 1/K share)."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(str(run_dir), size_guidance={"scalars": 0})
    acc.Reload()
    tags = ("Perf/collection_s", "Perf/learning_s")
    if not all(t in acc.Tags()["scalars"] for t in tags):
        return None
    per_step: dict[int, float] = {}
    for tag in tags:
        for e in acc.Scalars(tag):
            per_step[e.step] = per_step.get(e.step, 0.0) + e.value
    last = [per_step[s] for s in sorted(per_step)[-RATE_WINDOW:]]
    return float(np.mean(last)) if last else None


def run_state(run: PlannedRun, runs: Path) -> tuple[str, int]:
    """``("finished" | "unfinished" | "absent", last checkpoint iteration or -1)`` of a run in
    ``runs/``; finished: the plan's last checkpoint and the policy file are there."""
    folder = Path(runs) / run.name
    if not (folder / "config.json").is_file():
        return "absent", -1
    its = checkpoint_iterations(folder)
    last = its[-1] if its else -1
    policy = Path(runs) / "policies" / run.policy
    if last >= run.iterations - 1 and policy.is_file():
        return "finished", last
    return "unfinished", last


def device_progress(plan: list[PlannedRun], runs: Path) -> dict[str, Progress]:
    """Where each run of the plan stands on the device, for :func:`~.plan.processes`: from ``runs/``
    (:func:`run_state`) and, for a run that is not there, ``runs/study_finished.json`` (a run
    finished in an earlier lease with at least the plan's iterations is done)."""
    finished = read_finished(Path(runs) / DEVICE_FINISHED)
    out = {}
    for run in plan:
        state, last = run_state(run, runs)
        if state == "finished":
            out[run.name] = Progress("done", last)
        elif state == "unfinished":
            stored = json.loads((Path(runs) / run.name / "config.json").read_text()).get("train_args", {})
            out[run.name] = Progress("started", last, stored.get("curriculum_max_iterations"))
        elif finished.get(run.name, {}).get("iterations", 0) >= run.iterations:
            out[run.name] = Progress("done")
        else:
            out[run.name] = Progress("new")
    return out


def kept_sources(plan: list[PlannedRun], runs: Path) -> set[str]:
    """The runs of ``plan`` that a later run starts from (its ``after``: the student of a
    ``--finetune``) while that run has no checkpoint in ``runs/`` yet: :func:`save` stores them as
    unfinished, with their final checkpoint, even once finished, so that the next call can start
    the later run from it (a finished run's folder otherwise leaves the store)."""
    return {r.after for r in plan if r.after and run_state(r, runs)[1] < 0}


def _tar_add(tar: tarfile.TarFile, name: str, data: bytes) -> None:
    info = tarfile.TarInfo(name)
    info.size, info.mtime = len(data), int(time.time())
    tar.addfile(info, io.BytesIO(data))


def _stored_files(
    run: PlannedRun,
    folder: Path,
    last: int,
    fraction: float,
    snapshots: dict[str, bytes],
    listed: dict[str, dict[str, Any]],
) -> dict[str, bytes]:
    """The store's files of one unfinished run (names relative to the store); ``snapshots``: those
    to send, packed here; ``listed``: all its snapshots (:func:`run_snapshots`), whose hashes its
    ``progress.json`` records."""
    files = {f"{run.name}/{f}": (folder / f).read_bytes() for f in RUN_FILES if (folder / f).is_file()}
    for f, data in snapshots.items():
        files[f"{run.name}/{f}{PACKED_SUFFIX}"] = pack_bytes(data)
    for ev in sorted(folder.glob("events.out.tfevents.*")):
        files[f"{run.name}/{ev.name}.xz"] = lzma.compress(ev.read_bytes(), preset=6)
    packed = pack_bytes((folder / f"model_{last}.pt").read_bytes())
    files[f"{run.name}/model_{last}.pt{PACKED_SUFFIX}"] = packed
    config = json.loads((folder / "config.json").read_text())
    progress = {
        "iteration": last,
        "snapshots": [iteration_of(f) for f in listed],
        "snapshot_sha256": {f: snap["sha256"] for f, snap in listed.items()},
        "iterations_reached": last + 1,
        "iterations": run.iterations,
        "fraction": fraction,
        "seconds_per_iteration": measured_rate(folder),
        "device": config.get("provenance", {}).get("device_name"),
        "saved": time.strftime("%Y-%m-%d %H:%M:%S %Z"),
    }
    files[f"{run.name}/progress.json"] = (json.dumps(progress, indent=1) + "\n").encode()
    return files


def save(
    plan: list[PlannedRun], runs: Path, out: Path, fraction: float, named: Plan | None = None
) -> dict[str, Any]:
    """Write ``out/study.json``, the store of the unfinished runs in ``out/store_<i>.tar`` parts and
    the finished runs (policy files, configs, events, logs) in ``out/done.tgz``; returns the manifest.
    ``named``: the plan whose runs ``plan`` lists (default the study); an extra plan's manifest
    names it (``"plan"``), and only its processes' logs go with it.

    Only the latest checkpoint of a run is taken, with its snapshots up to it; a snapshot that the
    store held at ``restore`` is listed in the manifest but not sent (``unpack`` takes it from the
    store here), and where the store's parts would not fit what a call returns, the latest snapshots
    wait on the device for the next call (:func:`~lease.budget.snapshots.defer_snapshots`). A run
    without a checkpoint yet is left out (it starts again). A finished run that a later run starts
    from (:func:`kept_sources`) is stored as unfinished at its final checkpoint until that run has
    a checkpoint; the next call's ``--resume`` of it only writes its policy file. Warns when the
    files exceed what one device call returns (8 files, 64 MiB).
    """
    runs, out = Path(runs), Path(out)
    out.mkdir(parents=True, exist_ok=True)
    # what the call put into out before (a regime's free-fall study): it counts against the call's limits
    others = [p for p in sorted(out.iterdir()) if p.is_file() and p.name != "study.json"]
    others = [p for p in others if p.name != "done.tgz" and not p.name.startswith("store_")]
    named = named or parse_plan(STUDY)
    manifest: dict[str, Any] = {"fraction": fraction, "runs": {}, "parts": []}
    if not named.is_study:
        manifest = {"plan": named.name, **manifest}
    stored: list[tuple[str, dict[str, bytes]]] = []
    kept = kept_sources(plan, runs)
    done = io.BytesIO()
    with tarfile.open(fileobj=done, mode="w:gz") as tar:
        for run in plan:
            state, last = run_state(run, runs)
            if state == "finished" and run.name in kept:
                state = "unfinished"  # its final checkpoint stays in the store for the later run
            folder = runs / run.name
            entry = {"state": state, "iteration": last, "iterations": run.iterations}
            manifest["runs"][run.name] = entry
            listed, send = run_snapshots(folder, runs, run.name, last) if state != "absent" else ({}, {})
            if state != "absent":
                entry |= {"policy": run.policy, "snapshots": listed}
            if state == "finished":
                _tar_add(tar, f"policies/{run.policy}", (runs / "policies" / run.policy).read_bytes())
                for f, data in send.items():
                    _tar_add(tar, f"{SNAPSHOTS}/{run.name}/{f}", data)
                for f in sorted(folder.iterdir()):
                    if f.name in RUN_FILES or f.name.startswith("events.out.tfevents."):
                        _tar_add(tar, f"training_runs/{run.name}/{f.name}", f.read_bytes())
            elif state == "unfinished" and last >= 0:
                manifest["runs"][run.name]["state"] = "stored"
                stored.append((run.name, _stored_files(run, folder, last, fraction, send, listed)))
        members = [r for r in plan if r.unit == MEMBERS]
        if members:  # the multi-policy's manifest beside its members' files
            rel = f"{Path(members[0].policy).parent.as_posix()}/manifest.json"
            multi = runs / "policies" / rel
            if multi.is_file() and all(manifest["runs"][r.name]["state"] == "finished" for r in members):
                _tar_add(tar, f"policies/{rel}", multi.read_bytes())
        for log in sorted((runs / "logs").glob("*.log")):
            if _plan_log(named, log.name):
                _tar_add(tar, f"logs/{log.name}", log.read_bytes())
    atomic_write_bytes(out / "done.tgz", done.getvalue())
    budget = OUT_BYTES - len(done.getvalue()) - OUT_MARGIN - sum(p.stat().st_size for p in others)
    for line in defer_snapshots(stored, manifest, budget):
        print(f"warning: {line}")
    part: list[tuple[str, dict[str, bytes]]] = []

    def flush() -> None:
        if not part:
            return
        name = f"store_{len(manifest['parts'])}.tar"
        buf = io.BytesIO()
        with tarfile.open(fileobj=buf, mode="w") as tar:
            for _, files in part:
                for fname, data in files.items():
                    _tar_add(tar, fname, data)
        atomic_write_bytes(out / name, buf.getvalue())
        manifest["parts"].append({"file": name, "runs": [n for n, _ in part]})
        part.clear()

    for entry in stored:
        size = sum(len(d) for d in entry[1].values())
        if part and sum(len(d) for _, fs in part for d in fs.values()) + size > PART_BYTES:
            flush()
        part.append(entry)
    flush()
    atomic_write_text(out / "study.json", json.dumps(manifest, indent=1) + "\n")
    written = [out / "study.json", out / "done.tgz", *(out / p["file"] for p in manifest["parts"])]
    manifest["bytes"] = sum(p.stat().st_size for p in written)
    total = manifest["bytes"] + sum(p.stat().st_size for p in others)
    count = len(written) + len(others)
    if count > OUT_FILES or total > OUT_BYTES:
        print(
            f"warning: {count} files, {total / 2**20:.1f} MiB in {out}: a device call returns "
            f"{OUT_FILES} files and {OUT_BYTES // 2**20} MiB at most; the last parts will not come back"
        )
    return manifest


def _plan_log(plan: Plan, name: str) -> bool:
    """Whether ``runs/logs/<name>`` is of a process of ``plan`` (an extra plan's begin with its
    prefix, ``regimes_<NAME>_``; the study's are the others)."""
    if plan.is_study:
        return not any(name.startswith(f"{root}_") for root in EXTRA_ROOTS)
    return name.startswith(plan.log_prefix)


# ---------------------------------------------------------------------------- unpack (here)


def _extract(archive: Path, dest: Path) -> None:
    with tarfile.open(archive) as tar:
        tar.extractall(dest, filter="data")


def unpack(
    files: Path, repo: Path, medium_cluster: int | None = None, archive: str | None = None
) -> list[str]:
    """Put what ``save`` wrote (in ``files``) into the repository ``repo``: each stored run replaces
    ``checkpoints/<run>/`` (keeping the snapshots the call did not send again); each finished run's
    folder leaves the store, its policy goes to ``policies/``, its snapshots to
    ``policies/snapshots/<policy without .pt>/`` (:mod:`lease.budget.snapshots`), its config and
    events to ``results/training_runs/<run>/`` and it is named in ``checkpoints/finished.json``; logs
    to ``results/training_runs/logs/``. With every member
    finished, ``policies/table_iii/medium.pt`` is a copy of member ``medium_cluster`` (Table III's
    medium group is the multi-policy's member).

    ``archive`` (a name): a study that retrains committed runs keeps what it replaces. A policy file
    or training-run folder about to be replaced first moves to ``policies/<archive>/`` or
    ``results/<archive>/training_runs/`` (same relative path), unless that already holds it (the
    first replaced version is the one kept).

    The manifest's ``"plan"`` (none: the study) must own every run it lists, so that an extra
    plan's files touch only its own store folders and ``finished.json`` entries; only the study's
    members make ``table_iii/medium.pt``."""
    files, repo = Path(files), Path(repo)
    manifest = read_manifest(files)
    if not parse_plan(manifest.get("plan", STUDY)).is_study:
        medium_cluster = None
    store, lines = repo / STORE, []
    refuse_a_slimmed_tree(manifest, repo)
    kept = kept_snapshots(manifest, repo)  # refuses before anything changes
    lines += deferred_lines(manifest, kept)
    finished = read_finished(store / FINISHED)
    for part in manifest["parts"]:
        for name in part["runs"]:
            if (store / name).exists():
                shutil.rmtree(store / name)
        _extract(files / part["file"], store)
        for name in part["runs"]:
            put_back(store / name, kept.get(name, {}))
        lines += [f"{n}: stored ({manifest['runs'][n]['iteration'] + 1} iterations)" for n in part["runs"]]
        for name in part["runs"]:
            finished.pop(name, None)
    with tempfile_dir(repo) as tmp:
        _extract(files / "done.tgz", tmp)
        for name, info in manifest["runs"].items():
            if info["state"] != "finished":
                continue
            if info.get("policy"):
                sent = tmp / SNAPSHOTS / name
                lines += install_snapshots(repo, name, info["policy"], sent, kept.get(name, {}), archive)
            if (store / name).exists():
                shutil.rmtree(store / name)
            dest = repo / "results" / "training_runs" / name
            if archive:
                to = repo / "results" / archive / "training_runs" / name
                lines += _archive(dest, to, repo, incoming=tmp / "training_runs" / name)
            if dest.exists():
                shutil.rmtree(dest)
            shutil.copytree(tmp / "training_runs" / name, dest)
            finished[name] = {"iterations": info["iterations"], "fraction": manifest["fraction"]}
            lines.append(f"{name}: finished ({info['iterations']} iterations)")
        if (tmp / "policies").is_dir():
            if archive:
                for new in sorted(f for f in (tmp / "policies").rglob("*") if f.is_file()):
                    rel = new.relative_to(tmp / "policies")
                    to = repo / "policies" / archive / rel
                    lines += _archive(repo / "policies" / rel, to, repo, incoming=new)
            shutil.copytree(tmp / "policies", repo / "policies", dirs_exist_ok=True)
        if (tmp / "logs").is_dir():
            shutil.copytree(tmp / "logs", repo / "results" / "training_runs" / "logs", dirs_exist_ok=True)
        if (tmp / "policies" / "multi" / "manifest.json").is_file() and medium_cluster is not None:
            medium = repo / "policies" / "table_iii" / "medium.pt"
            medium.parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(repo / "policies" / "multi" / f"cluster_{medium_cluster}.pt", medium)
            lines.append(f"table_iii/medium.pt: member {medium_cluster} of the multi-policy")
    if finished:
        store.mkdir(parents=True, exist_ok=True)
        atomic_write_text(store / FINISHED, json.dumps(dict(sorted(finished.items())), indent=1) + "\n")
    elif (store / FINISHED).is_file():
        (store / FINISHED).unlink()
    for empty in sorted((p for p in store.glob("**/") if p != store), reverse=True):
        if not any(empty.iterdir()):
            empty.rmdir()
    return lines


def refuse_a_slimmed_tree(manifest: dict[str, Any], repo: Path) -> None:
    """:class:`BudgetError` where a finished run would be unpacked while ``lease.device_tree slim``
    has moved committed files into ``.device_stash/``: its policy, snapshots and training record
    replace (and with ``--archive`` keep) files that are not in the tree then, so nothing would be
    archived and ``restore`` would mix the old files into the new folders. Stored runs alone
    touch only the store and the logs, and unpack into a slimmed tree."""
    from lease.device_tree import STASH, holds_stashed_files

    finished = [n for n, info in manifest["runs"].items() if info["state"] == "finished"]
    if finished and holds_stashed_files(repo):
        raise BudgetError(
            f"{len(finished)} run(s) finished ({finished[0]}, ...), and {Path(repo) / STASH} holds the "
            "committed files they replace: run `python -m lease.device_tree restore` first, then unpack"
        )


def read_manifest(files: Path) -> dict[str, Any]:
    """``files/study.json``, checked: its plan (none: the study) owns every run it names."""
    path = Path(files) / "study.json"
    if not path.is_file():
        raise BudgetError(f"{path} not found: pass the folder that holds the study stage's files")
    manifest = json.loads(path.read_text())
    plan = parse_plan(manifest.get("plan", STUDY))
    foreign = [name for name in manifest["runs"] if not plan.owns(name)]
    if foreign:
        raise BudgetError(
            f"{path}: plan {plan.name!r} lists runs of another plan ({', '.join(foreign)}); "
            "it is not what one `save --plan` wrote: take the call's files again"
        )
    return manifest


def _archive(path: Path, to: Path, repo: Path, incoming: Path | dict[str, bytes] | None = None) -> list[str]:
    """Move ``path`` (a file or folder) to ``to`` unless ``to`` exists, ``path`` does not, or
    ``path`` already holds ``incoming`` (what replaces it: a file, a folder, or a folder's files as
    ``{name: bytes}``), so that unpacking a later call that sends the same finished run again keeps
    the archived version rather than the new one; the line that says so."""
    if not path.exists() or to.exists() or (incoming is not None and same_content(path, incoming)):
        return []
    to.parent.mkdir(parents=True, exist_ok=True)
    shutil.move(str(path), str(to))
    return [f"{path.relative_to(repo)}: kept as {to.relative_to(repo)}"]


def same_content(path: Path, incoming: Path | dict[str, bytes]) -> bool:
    """Whether ``path`` holds exactly ``incoming``: the same bytes for a file, the same relative
    paths and bytes for a folder (``incoming`` a folder or ``{relative path: bytes}``)."""
    path = Path(path)
    if isinstance(incoming, dict):
        theirs = incoming
    elif Path(incoming).is_file():
        return path.is_file() and path.read_bytes() == Path(incoming).read_bytes()
    else:
        files = (f for f in Path(incoming).rglob("*") if f.is_file())
        theirs = {str(f.relative_to(incoming)): f.read_bytes() for f in files}
    if not path.is_dir():
        return False
    ours = {str(f.relative_to(path)): f for f in path.rglob("*") if f.is_file()}
    return ours.keys() == theirs.keys() and all(ours[n].read_bytes() == theirs[n] for n in ours)


class tempfile_dir:
    """A temporary folder beside ``repo`` (same file system), removed at the end."""

    def __init__(self, repo: Path) -> None:
        import tempfile

        self._tmp = tempfile.TemporaryDirectory(prefix=".budget_unpack_", dir=repo)

    def __enter__(self) -> Path:
        return Path(self._tmp.name)

    def __exit__(self, *exc: object) -> None:
        self._tmp.cleanup()
