"""Policy files of the store's unfinished runs, so that a study between leases can be evaluated
where it stands (``python -m lease.budget interim``).

A stored run holds its latest checkpoint and its snapshots (lease/budget/store.py). ``interim``
writes, for every stored run under ``--runs`` (a folder of the store: ``multi`` for the members),
the policy file of its checkpoint (``--at checkpoint``) or of one of its snapshots (``--at 149``),
named as the final one will be (``cluster_3.pt``), and for the members the multi-policy's
``manifest.json``, so that ``evaluate.py --method "NAME=DIR"`` reads the folder as it reads
``policies/multi``. Each file records its iteration; ``interim.json`` lists them with the
SHA-256 of what they came from.
"""

from __future__ import annotations

import hashlib
import json
import tempfile
from pathlib import Path
from typing import Any

from lease.budget.packing import PACKED_SUFFIX, unpack_bytes
from lease.budget.plan import BudgetError
from lease.budget.store import checkpoint_iterations, stored_runs
from warpfall.io import atomic_write_bytes, atomic_write_text

CHECKPOINT = "checkpoint"
RECORD = "interim.json"


def parse_at(text: str) -> str | int:
    """``checkpoint`` or a snapshot iteration (``149``); :class:`BudgetError` otherwise."""
    if text == CHECKPOINT:
        return text
    if text.isdigit():
        return int(text)
    raise BudgetError(
        f"--at {text!r}: give {CHECKPOINT} (the stored checkpoint) or a snapshot's iteration, e.g. 149"
    )


def export_interim(store: Path, runs: str, out: Path, at: str | int) -> list[str]:
    """The policy files of the stored runs under ``store/runs`` at ``at`` into ``out``; lines that
    say what was written. Refuses, before writing, a folder without stored runs, a run without the
    snapshot asked for, and an ``out`` that holds files."""
    from warpfall.study.training.rundir import write_manifest, write_policy_file

    folders = {n: f for n, f in stored_runs(store).items() if n.startswith(runs.rstrip("/") + "/")}
    if not folders:
        raise BudgetError(f"{store}/{runs}: no stored run there; `python -m lease.budget status` lists them")
    if out.exists() and any(out.iterdir()):
        raise BudgetError(f"{out}: holds files already; name an empty or new folder")
    sources = {}  # run -> (packed file, its iteration)
    for name, folder in folders.items():
        iteration = checkpoint_iterations(folder, PACKED_SUFFIX)[-1] if at == CHECKPOINT else at
        stem = "model" if at == CHECKPOINT else "policy"
        source = folder / f"{stem}_{iteration}.pt{PACKED_SUFFIX}"
        if not source.is_file():
            have = sorted(p.name for p in folder.glob(f"policy_*.pt{PACKED_SUFFIX}"))
            raise BudgetError(f"{name}: no {source.name} in the store (it holds {have}); pick another --at")
        sources[name] = source, iteration
    record: dict[str, Any] = {"store": str(store), "at": at, "files": {}}
    lines = []
    for name, (source, iteration) in sources.items():
        data = unpack_bytes(source.read_bytes(), str(source))
        target = out / f"{Path(name).name}.pt"
        if at == CHECKPOINT:
            with tempfile.TemporaryDirectory() as tmp:
                checkpoint = atomic_write_bytes(Path(tmp) / source.name.removesuffix(PACKED_SUFFIX), data)
                config = json.loads((source.parent / "config.json").read_text())
                write_policy_file(checkpoint, target, config)
        else:
            atomic_write_bytes(target, data)
        record["files"][target.name] = {
            "run": name,
            "iteration": iteration,
            "from": source.name,
            "sha256": hashlib.sha256(data).hexdigest(),
        }
        lines.append(f"{name}: {target} (iteration {iteration}, from {source.name})")
    members = sorted(record["files"])
    k = len(members)
    if members == sorted(f"cluster_{c}.pt" for c in range(k)):
        write_manifest(out, k)
        lines.append(f"{out}/manifest.json: the {k} members as one multi-policy")
    atomic_write_text(out / RECORD, json.dumps(record, indent=1) + "\n")
    return lines
