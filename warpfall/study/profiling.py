"""Where a training iteration's time goes: :mod:`torch.profiler` operator tables and, on a GPU, the
torch operations that made the host wait (``python -m warpfall.study.bench --members --profile``).

Host syncs drain the GPU's queue: in the 12 members' iteration the H100 profile counted 1908
``cudaStreamSynchronize`` calls (docs/SPEED.md), and the call sites say which code to change.
"""

from __future__ import annotations

import contextlib
import warnings
from collections import Counter
from pathlib import Path

import torch

from warpfall import paths
from warpfall.io import atomic_write_text

SYNC_MESSAGE = "synchronizing CUDA operation"  # torch's warning under set_sync_debug_mode("warn")


@contextlib.contextmanager
def recorded_syncs(cuda: bool):
    """The block's torch operations that made the host wait for the GPU, as the warnings of
    ``torch.cuda.set_sync_debug_mode("warn")`` (a list, filled when the block ends; always ``[]``
    without CUDA). Other warnings of the block are issued again after it, not swallowed. Warp's own
    synchronisations are not torch operations and are not seen."""
    syncs: list[warnings.WarningMessage] = []
    if not cuda:
        yield syncs
        return
    previous = torch.cuda.get_sync_debug_mode()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        torch.cuda.set_sync_debug_mode("warn")
        try:
            yield syncs
        finally:
            torch.cuda.set_sync_debug_mode(previous)
    syncs += [w for w in caught if SYNC_MESSAGE in str(w.message)]
    for w in caught:
        if SYNC_MESSAGE not in str(w.message):
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno, source=w.source)


def sync_sites_table(caught: list[warnings.WarningMessage], rows: int = 30) -> str:
    """The synchronising operations of :func:`recorded_syncs` counted by Python call site (the
    project's files relative to the repository, others from their package), most frequent first."""

    def site(w: warnings.WarningMessage) -> str:
        f = Path(w.filename)
        if f.is_relative_to(paths.ROOT):
            name = f.relative_to(paths.ROOT).as_posix()
        else:
            name = str(f).split("site-packages/")[-1]
        return f"{name}:{w.lineno}"

    counts = Counter(site(w) for w in caught if SYNC_MESSAGE in str(w.message))
    lines = [f"{sum(counts.values())} synchronising torch operations at {len(counts)} call sites"]
    lines += [f"{n:8d}  {where}" for where, n in counts.most_common(rows)]
    return "\n".join(lines) + "\n"


def write_profile(work, device, path: Path, rows: int = 40) -> Path:
    """Run ``work()`` under :mod:`torch.profiler` (CPU, and CUDA on a GPU) and write its operator
    tables, sorted by self CPU time and by CUDA time, to ``path`` (atomically); on a GPU also
    where torch made the host wait for it (:func:`sync_sites_table`)."""
    from torch.profiler import ProfilerActivity, profile

    cuda = torch.device(device).type == "cuda"
    activities = [ProfilerActivity.CPU] + ([ProfilerActivity.CUDA] if cuda else [])
    with profile(activities=activities) as prof, recorded_syncs(cuda) as syncs:
        work()
        if cuda:
            torch.cuda.synchronize(device)
    avg = prof.key_averages()
    text = "# sorted by self CPU time\n" + avg.table(sort_by="self_cpu_time_total", row_limit=rows)
    if cuda:
        text += "\n# sorted by CUDA time\n" + avg.table(sort_by="cuda_time_total", row_limit=rows)
        sites = sync_sites_table(syncs)
        text += "\n# torch operations that synchronised with the GPU, by call site\n" + sites
    return atomic_write_text(path, text)
