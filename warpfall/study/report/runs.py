"""What the report reads from a run or an evaluation row: TensorBoard scalars, wall-clock, the
and the iterations behind a policy file (the number formats of its tables are
:mod:`warpfall.study.evaluation.tables`)."""

from __future__ import annotations

import functools
from pathlib import Path

import numpy as np


@functools.cache
def _events(run: Path):
    """The TensorBoard events of a run directory, read once (every tag comes from the same files)."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(str(run), size_guidance={"scalars": 0})
    acc.Reload()
    return acc


def scalars(run: Path, tag: str) -> tuple[np.ndarray, np.ndarray]:
    acc = _events(run)
    if tag not in acc.Tags()["scalars"]:
        return np.zeros(0), np.zeros(0)
    ev = acc.Scalars(tag)
    return np.array([e.step for e in ev]), np.array([e.value for e in ev])


def wall_clock_s(run: Path) -> float:
    """Sum of the logged collection and learning time of every iteration of a run [s]."""
    return float(sum(scalars(run, t)[1].sum() for t in ("Perf/collection_s", "Perf/learning_s")))


def trained_iterations(policy: Path) -> int | None:
    """Iterations behind a policy file: its checkpoint's iteration + 1 (None without the file)."""
    import torch

    if not policy.is_file():
        return None
    return int(torch.load(policy, map_location="cpu", weights_only=False)["iteration"]) + 1
