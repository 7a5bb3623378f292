"""Committed artifacts (``results/``, ``policies/``) are replaced only when asked for.

Every command that can write over a committed file checks its outputs with
:func:`refuse_to_replace` before any simulation: without ``--overwrite`` it refuses, naming the
file and the two ways on (``--overwrite``, or an output folder under ``runs/``, which git ignores).
``results/cpu/`` is ignored by git too, so the CPU defaults write there freely.
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from pathlib import Path

from warpfall import paths

PROTECTED = (paths.RESULTS, paths.POLICIES)
SCRATCH = (paths.RESULTS / "cpu",)  # in .gitignore


class CommittedFileError(ValueError):
    """An output would replace a committed file without ``--overwrite``; the message says how on."""


def is_committed(path: str | os.PathLike[str]) -> bool:
    """Whether ``path`` is an existing file of the checkout's results or policies (not scratch)."""
    p = Path(path).resolve()
    return (
        p.is_file()
        and any(p.is_relative_to(root) for root in PROTECTED)
        and not any(p.is_relative_to(s) for s in SCRATCH)
    )


def refuse_to_replace(
    targets: Iterable[str | os.PathLike[str]],
    overwrite: bool,
    elsewhere: str = "write them under runs/ with --out runs/<name> (ignored by git)",
) -> None:
    """Raise :class:`CommittedFileError` if any of ``targets`` is committed and not ``overwrite``;
    ``elsewhere`` says how to write the outputs somewhere else instead."""
    if overwrite:
        return
    found = sorted({Path(t) for t in targets if is_committed(t)})
    if not found:
        return
    more = f" and {len(found) - 1} more committed file(s)" if len(found) > 1 else ""
    raise CommittedFileError(
        f"this would replace the committed {_shown(found[0])}{more}; pass --overwrite to replace "
        f"them on purpose, or {elsewhere}"
    )


def _shown(path: Path) -> str:
    p = path.resolve()
    return str(p.relative_to(paths.ROOT)) if p.is_relative_to(paths.ROOT) else str(path)
