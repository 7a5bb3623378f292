"""warpfall.study.profiling: the host-sync call sites of a profiled iteration, counted by hand."""

from __future__ import annotations

import warnings

from warpfall import paths
from warpfall.study.profiling import SYNC_MESSAGE, recorded_syncs, sync_sites_table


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
