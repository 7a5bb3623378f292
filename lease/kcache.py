"""The names of the kernel-cache parts (docs/SPEED.md, "Kernel cache"): one place for
``lease/kernel_cache.py``, which writes and reads them, and the study's ``status``, which says
whether a call has them to carry. No Warp import, so ``status`` stays fast."""

from __future__ import annotations

from pathlib import Path

PART_PREFIX = "kcache.tgz.part"


def parts_in(folder: Path) -> list[Path]:
    """``folder``'s ``kcache.tgz.part<i>`` files in order (``[]`` when it has none or is absent)."""
    found = [p for p in folder.glob(f"{PART_PREFIX}*") if p.name[len(PART_PREFIX) :].isdigit()]
    return sorted(found, key=lambda p: int(p.name[len(PART_PREFIX) :]))
