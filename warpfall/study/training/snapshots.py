"""Snapshots: a run's policy at fractions of its planned iterations, kept beside the final one, so
that methods can be compared at equal shares of their budgets (the study's budget curves).

``train.py --snapshots 0.25,0.5,0.75`` writes ``<run_dir>/policy_<it>.pt`` for each fraction ``q``
of ``--iterations N``: the policy after ``round(q N)`` iterations (halves up, at least one), so
``it = round(q N) - 1`` is the iteration of the checkpoint it comes from (``model_<it>.pt``). The
final iteration ``N - 1`` is the run's own policy file, never a snapshot. The loop saves a
checkpoint at each such iteration whatever ``--save-interval`` says
(:attr:`~warpfall.ppo.loop.IterationLoop.snapshot_iterations`), and the snapshot is reduced from it
as the final policy file is (:func:`~warpfall.study.training.rundir.write_policy_file`: actor,
normaliser and run config, ~0.8 MB, what ``evaluate.py`` loads).

A resumed run writes the snapshots after its checkpoint and keeps those before; one whose checkpoint
is there but whose file is not (a crash between the two) is written when the run starts again
(:func:`attach`). The iterations follow the run's current total: a run resumed with a new
``--iterations`` makes the snapshots of the new total from then on.

Plain Python at import (no torch), so that the budget tools can read the names and fractions.
"""

from __future__ import annotations

import math
import os
import re
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

SNAPSHOT_PATTERN = re.compile(r"policy_(\d+)\.pt")
STUDY_FRACTIONS = (0.25, 0.5, 0.75)
"""The fractions every run of the study snapshots (``lease.budget``), besides its final policy."""


def check_fractions(values: Iterable[float], flag: str = "--snapshots") -> tuple[float, ...]:
    """``values`` sorted without repeats, or a ValueError naming the value, what is accepted and
    an example: each a number strictly between 0 and 1 (1 is the run's own policy file)."""
    out = []
    for v in values:
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or not 0 < v < 1:
            raise ValueError(
                f"{flag}: {v!r} is not a fraction of the run's iterations; accepted: numbers strictly "
                f"between 0 and 1 (the end is the run's policy file), e.g. {flag} "
                + ",".join(f"{q:g}" for q in STUDY_FRACTIONS)
            )
        out.append(float(v))
    return tuple(sorted(set(out)))


def parse_fractions(text: str, flag: str = "--snapshots") -> tuple[float, ...]:
    """``"0.25,0.5,0.75"`` -> ``(0.25, 0.5, 0.75)`` (:func:`check_fractions`); ``""`` -> none."""
    parts = [p.strip() for p in str(text).split(",") if p.strip()]
    values = []
    for p in parts:
        try:
            values.append(float(p))
        except ValueError:
            raise ValueError(
                f"{flag}: {p!r} is not a number; give comma-separated fractions, e.g. {flag} "
                + ",".join(f"{q:g}" for q in STUDY_FRACTIONS)
            ) from None
    return check_fractions(values, flag)


def scaled(n: int, fraction: float) -> int:
    """``round(n * fraction)``, halves rounded up, at least 1: the iterations of a fraction of a
    budget (the study's scaled budgets, ``lease.budget.plan``, and the snapshots here)."""
    return max(1, int(math.floor(n * fraction + 0.5)))


def snapshot_iteration(fraction: float, iterations: int) -> int:
    """The checkpoint iteration of ``fraction`` of ``iterations``: :func:`scaled` ``- 1``, at least 0."""
    return scaled(iterations, fraction) - 1


def snapshot_iterations(fractions: Sequence[float], iterations: int) -> tuple[int, ...]:
    """The iterations of every fraction's snapshot, ascending, without the final one (``iterations -
    1``: the run's policy file) and without repeats (a short run)."""
    its = {snapshot_iteration(q, iterations) for q in fractions}
    return tuple(sorted(it for it in its if it < iterations - 1))


def snapshot_path(run_dir: str | os.PathLike[str], it: int) -> Path:
    return Path(run_dir) / f"policy_{it}.pt"


def snapshot_files(folder: str | os.PathLike[str]) -> dict[int, Path]:
    """``{it: path}`` of every ``policy_<it>.pt`` in ``folder`` (a run directory), ascending."""
    folder = Path(folder)
    found = {}
    for p in folder.iterdir() if folder.is_dir() else []:
        if m := SNAPSHOT_PATTERN.fullmatch(p.name):
            found[int(m.group(1))] = p
    return dict(sorted(found.items()))


def attach(
    runner: Any,
    runs: Sequence[tuple[Path, dict[str, Any]]],
    iterations: int,
    fractions: Sequence[float],
    main: bool = True,
) -> tuple[int, ...]:
    """Make ``runner`` (an :class:`~warpfall.ppo.loop.IterationLoop`, resumed already) write the
    snapshots of ``fractions`` of ``iterations`` for its runs ``(run_dir, config record)``, in the
    order of the paths its ``save`` returns; write those its checkpoints hold but whose file is
    missing. ``main``: this process writes files (rank 0). Returns the snapshot iterations."""
    from warpfall.study.training.rundir import write_policy_file

    its = snapshot_iterations(fractions, iterations)
    runner.snapshot_iterations = frozenset(its)
    if not its or not main:
        return its

    def write(it: int, saved: os.PathLike[str] | Sequence[os.PathLike[str]]) -> None:
        paths = [saved] if isinstance(saved, (str, os.PathLike)) else list(saved)
        for checkpoint, (run_dir, record) in zip(paths, runs, strict=True):
            write_policy_file(Path(checkpoint), snapshot_path(run_dir, it), record)

    runner.on_snapshot = write
    for run_dir, record in runs:  # a crash between a snapshot's checkpoint and its file
        for it in its:
            checkpoint = Path(run_dir) / f"model_{it}.pt"
            if it < runner.iteration and checkpoint.is_file() and not snapshot_path(run_dir, it).is_file():
                write_policy_file(checkpoint, snapshot_path(run_dir, it), record)
    return its
