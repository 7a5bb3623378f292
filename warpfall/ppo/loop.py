"""The on-policy iteration loop, one for :class:`~warpfall.ppo.runner.OnPolicyRunner` and
:class:`~warpfall.ppo.concurrent.ConcurrentRunner`.

Per iteration ``it``: collect a rollout and its returns, update the policy and log, then save a
checkpoint every ``save_interval`` iterations (``it % save_interval == 0``) and after the last one.
The runners fill in the steps (the hooks of :class:`IterationLoop`).

Snapshots: an iteration in ``snapshot_iterations`` gets a checkpoint whatever the interval, and
``on_snapshot(it, saved)`` is called with its path(s) after it is written (on the main rank), so
that a caller can keep the policy of that moment (the study's budget curves). Saving reads the
state only, so a run with snapshots trains exactly as one without.

SIGINT: the first Ctrl-C lets the running iteration finish, writes a checkpoint and then raises
``KeyboardInterrupt``; a second Ctrl-C aborts at once without a checkpoint.
"""

from __future__ import annotations

import os
import signal
import threading
import time
from collections.abc import Callable, Sequence
from typing import Any

import torch
from tqdm import tqdm


class IterationLoop:
    """:meth:`learn` runs the iterations; a subclass provides the hooks and these attributes:

    ``iteration`` (index of the next iteration), ``device`` (of the policies), ``save_interval``,
    ``max_iterations`` (where :meth:`learn` stops by default), ``is_main`` (shows the progress bar).
    ``snapshot_iterations`` and ``on_snapshot`` may be set on an instance (module docstring).
    """

    progress_label = "PPO"
    is_main = True
    snapshot_iterations: frozenset[int] = frozenset()
    on_snapshot: Callable[[int, Any], None] | None = None
    iteration: int
    device: torch.device
    save_interval: int
    max_iterations: int

    def learn(self, num_iterations: int | None = None) -> list[Any]:
        """Run ``num_iterations`` more iterations (default: up to ``max_iterations``).

        Returns:
            One record per iteration, what :meth:`update` returned.
        """
        start = self.iteration
        stop = start + num_iterations if num_iterations is not None else self.max_iterations
        self.start_learning()
        history: list[Any] = []
        with (
            DeferredInterrupt() as interrupt,
            tqdm(
                range(start, stop), desc=self.progress_label, unit="it", disable=not self.is_main
            ) as progress,
        ):
            for it in progress:
                t0 = time.perf_counter()
                self.collect()  # 1. rollout with the current policy, 2. its GAE returns
                synchronize(self.device)
                record = self.update(it, collection_s=time.perf_counter() - t0)  # 3. PPO update, logged
                history.append(record)
                progress.set_postfix(self.progress_postfix(record))
                stopping = self.should_stop(interrupt.requested)
                snapshot = it in self.snapshot_iterations
                if it % self.save_interval == 0 or it == stop - 1 or stopping or snapshot:
                    saved = self.save()
                    if snapshot and self.is_main and self.on_snapshot is not None:
                        self.on_snapshot(it, saved)
                    if stopping:
                        self.flush()
                        tqdm.write(f"interrupted: saved {_names(saved)}")
                        raise KeyboardInterrupt
        self.flush()
        return history

    # ------------------------------------------------------------------ hooks
    def start_learning(self) -> None:
        """Before the first iteration of :meth:`learn`: training mode, logs open, first observation."""
        raise NotImplementedError

    def collect(self) -> None:
        """Step the env ``num_steps_per_env`` times with the current policy, then compute the returns."""
        raise NotImplementedError

    def update(self, it: int, collection_s: float) -> Any:
        """Update on the collected rollout, log iteration ``it`` (its collection took ``collection_s``)
        and advance ``iteration``; returns the iteration's record."""
        raise NotImplementedError

    def progress_postfix(self, record: Any) -> dict[str, str]:
        """What the progress bar shows after an iteration."""
        return {}

    def should_stop(self, interrupted: bool) -> bool:
        """Stop after this iteration? (data-parallel: every rank decides the same)."""
        return interrupted

    def save(self) -> os.PathLike[str] | Sequence[os.PathLike[str]]:
        """Write the checkpoint(s) of the last completed iteration; returns their path(s)."""
        raise NotImplementedError

    def flush(self) -> None:
        """Flush the logs to disk."""
        raise NotImplementedError


def _names(saved: os.PathLike[str] | Sequence[os.PathLike[str]]) -> str:
    return str(saved) if isinstance(saved, os.PathLike) else ", ".join(map(str, saved))


def synchronize(device: torch.device) -> None:
    """Wait for the device's queued work (CUDA), so that wall-clock timings measure it."""
    if device.type == "cuda":
        torch.cuda.synchronize(device)


class DeferredInterrupt:
    """Within the block, the first SIGINT sets ``requested``; a second one raises ``KeyboardInterrupt``.

    Only active in the main thread (the only one that receives signals).
    """

    def __enter__(self) -> DeferredInterrupt:
        self.requested = False
        self._previous = None
        if threading.current_thread() is threading.main_thread():
            self._previous = signal.signal(signal.SIGINT, self._handle)
        return self

    def _handle(self, signum: int, frame: object) -> None:
        if self.requested:
            raise KeyboardInterrupt
        self.requested = True
        tqdm.write("SIGINT: finishing this iteration and saving a checkpoint (Ctrl-C again to abort)")

    def __exit__(self, *exc_info: object) -> None:
        if self._previous is not None:
            signal.signal(signal.SIGINT, self._previous)
