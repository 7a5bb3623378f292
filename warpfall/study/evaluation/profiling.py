"""Where the time goes: a training iteration's :mod:`torch.profiler` operator tables and, on a GPU,
the torch operations that made the host wait
(``python -m warpfall.study.evaluation.bench --members --profile``);
and a control step's time per Warp kernel (``scripts/profile_kernels.py``, the census).

Host syncs drain the GPU's queue, and their call sites say which code to change (docs/SPEED.md
counts them in the members' iteration).
"""

from __future__ import annotations

import contextlib
import time
import warnings
from collections import Counter
from collections.abc import Callable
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


def kernel_times(work: Callable[[], None], cuda: bool) -> tuple[dict[str, float], Counter]:
    """Run ``work()`` and return the time [s] summed per Warp kernel and its launch count.

    CUDA: Warp's activity timing (``wp.timing_begin``), each kernel's execution time on the GPU from
    CUDA events; the caller runs ``work`` eagerly (a graph replay is one activity, not its kernels).
    CPU: each launch runs synchronously, so the wall time of every ``wp.launch`` is its cost (a
    proxy, which also counts the launch's Python overhead).
    """
    import warp as wp

    times: dict[str, float] = {}
    counts: Counter = Counter()

    def add(name: str, seconds: float) -> None:
        times[name] = times.get(name, 0.0) + seconds
        counts[name] += 1

    if cuda:
        wp.timing_begin(cuda_filter=wp.TIMING_KERNEL)
        try:
            work()
        finally:
            results = wp.timing_end()
        for r in results:
            add(r.name.removeprefix("forward kernel "), r.elapsed / 1000.0)
        return times, counts
    launch = wp.launch

    def timed(kernel, *a, **k):
        t = time.perf_counter()
        out = launch(kernel, *a, **k)
        add(getattr(kernel, "key", str(kernel)), time.perf_counter() - t)
        return out

    wp.launch = timed
    try:
        work()
    finally:
        wp.launch = launch
    return times, counts


def kernel_table(times: dict[str, float], counts: Counter, substeps: int, top: int = 25) -> list[str]:
    """Lines ranking :func:`kernel_times`' kernels by summed time: share, ms and launches per
    substep (``substeps``: the physics substeps ``work`` ran), then the totals per substep."""
    total = sum(times.values())
    lines = [f"{'share':>6} {'ms/substep':>10} {'launches/substep':>16}  kernel"]
    for k, v in sorted(times.items(), key=lambda x: -x[1])[:top]:
        lines.append(f"{100 * v / total:5.1f}% {1000 * v / substeps:10.4f} {counts[k] / substeps:16.2f}  {k}")
    lines.append(
        f"kernels per substep: {sum(counts.values()) / substeps:.0f} launches, "
        f"{1000 * total / substeps:.3f} ms of kernel time"
    )
    return lines
