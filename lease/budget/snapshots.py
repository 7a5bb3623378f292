"""The runs' snapshots (``train.py --snapshots``: ``runs/<run>/policy_<it>.pt``, the policy at 25,
50 and 75 % of its iterations) through the store, so that no lease loses one.

* An unfinished run keeps its snapshots in its store folder, packed as its checkpoint is
  (``checkpoints/<run>/policy_<it>.pt.bsz``); ``restore`` writes them back into ``runs/<run>/``.
* A finished run's snapshots go to ``policies/snapshots/<its policy path without .pt>/it<it>.pt``
  (``policies/snapshots/multi/cluster_3/it74.pt``), beside its final policy file; the folder is the
  run's and is replaced as a whole (with ``--archive NAME`` the old one first moves to
  ``policies/NAME/snapshots/...``, as the policy file does).
* A call returns at most 64 MiB and twelve stored members are 44.5 MiB, so a snapshot that the
  store already held when the call began is not sent again: ``restore`` records them with their
  SHA-256 in ``runs/study_stored_snapshots.json``, ``save`` lists every snapshot of a run in
  ``study.json`` with ``sent`` false for those, and ``unpack`` takes them from ``checkpoints/``
  here, after checking their hash; it refuses before changing anything when one is not there
  (the files of an earlier call not unpacked yet).
* A call need not carry them: a stored run's ``progress.json`` records the SHA-256 of the snapshots
  its folder holds (``snapshot_sha256``), ``lease.device_tree slim`` leaves their packed files
  here, and the device counts each recorded one as held by the store (unless ``runs/`` has another
  file of that name), lists it unsent, and ``unpack`` takes it from the store here or from
  ``.device_stash/``. Twelve members with three snapshots each are 67 MB, more than a call carries.
* Where the store's parts would still not fit the call's 64 MiB (the 12 members making all three
  snapshots in one call and stopping short of their end: 67 MiB), the latest snapshots wait on the
  device (``"deferred"``): the next call of the warm machine sends them; a fresh machine cannot, and
  those points of the curves are lost (``save`` and ``unpack`` say so).
"""

from __future__ import annotations

import hashlib
import json
import shutil
from pathlib import Path
from typing import Any

from lease.budget.packing import HEADER_BYTES, PACKED_SUFFIX, pack_bytes, packed_sha256, unpack_bytes
from lease.budget.plan import BudgetError
from warpfall.io import atomic_write_bytes, atomic_write_text
from warpfall.study.training.snapshots import SNAPSHOT_PATTERN, snapshot_files

STORED = "study_stored_snapshots.json"  # in runs/: {run: {file: sha256}} of what the store held
SNAPSHOTS = "snapshots"  # under policies/, and the folder of done.tgz


def sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def policy_folder(policy: str) -> str:
    """``multi/cluster_3.pt`` -> ``snapshots/multi/cluster_3``: a run's snapshot folder under
    ``policies/``."""
    return f"{SNAPSHOTS}/{policy.removesuffix('.pt')}"


def snapshot_name(it: int) -> str:
    """The file of iteration ``it`` under ``policies/snapshots/...``."""
    return f"it{it}.pt"


def iteration_of(file: str) -> int:
    """``policy_224.pt`` -> 224."""
    return int(SNAPSHOT_PATTERN.fullmatch(file).group(1))


def recorded_snapshots(folder: Path) -> dict[str, str]:
    """``{policy_<it>.pt: sha256}`` that a store folder's ``progress.json`` records it holds."""
    from lease.budget.store import read_progress

    return read_progress(Path(folder)).get("snapshot_sha256", {})


def left_here(folder: Path) -> list[Path]:
    """The packed snapshots of a store folder that a device call need not carry: those its
    ``progress.json`` records with the hash their header holds."""
    recorded = recorded_snapshots(folder)
    return [
        packed
        for file, packed in stored_snapshots(folder).items()
        if recorded.get(file) == packed_sha256(_head(packed), str(packed))
    ]


def _head(path: Path) -> bytes:
    with open(path, "rb") as handle:
        return handle.read(HEADER_BYTES)


def stored_snapshots(folder: Path) -> dict[str, Path]:
    """``{policy_<it>.pt: packed file}`` of a store folder."""
    out = {}
    for p in sorted(Path(folder).glob(f"policy_*.pt{PACKED_SUFFIX}")):
        name = p.name.removesuffix(PACKED_SUFFIX)
        if SNAPSHOT_PATTERN.fullmatch(name):
            out[name] = p
    return out


# ---------------------------------------------------------------------------- device


def restore_snapshots(store_folder: Path, target: Path, runs: Path, name: str) -> int:
    """Write a stored run's snapshots into ``target`` (``runs/<name>``) where it lacks them, and record
    in ``runs/study_stored_snapshots.json`` those that the store holds: the carried ones as they are
    there, and those its ``progress.json`` records that the call left in the store here (unless
    ``target`` has a different file of that name); returns how many the store holds."""
    marker = Path(runs) / STORED
    known = json.loads(marker.read_text()) if marker.is_file() else {}
    held = {}
    carried = stored_snapshots(store_folder)
    for file, packed in carried.items():
        data = unpack_bytes(packed.read_bytes(), str(packed))
        path = Path(target) / file
        if not path.is_file():
            atomic_write_bytes(path, data)
        if path.read_bytes() == data:
            held[file] = sha256(data)
    for file, digest in recorded_snapshots(store_folder).items():
        path = Path(target) / file
        if file not in carried and (not path.is_file() or sha256(path.read_bytes()) == digest):
            held[file] = digest
    known[name] = held
    atomic_write_text(marker, json.dumps(known, indent=1, sort_keys=True) + "\n")
    return len(held)


def run_snapshots(folder: Path, runs: Path, name: str, last: int) -> tuple[dict[str, Any], dict[str, bytes]]:
    """A run's snapshots up to its checkpoint ``last``: ``({file: {"sha256", "sent"}}, {file: bytes
    to send})``; one the store held at ``restore`` (same hash, or not on this machine) is not sent."""
    marker = Path(runs) / STORED
    held = json.loads(marker.read_text()).get(name, {}) if marker.is_file() else {}
    listed, send = {}, {}
    for it, path in snapshot_files(folder).items():
        if it > last:
            continue
        data = path.read_bytes()
        digest = sha256(data)
        sent = held.get(path.name) != digest
        listed[path.name] = {"sha256": digest, "sent": sent}
        if sent:
            send[path.name] = data
    for file, digest in held.items():  # left in the store here by the call (slim)
        if file not in listed and iteration_of(file) <= last:
            listed[file] = {"sha256": digest, "sent": False}
    return dict(sorted(listed.items(), key=lambda kv: iteration_of(kv[0]))), send


def defer_snapshots(
    stored: list[tuple[str, dict[str, bytes]]], manifest: dict[str, Any], budget: int
) -> list[str]:
    """Leave the stored runs' snapshots out of ``stored`` (``{store name: bytes}`` per run), the
    highest iterations of the last runs first, until its bytes fit ``budget``; marks them
    ``"deferred"`` in ``manifest`` and returns a line for each."""
    lines = []
    total = sum(len(d) for _, files in stored for d in files.values())
    for name, files in reversed(stored):
        snaps = {}  # iteration -> the file's name in the store, for the snapshots among ``files``
        for f in files:
            if m := SNAPSHOT_PATTERN.fullmatch(f.removeprefix(f"{name}/").removesuffix(PACKED_SUFFIX)):
                snaps[int(m.group(1))] = f
        for it in sorted(snaps, reverse=True):
            if total <= budget:
                return lines
            total -= len(files.pop(snaps[it]))
            file = f"policy_{it}.pt"
            progress = json.loads(files[f"{name}/progress.json"])  # the store here will not hold it
            progress.get("snapshot_sha256", {}).pop(file, None)
            files[f"{name}/progress.json"] = (json.dumps(progress, indent=1) + "\n").encode()
            manifest["runs"][name]["snapshots"][file] |= {"sent": False, "deferred": True}
            lines.append(
                f"{name}: snapshot {file} waits on the device (this call's files would pass "
                f"{budget / 2**20:.1f} MiB): the next call of this machine sends it, a fresh one cannot"
            )
    return lines


# ---------------------------------------------------------------------------- here


def kept_snapshots(manifest: dict[str, Any], repo: Path) -> dict[str, dict[str, bytes]]:
    """``{run: {file: bytes}}`` of the snapshots that ``manifest`` did not send, from the store here
    (or, for a run finished and unpacked already, its ``policies/snapshots/`` folder);
    :class:`BudgetError` before anything changes where one is missing or differs, unless the call
    deferred it (:func:`deferred_lines`)."""
    out: dict[str, dict[str, bytes]] = {}
    for name, info in manifest["runs"].items():
        for file, snap in (info.get("snapshots") or {}).items():
            if snap["sent"]:
                continue
            data, where = _held_here(Path(repo), name, info.get("policy"), file)
            if data is not None and sha256(data) == snap["sha256"]:
                out.setdefault(name, {})[file] = data
            elif not snap.get("deferred"):
                raise BudgetError(
                    f"{name}: its snapshot {file} was in the store the device restored, but {where} "
                    f"{'differs' if data is not None else 'is not here'}; unpack the earlier calls' files "
                    "first (in order), or take checkpoints/ back from git (git checkout -- checkpoints)"
                )
    return out


def _held_here(repo: Path, name: str, policy: str | None, file: str) -> tuple[bytes | None, Path]:
    """A snapshot's bytes in the store here (or where ``slim`` moved it), else in the run's
    ``policies/snapshots/`` folder; and where it was looked for."""
    from lease.budget.store import STORE
    from lease.device_tree import STASH

    packed = repo / STORE / name / f"{file}{PACKED_SUFFIX}"
    for where in (packed, repo / STASH / STORE / name / packed.name):
        if where.is_file():
            return unpack_bytes(where.read_bytes(), str(where)), where
    if policy:
        it = iteration_of(file)
        installed = repo / "policies" / policy_folder(policy) / snapshot_name(it)
        if installed.is_file():
            return installed.read_bytes(), installed
    return None, packed


def deferred_lines(manifest: dict[str, Any], kept: dict[str, dict[str, bytes]]) -> list[str]:
    """A line for each snapshot the call left on the device that the store here does not hold."""
    return [
        f"{name}: snapshot {file} is still on the device (the call's files were full): the next call "
        "of that machine sends it; from a fresh machine it is lost"
        for name, info in manifest["runs"].items()
        for file, snap in (info.get("snapshots") or {}).items()
        if snap.get("deferred") and file not in kept.get(name, {})
    ]


def put_back(store_folder: Path, kept: dict[str, bytes]) -> None:
    """The kept snapshots of a run into its new store folder, packed."""
    for file, data in kept.items():
        atomic_write_bytes(Path(store_folder) / f"{file}{PACKED_SUFFIX}", pack_bytes(data))


def install_snapshots(
    repo: Path, name: str, policy: str, sent: Path, kept: dict[str, bytes], archive: str | None
) -> list[str]:
    """A finished run's snapshots (``sent``: the folder of done.tgz's, ``kept``: from
    :func:`kept_snapshots`) into ``policies/snapshots/<policy without .pt>/it<it>.pt``, replacing
    the folder; lines that say what moved."""
    from lease.budget.store import _archive

    files = {p.name: p.read_bytes() for p in sorted(Path(sent).glob("policy_*.pt"))} if sent.is_dir() else {}
    files.update(kept)
    rel = policy_folder(policy)
    dest = Path(repo) / "policies" / rel
    its = sorted(int(SNAPSHOT_PATTERN.fullmatch(f).group(1)) for f in files)
    incoming = {snapshot_name(it): files[f"policy_{it}.pt"] for it in its}
    lines = _archive(dest, Path(repo) / "policies" / archive / rel, repo, incoming) if archive else []
    if dest.exists():
        shutil.rmtree(dest)
    for it in its:
        atomic_write_bytes(dest / snapshot_name(it), files[f"policy_{it}.pt"])
    if its:
        lines.append(f"{name}: snapshots {', '.join(snapshot_name(i) for i in its)} in policies/{rel}/")
    return lines
