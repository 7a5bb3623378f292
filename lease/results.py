"""Put the tables a device call returned (``$OUT/results.tgz``: ``runs/results/...``, gpu_train.sh's
``evaluate_all``) into the repository's ``results/``, keeping what they replace.

    python -m lease.results install DIR/results.tgz                      # over results/
    python -m lease.results install DIR/results.tgz --archive study_s025_legacy
    python -m lease.results install DIR/results.tgz --into results/study_s025_legacy/remeasured

Each top-level entry of the archive's ``runs/results/`` (``table_iv.md``, ``motivating/j4``, ...)
goes to the same name under ``--into``. Where that name is taken, ``--archive NAME`` first moves the
committed entry to ``results/NAME/`` (the first version is the one kept there: an entry already
archived is dropped, not moved over it), and ``--overwrite`` replaces it; without either the
install is refused before anything changes, so that a committed table is never lost.
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tarfile
import tempfile
from pathlib import Path

from warpfall.study.report.legacy import LEGACY

PREFIX = "runs/results"


class InstallError(RuntimeError):
    """A refusal with the reason and the fix."""


def _extract(archive: Path, into: Path) -> Path:
    """``archive``'s ``runs/results/`` under ``into``; refuses members outside it."""
    with tarfile.open(archive) as tar:
        members = [m for m in tar.getmembers() if m.name.rstrip("/") != PREFIX]
        outside = [m.name for m in members if not m.name.startswith(PREFIX + "/")]
        if outside:
            raise InstallError(f"{archive}: {outside[:3]} are not under {PREFIX}/: no evaluation's tables")
        tar.extractall(into, members=members, filter="data")
    return into / PREFIX


def install(
    archive: Path, repo: Path, into: Path | None = None, keep_as: str | None = None, overwrite: bool = False
) -> list[str]:
    """Install ``archive``'s tables under ``repo/into`` (default ``results``); returns one line per
    entry: what went where."""
    results = repo / "results"
    into = repo / (into or Path("results"))
    if keep_as is not None and ("/" in keep_as or keep_as.startswith(".") or not keep_as):
        raise InstallError(f"--archive {keep_as!r}: a folder name under results/ (e.g. {LEGACY})")
    with tempfile.TemporaryDirectory() as tmp:
        new = _extract(archive, Path(tmp))
        entries = sorted(p.name for p in new.iterdir())
        if not entries:
            raise InstallError(f"{archive} holds no tables under {PREFIX}/")
        taken = [e for e in entries if (into / e).exists()]
        if taken and keep_as is None and not overwrite:
            raise InstallError(
                f"{into.relative_to(repo)} has {', '.join(taken)} already: pass --archive NAME to keep them "
                f"under results/NAME/, or --overwrite to replace them"
            )
        lines = []
        for e in entries:
            target = into / e
            if target.exists():
                kept = results / keep_as / e if keep_as is not None else None
                if kept is not None and not kept.exists():
                    kept.parent.mkdir(parents=True, exist_ok=True)
                    target.replace(kept)
                    lines.append(f"{target.relative_to(repo)} -> {kept.relative_to(repo)}")
                elif target.is_dir():
                    shutil.rmtree(target)
                else:
                    target.unlink()
            target.parent.mkdir(parents=True, exist_ok=True)
            shutil.move(str(new / e), target)
            lines.append(f"{PREFIX}/{e} -> {target.relative_to(repo)}")
    return lines


def main(argv: list[str] | None = None) -> int:
    raw = argparse.RawDescriptionHelpFormatter
    ap = argparse.ArgumentParser(prog="python -m lease.results", description=__doc__, formatter_class=raw)
    sub = ap.add_subparsers(dest="command", required=True)
    p = sub.add_parser("install", help="a call's results.tgz into results/")
    p.add_argument("archive", type=Path, help="the results.tgz a device call returned")
    p.add_argument("--into", type=Path, default=None, help="folder under the repository (default results)")
    p.add_argument("--archive", dest="keep_as", default=None, help="move replaced entries to results/NAME/")
    p.add_argument("--overwrite", action="store_true", help="replace entries without keeping them")
    p.add_argument("--repo", type=Path, default=Path("."))
    args = ap.parse_args(argv)
    if not args.archive.is_file():
        print(f"lease.results: {args.archive} is not a file: name a call's results.tgz", file=sys.stderr)
        return 2
    try:
        print("\n".join(install(args.archive, args.repo, args.into, args.keep_as, args.overwrite)))
    except InstallError as e:
        print(f"lease.results: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
