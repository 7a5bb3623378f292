"""Progress of a batched simulation, with the first batch as a step of its own.

Warp compiles (or loads from its cache) the simulation's kernels while the first batch runs: up to
a minute and a half on a GPU, as long as several batches. A bar that counted it would promise a far
too early end, so the first batch is reported as one line, and the bar starts after it with that
batch as its initial count, which tqdm leaves out of its rate and so out of the ETA.
"""

from __future__ import annotations

import sys
import time

from tqdm import tqdm


class BatchProgress:
    """``update(n)`` per finished item, ``batch_done()`` after each batch, ``close()`` at the end."""

    def __init__(self, total: int, desc: str, unit: str = "ep", disable: bool = False) -> None:
        self.total, self.desc, self.unit, self.disable = total, desc, unit, disable
        self.done = 0
        self.bar: tqdm | None = None
        self.t0 = time.perf_counter()
        if not disable:
            tqdm.write(f"{desc}: first batch, with the kernel compilation of a first run ...", sys.stderr)

    def update(self, n: int) -> None:
        self.done += n
        if self.bar is not None:
            self.bar.update(n)

    def batch_done(self) -> None:
        if self.bar is not None or self.disable:
            return
        seconds = time.perf_counter() - self.t0
        done = f"{self.done} of {self.total} {self.unit}"
        tqdm.write(f"{self.desc}: first batch ({done}) in {seconds:.1f} s", sys.stderr)
        if self.done < self.total:
            self.bar = tqdm(total=self.total, initial=self.done, desc=self.desc, unit=self.unit)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
