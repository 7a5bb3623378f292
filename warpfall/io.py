"""Atomic file writing.

Result files (CSV tables, JSON clusterings, PNG figures) are written to a temporary file in the
destination directory and then moved over the destination with :func:`os.replace`, so a reader
never sees a half-written file and an interrupted run leaves the previous version intact.
"""

from __future__ import annotations

import hashlib
import io
import os
import tempfile
from pathlib import Path
from typing import Any

__all__ = ["atomic_save_figure", "atomic_write_bytes", "atomic_write_text"]

_FILE_MODE = 0o644


def atomic_write_bytes(path: str | os.PathLike[str], data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically and return the path.

    Missing parent directories are created. The temporary file lives in the same directory as
    ``path`` (so the final :func:`os.replace` never crosses file systems) and is removed if
    writing fails. The written file gets mode ``0o644``.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp_name = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as handle:
            handle.write(data)
            handle.flush()
            os.fsync(handle.fileno())
        os.chmod(tmp_name, _FILE_MODE)
        os.replace(tmp_name, path)
    except BaseException:
        Path(tmp_name).unlink(missing_ok=True)
        raise
    return path


def check_writable_dir(path: str | os.PathLike[str], flag: str) -> Path:
    """Create folder ``path`` if needed and prove that a file can be written in it, before any long
    work: a ``ValueError`` names ``flag``, the path and the reason otherwise."""
    path = Path(path)
    try:
        path.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(dir=path, prefix=".write-probe.", suffix=".tmp")
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        reason = exc.strerror or type(exc).__name__
        raise ValueError(
            f"{flag} {path}: cannot write there ({reason}); choose a folder you can write to"
        ) from None
    return path


def check_writable_file(path: str | os.PathLike[str], flag: str) -> Path:
    """Prove, without creating anything, that file ``path`` can be written later (its nearest
    existing folder is a writable folder and ``path`` is no folder): a ``ValueError`` names
    ``flag``, the path, the reason and the fix otherwise. For outputs written at the end of a run."""
    path = Path(path)
    if path.is_dir():
        raise ValueError(f"{flag} {path} is a folder; name a file in it, e.g. {path / 'policy_file.pt'}")
    existing = path.parent
    while not existing.exists() and existing != existing.parent:
        existing = existing.parent
    if not existing.is_dir():
        reason = f"{existing} is a file"
    elif not os.access(existing, os.W_OK | os.X_OK):
        reason = f"{existing} is not writable"
    else:
        return path
    raise ValueError(f"{flag} {path}: cannot write there ({reason}); choose a path you can write to")


def atomic_write_text(path: str | os.PathLike[str], text: str, encoding: str = "utf-8") -> Path:
    """Write ``text`` to ``path`` atomically (see :func:`atomic_write_bytes`) and return the path."""
    return atomic_write_bytes(path, text.encode(encoding))


def atomic_save_figure(figure: Any, path: str | os.PathLike[str], dpi: int) -> Path:
    """Render a matplotlib ``figure`` as PNG at ``dpi`` and write it to ``path`` atomically (see
    :func:`atomic_write_bytes`); return the path."""
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png", dpi=dpi)
    return atomic_write_bytes(path, buffer.getvalue())


def file_sha256(path: str | os.PathLike[str]) -> str:
    """Hex SHA-256 of a file's bytes: how result and provenance records name the files they cover."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()
