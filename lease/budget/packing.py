"""The packed file of the checkpoint store (``.bsz``): a file's bytes byte-shuffled in 4 planes (the
4 bytes of every float32 side by side, so that the exponents compress) and zlib-compressed, behind
a header with its length and SHA-256, so that unpacking gives the very bytes or refuses."""

from __future__ import annotations

import hashlib
import struct
import zlib

import numpy as np

from lease.budget.plan import BudgetError

MAGIC = b"WFBSZ1"
PACKED_SUFFIX = ".bsz"


def pack_bytes(data: bytes) -> bytes:
    """``data`` byte-shuffled in 4 planes and zlib-compressed, behind a header (length, SHA-256)."""
    padded = data + b"\0" * (-len(data) % 4)
    planes = np.frombuffer(padded, np.uint8).reshape(-1, 4).T.tobytes()
    header = MAGIC + struct.pack(">Q", len(data)) + hashlib.sha256(data).digest()
    return header + zlib.compress(planes, 6)


HEADER_BYTES = len(MAGIC) + 8 + 32  # magic, length, SHA-256


def _header(packed: bytes, name: str) -> tuple[int, bytes]:
    """``(length, sha256 digest)`` of a packed file's header; :class:`BudgetError` without one."""
    if len(packed) < HEADER_BYTES or not packed.startswith(MAGIC):
        raise BudgetError(f"{name}: not a packed checkpoint (no {MAGIC!r} header); re-save the store")
    (length,) = struct.unpack(">Q", packed[len(MAGIC) : len(MAGIC) + 8])
    return length, packed[len(MAGIC) + 8 : HEADER_BYTES]


def packed_sha256(packed: bytes, name: str = "packed checkpoint") -> str:
    """The SHA-256 (hex) of the bytes that ``packed`` holds, read from its header alone (the first
    :data:`HEADER_BYTES` are enough)."""
    return _header(packed, name)[1].hex()


def unpack_bytes(packed: bytes, name: str = "packed checkpoint") -> bytes:
    """The bytes :func:`pack_bytes` packed; :class:`BudgetError` if they are not exactly those."""
    length, digest = _header(packed, name)
    try:
        planes = np.frombuffer(zlib.decompress(packed[HEADER_BYTES:]), np.uint8)
    except zlib.error as exc:
        raise BudgetError(f"{name}: truncated or corrupt ({exc}); take it again from git") from None
    data = planes.reshape(4, -1).T.tobytes()[:length]
    if hashlib.sha256(data).digest() != digest:
        raise BudgetError(f"{name}: SHA-256 differs from the stored one; take it again from git")
    return data
