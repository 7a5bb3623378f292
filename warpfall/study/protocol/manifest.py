"""A multi-policy folder's ``manifest.json``: its cluster count and one member file per cluster.

Kept apart from :mod:`warpfall.study.protocol.methods` (which loads the members with torch), so that a
command line can refuse a wrong folder before torch loads.
"""

from __future__ import annotations

import json
import os
from pathlib import Path


def read_manifest(folder: str | os.PathLike[str]) -> tuple[dict, list[Path]]:
    """The multi-policy folder's ``manifest.json`` and its k member files (member ``c`` first for
    ``c = 0..k-1``); ``FileNotFoundError`` / ``ValueError`` name what is missing or wrong."""
    folder = Path(folder)
    if not folder.is_dir():
        raise FileNotFoundError(
            f"multi-policy folder {folder} not found (the committed one is policies/multi; "
            "`python train.py --all-clusters` writes one)"
        )
    path = folder / "manifest.json"
    if not path.is_file():
        raise FileNotFoundError(
            f"{path} not found: a multi-policy folder needs a manifest "
            "(written by `python train.py --all-clusters`)"
        )
    try:
        manifest = json.loads(path.read_text(encoding="utf-8"))
        k = manifest["k"]
        members = manifest["members"]
        if isinstance(k, bool) or not isinstance(k, int) or k < 1 or not isinstance(members, dict):
            raise TypeError("k must be a positive integer and members an object")
        files = [folder / members[str(c)] for c in range(k)]
    except (UnicodeDecodeError, json.JSONDecodeError, KeyError, TypeError) as exc:
        raise ValueError(
            f"{path} is not a multi-policy manifest ({type(exc).__name__}: {exc}); expected "
            '{"k": K, "members": {"0": "cluster_0.pt", ...}} with one file per cluster'
        ) from None
    missing = [str(f) for f in files if not f.is_file()]
    if missing:
        raise FileNotFoundError(f"{path} lists member files that do not exist: {missing}")
    return manifest, files
