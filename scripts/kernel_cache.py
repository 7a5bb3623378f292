"""Carry Warp's compiled kernels from one GPU lease to the next (docs/SPEED.md, "Kernel cache").

A fresh device machine compiles every Warp, Newton and MuJoCo Warp module on first use, about
three minutes of each lease. Warp loads a module without compiling when its cache directory holds
the module's binary and ``.meta`` file, so this script packs those two files of every module
(``pack``: gzip'd tar parts of at most ``--part-mb`` MiB, for ``$OUT``'s 16 MiB per file) and
puts them back on the next machine (``unpack``, from a carried folder) before anything compiles.
The cache is keyed by Warp itself (version directory, module hash, GPU architecture in the file
name), so a stale or foreign entry is never loaded: Warp compiles what does not match.

    python scripts/kernel_cache.py pack "$OUT" [--max-files N]    # on the device, after a stage
    python scripts/kernel_cache.py unpack .kcache                  # on the device, before one
"""

from __future__ import annotations

import argparse
import io
import sys
import tarfile
from pathlib import Path

from warpfall.io import atomic_write_bytes

PART_PREFIX = "kcache.tgz.part"
CUDA_BINARIES = (".cubin", ".ptx")


def cache_dir() -> Path:
    """Warp's kernel cache directory for this process (``WARP_CACHE_PATH`` or Warp's default)."""
    import warp as wp

    wp.init()
    return Path(wp.config.kernel_cache_dir)


def module_files(cache: Path, binaries: tuple[str, ...] = CUDA_BINARIES) -> list[Path]:
    """The binary and ``.meta`` files of every module in ``cache`` that has a binary ending in one
    of ``binaries``, relative to ``cache``, sorted (sources and objects of other kinds are left)."""
    out = []
    for module in sorted(p for p in cache.iterdir() if p.is_dir()):
        bins = sorted(f for f in module.iterdir() if f.is_file() and f.name.endswith(binaries))
        metas = sorted(module.glob("*.meta"))
        if bins and metas:
            out += [f.relative_to(cache) for f in (*bins, *metas)]
    return out


def pack(cache: Path, out: Path, part_mb: float, max_files: int, binaries=CUDA_BINARIES) -> list[Path]:
    """Write ``cache``'s module files as ``out/kcache.tgz.part<i>`` (each at most ``part_mb`` MiB);
    returns the parts, ``[]`` when there is nothing to pack.

    Raises:
        ValueError: more than ``max_files`` parts would be needed (nothing is written).
    """
    files = module_files(cache, binaries)
    if not files:
        return []
    buf = io.BytesIO()
    with tarfile.open(fileobj=buf, mode="w:gz", compresslevel=6) as tar:
        for rel in files:
            tar.add(cache / rel, arcname=rel.as_posix())
    data, size = buf.getvalue(), max(1, int(part_mb * 2**20))
    chunks = [data[i : i + size] for i in range(0, len(data), size)]
    if len(chunks) > max_files:
        raise ValueError(
            f"the kernel cache packs to {len(data) / 2**20:.1f} MiB, {len(chunks)} parts of "
            f"{part_mb} MiB, more than --max-files {max_files}: pass a larger --part-mb or "
            "--max-files, or pack in a call that returns fewer files"
        )
    return [atomic_write_bytes(out / f"{PART_PREFIX}{i}", chunk) for i, chunk in enumerate(chunks)]


def parts_in(folder: Path) -> list[Path]:
    """``folder``'s ``kcache.tgz.part<i>`` files in order (``[]`` when it has none)."""
    found = [p for p in folder.glob(f"{PART_PREFIX}*") if p.name[len(PART_PREFIX) :].isdigit()]
    return sorted(found, key=lambda p: int(p.name[len(PART_PREFIX) :]))


def unpack(folder: Path, cache: Path) -> int:
    """Put the modules packed in ``folder``'s parts into ``cache``; returns the number of files.

    Raises:
        FileNotFoundError: ``folder`` has no parts.
        ValueError: the parts are not one whole archive (a part missing or cut), or a member would
            land outside ``cache``.
    """
    parts = parts_in(folder)
    if not parts:
        raise FileNotFoundError(f"{folder} holds no {PART_PREFIX}<i> files (made by `pack`)")
    numbers = [int(p.name[len(PART_PREFIX) :]) for p in parts]
    if numbers != list(range(len(parts))):
        raise ValueError(f"{folder}: parts {numbers} are not 0..{len(parts) - 1}: carry every part")
    data = b"".join(p.read_bytes() for p in parts)
    try:
        with tarfile.open(fileobj=io.BytesIO(data), mode="r:gz") as tar:
            members = tar.getmembers()
            for m in members:
                target = (cache / m.name).resolve()
                if not m.isfile() or cache.resolve() not in target.parents:
                    raise ValueError(f"{folder}: member {m.name!r} is not a file inside the cache")
            cache.mkdir(parents=True, exist_ok=True)
            tar.extractall(cache, members=members, filter="data")
    except (tarfile.TarError, EOFError, OSError) as e:
        raise ValueError(f"{folder}: the parts are not a whole kernel-cache archive ({e})") from None
    return len(members)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="verb", required=True)
    p = sub.add_parser("pack", help="pack the CUDA kernel cache into OUT")
    p.add_argument("out", type=Path)
    p.add_argument("--part-mb", type=float, default=15.0, help="MiB per part (16 a file come back)")
    p.add_argument("--max-files", type=int, default=8, help="at most this many parts (8 files come back)")
    u = sub.add_parser("unpack", help="put a packed cache back (before any kernel compiles)")
    u.add_argument("folder", type=Path)
    for q in (p, u):
        q.add_argument("--cache", type=Path, default=None, help="the kernel cache (default: Warp's)")
    args = ap.parse_args(argv)
    if args.verb == "pack" and (args.part_mb <= 0 or args.max_files < 1):
        ap.error(f"--part-mb {args.part_mb} and --max-files {args.max_files} must be positive")
    cache = args.cache or cache_dir()
    try:
        if args.verb == "pack":
            parts = pack(cache, args.out, args.part_mb, args.max_files)
            total = sum(p.stat().st_size for p in parts)
            print(f"kernel cache: {len(parts)} parts, {total / 2**20:.1f} MiB from {cache} in {args.out}")
        else:
            n = unpack(args.folder, cache)
            print(f"kernel cache: {n} files from {args.folder} into {cache}")
    except (ValueError, FileNotFoundError) as e:
        print(f"kernel_cache.py: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
