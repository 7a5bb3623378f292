"""warpfall.study.evaluation.profiling: the host-sync call sites of a profiled iteration, counted by hand."""

from __future__ import annotations

import warnings

from warpfall import paths
from warpfall.study.evaluation.profiling import SYNC_MESSAGE, recorded_syncs, sync_sites_table


def warning(message: str, filename: str, lineno: int) -> warnings.WarningMessage:
    return warnings.WarningMessage(UserWarning(message), UserWarning, filename, lineno)


def test_sync_sites_are_counted_by_call_site_hand_worked():
    """Three syncs at model.py:88, one in torch's package, and one unrelated warning (not counted):
    4 syncs at 2 sites, the project's file relative to the repository, most frequent first."""
    model = str(paths.ROOT / "warpfall" / "ppo" / "model.py")
    torch_file = "/opt/venv/lib/python3.12/site-packages/torch/distributions/normal.py"
    caught = [warning(f"called a {SYNC_MESSAGE}", model, 88)] * 3 + [
        warning(f"called a {SYNC_MESSAGE}", torch_file, 56),
        warning("something else", model, 88),
    ]
    assert sync_sites_table(caught).splitlines() == [
        "4 synchronising torch operations at 2 call sites",
        "       3  warpfall/ppo/model.py:88",
        "       1  torch/distributions/normal.py:56",
    ]
    assert sync_sites_table(caught, rows=1).count("\n") == 2
    assert sync_sites_table([]).splitlines() == ["0 synchronising torch operations at 0 call sites"]


def test_recorded_syncs_without_cuda_records_nothing():
    with warnings.catch_warnings(record=True) as outside, recorded_syncs(False) as caught:
        warnings.simplefilter("always")
        warnings.warn(f"called a {SYNC_MESSAGE}", stacklevel=1)  # no CUDA: left to the caller
    assert caught == [] and len(outside) == 1


def test_kernel_times_on_the_cpu_count_each_launch():
    """Three launches of one kernel on the CPU: one row, three launches, a positive time."""
    import warp as wp

    from warpfall.study.evaluation.profiling import kernel_table, kernel_times

    @wp.kernel
    def twice(a: wp.array(dtype=float)):
        i = wp.tid()
        a[i] = 2.0 * a[i]

    a = wp.ones(4, dtype=float, device="cpu")
    times, counts = kernel_times(
        lambda: [wp.launch(twice, dim=4, inputs=[a], device="cpu") for _ in range(3)], False
    )
    assert list(counts.values()) == [3] and list(times.values())[0] > 0
    assert a.numpy().tolist() == [8.0] * 4
    lines = kernel_table(times, counts, substeps=3)
    assert (
        len(lines) == 3 and lines[1].split()[2] == "1.00" and lines[-1].startswith("kernels per substep: 1 ")
    )
