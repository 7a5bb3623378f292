"""Fit a device call into its 64 MiB: leave the committed artifacts a GPU stage does not read here.

Every device call carries the working tree (tracked files and the untracked ones git does not
ignore) plus its ``carry`` paths, 64 MiB in all (docs/BUDGET.md, "How a lease is spent"). The tree
is ~63 MB, most of it committed policies and results that only this machine's report reads, so a
call carrying a 45 MB bundle part, or the members' 47 MB store, must leave them behind.

``slim STAGE`` moves what ``STAGE`` does not read from ``policies/``, ``results/`` and
``checkpoints/`` into ``.device_stash/`` (git-ignored); it refuses while those folders have
uncommitted changes, so that every stashed file is also in ``HEAD``. ``restore`` moves them back;
a file written meanwhile at the same path (a policy or checkpoint ``budget unpack`` wrote) is
kept and the stashed copy, ``HEAD``'s, dropped. ``size`` prints what a call would carry. Every
stage leaves the stored runs' snapshots whose hashes their ``progress.json`` records: the device
lists them from those (lease/budget/snapshots.py), and the members' store fits a call without them.

    python -m lease.device_tree slim boot        # boot calls: a bundle part fills the call
    python -m lease.device_tree slim study       # study calls: the store, not the policies
    python -m lease.device_tree slim study-evaluate   # the store and the tables' policies (EVALUATE=<E>)
    python -m lease.device_tree slim study:regime:push          # an extra plan's call (PLAN=...):
    python -m lease.device_tree slim study-evaluate:seed:2      #   its clustering, store (and policies)
    python -m lease.device_tree slim study:student     # the student's: policies/multi, its teachers, too
    python -m lease.device_tree slim curves      # Table IV's policies and their snapshots
    python -m lease.device_tree slim evaluate:study_s025_legacy   # an archived set's tables
    python -m lease.device_tree slim robustness  # the robustness table's policies
    python -m lease.device_tree size .devpkg/p2 .kcache   # exit 1 over 64 MiB
    python -m lease.device_tree restore
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
from pathlib import Path

from warpfall import paper
from warpfall.study.report.legacy import LEGACY

STASH = ".device_stash"
CALL_LIMIT = 64 * 2**20  # bytes a device call carries: working tree + carry
MOVABLE = ("policies", "results", "checkpoints")
# What Tables IV and III and §IV-D read of a policy folder (`evaluate.py --policies`, gpu_train.sh's
# evaluate_all): the paper's methods, the Table III members and §IV-D's two policies.
TABLE_POLICIES = (*(m.policy for m in paper.METHODS), "table_iii", "motivating")
TABLES = tuple(f"policies/{p}" for p in TABLE_POLICIES)
# What each stage reads of MOVABLE (path prefixes); everything else there stays here.
KEEP = {
    "boot": ("results/clusters.json",),
    "study": ("results/clusters.json", "checkpoints"),
    "evaluate": ("results/clusters.json", *TABLES),
    "study-evaluate": ("results/clusters.json", "checkpoints", *TABLES),  # EVALUATE=<E>
    # the robustness table's methods: Table IV's, §IV-D's four-joint policy and its randomised twin
    "robustness": (
        "results/clusters.json",
        *(f"policies/{m.policy}" for m in paper.METHODS),
        "policies/motivating/single_j4.pt",
        "policies/randomized/single_j4.pt",
    ),
    # the budget curves (warpfall.study.evaluation.curves): Table IV's policies and their snapshots
    "curves": (
        "results/clusters.json",
        *(f"policies/{m.policy}" for m in paper.METHODS),
        *(f"policies/snapshots/{m.policy.removesuffix('.pt')}" for m in paper.METHODS),
    ),
}
# What a stage leaves although KEEP names a folder above it: the study's calls no extra plan's
# store (lease/budget/plans.py).
EXTRA_STORES = ("checkpoints/regimes", "checkpoints/seeds", "checkpoints/student")
LEAVE = {
    "study": EXTRA_STORES,
    "study-evaluate": EXTRA_STORES,
}


def archive_stage(stage: str) -> tuple[tuple[str, ...], tuple[str, ...]] | None:
    """``(keep, leave)`` of ``evaluate:<NAME>``: the tables of an archived policy set
    (``EVAL_POLICIES=policies/NAME EVAL_CLUSTERING=results/NAME/clusters.json``, e.g. the legacy
    study's ``study_s025_legacy``): its table policies and the clustering its members trained on;
    None for another stage name."""
    base, _, name = stage.partition(":")
    if base != "evaluate" or not name:
        return None
    if "/" in name or name.startswith("."):
        raise TreeError(f"slim {stage}: {name!r} is not a folder under policies/ (e.g. {LEGACY})")
    clusterings = ("results/clusters.json", f"results/{name}/clusters.json")
    return (*clusterings, *(f"policies/{name}/{p}" for p in TABLE_POLICIES)), ()


def plan_stage(stage: str) -> tuple[tuple[str, ...], tuple[str, ...]] | None:
    """``(keep, leave)`` of ``study:<plan>`` or ``study-evaluate:<plan>``, the call of an extra plan
    (PLAN=<plan>): its clustering, ``checkpoints/finished.json``, its own store folder and what else
    it reads (``Plan.reads``: the student's teachers ``policies/multi``), and for
    ``study-evaluate`` its policies, without snapshots; None for another stage name."""
    base, _, name = stage.partition(":")
    if base not in ("study", "study-evaluate") or not name:
        return None
    from lease.budget.plan import BudgetError
    from lease.budget.plans import parse_plan

    try:
        plan = parse_plan(name)
    except BudgetError as exc:
        raise TreeError(f"slim {stage}: {exc}") from None
    if plan.is_study:
        return KEEP[base], LEAVE[base]
    keep = (plan.clustering, "checkpoints/finished.json", f"checkpoints/{plan.prefix}", *plan.reads)
    if base == "study-evaluate":
        keep += (f"policies/{plan.prefix}",)
    return keep, ("policies/snapshots",)


class TreeError(RuntimeError):
    """A refusal with the reason and the fix."""


def _git(repo: Path, *args: str) -> str:
    return subprocess.run(["git", "-C", str(repo), *args], check=True, capture_output=True, text=True).stdout


def carried_files(repo: Path) -> list[str]:
    """The working tree a call carries: tracked and untracked, not ignored, files that exist."""
    names = _git(repo, "ls-files", "-co", "--exclude-standard", "-z").split("\0")
    return sorted(n for n in names if n and (repo / n).is_file())


def _kept(name: str, keep: tuple[str, ...]) -> bool:
    return any(name == k or name.startswith(k.rstrip("/") + "/") for k in keep)


def _size(path: Path) -> int:
    if path.is_file():
        return path.stat().st_size
    return sum(p.stat().st_size for p in path.rglob("*") if p.is_file())


def call_size(repo: Path, carry: list[str]) -> int:
    """Bytes of the working tree plus the ``carry`` paths (files or folders) under ``repo``."""
    missing = [c for c in carry if not (repo / c).exists()]
    if missing:
        raise TreeError(f"carry path(s) {missing} not found under {repo}: name existing paths")
    return sum((repo / n).stat().st_size for n in carried_files(repo)) + sum(_size(repo / c) for c in carry)


def left_behind(repo: Path, stage: str) -> list[str]:
    """The carried files of MOVABLE that ``stage`` does not read: what :func:`slim` moves."""
    keep_leave = plan_stage(stage) or archive_stage(stage) or (KEEP.get(stage), LEAVE.get(stage, ()))
    if keep_leave[0] is None:
        raise TreeError(
            f"stage {stage!r} unknown: one of {sorted(KEEP)}, study:<plan>, study-evaluate:<plan>, "
            "evaluate:<archived policy folder>"
        )
    keep, leave = keep_leave
    here = snapshots_left_here(repo)
    return [
        n
        for n in carried_files(repo)
        if n.split("/", 1)[0] in MOVABLE and (n in here or not (_kept(n, keep) and not _kept(n, leave)))
    ]


def snapshots_left_here(repo: Path) -> set[str]:
    """The stored runs' packed snapshots that no call carries: the device needs only their hashes,
    which the run's ``progress.json`` records (:func:`lease.budget.snapshots.left_here`)."""
    from lease.budget.snapshots import left_here
    from lease.budget.store import STORE, stored_runs

    folders = stored_runs(repo / STORE).values()
    return {p.relative_to(repo).as_posix() for folder in folders for p in left_here(folder)}


def slim(repo: Path, stage: str) -> list[str]:
    """Move the files of MOVABLE that ``stage`` does not read into ``STASH``; returns them."""
    left_behind(repo, stage)  # an unknown stage is refused first
    stash = repo / STASH
    if holds_stashed_files(repo):
        raise TreeError(f"{stash} holds files already: run `restore` first")
    dirty = _git(repo, "status", "--porcelain", "--", *MOVABLE).strip()
    if dirty:
        raise TreeError(
            f"uncommitted changes under {', '.join(MOVABLE)}:\n{dirty}\n"
            "commit them first, so that every stashed file is also in HEAD"
        )
    moved = left_behind(repo, stage)
    for n in moved:
        (stash / n).parent.mkdir(parents=True, exist_ok=True)
        (repo / n).replace(stash / n)
    _remove_empty_folders([repo / root for root in MOVABLE if (repo / root).is_dir()])
    return moved


def _remove_empty_folders(roots: list[Path]) -> None:
    """Remove the folders under ``roots`` that the move left empty (git tracks no folders)."""
    for root in roots:
        folders = [root, *(d for d in root.rglob("*") if d.is_dir())]
        for d in sorted(folders, key=lambda d: -len(d.parts)):  # deepest first
            if not any(d.iterdir()):
                d.rmdir()


def holds_stashed_files(repo: Path) -> bool:
    """Whether ``slim`` has moved files into ``STASH`` that ``restore`` has not brought back."""
    stash = Path(repo) / STASH
    return stash.is_dir() and any(p.is_file() for p in stash.rglob("*"))


def restore(repo: Path) -> tuple[list[str], list[str]]:
    """Move ``STASH``'s files back; ``(restored, superseded)``: a superseded file was written at
    its path meanwhile and is kept, its stashed copy (``HEAD``'s) dropped."""
    stash = repo / STASH
    restored, superseded = [], []
    if not stash.is_dir():
        return restored, superseded
    for f in sorted(p for p in stash.rglob("*") if p.is_file()):
        name = f.relative_to(stash).as_posix()
        target = repo / name
        if target.exists():
            superseded.append(name)
            f.unlink()
            continue
        target.parent.mkdir(parents=True, exist_ok=True)
        f.replace(target)
        restored.append(name)
    shutil.rmtree(stash)
    return restored, superseded


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repo", type=Path, default=Path("."))
    sub = ap.add_subparsers(dest="command", required=True)
    p = sub.add_parser("slim", help="move what STAGE does not read into .device_stash/")
    p.add_argument("stage", help=f"one of {sorted(KEEP)}")
    sub.add_parser("restore", help="move .device_stash/ back, keeping files written meanwhile")
    p = sub.add_parser("size", help="bytes a call carries: the working tree plus CARRY")
    p.add_argument("carry", nargs="*", help="paths the call names in carry")
    args = ap.parse_args(argv)
    repo = Path(_git(args.repo, "rev-parse", "--show-toplevel").strip())
    try:
        if args.command == "slim":
            moved = slim(repo, args.stage)
            mb = sum((repo / STASH / n).stat().st_size for n in moved) / 1e6
            print(f"slim {args.stage}: {len(moved)} files ({mb:.1f} MB) moved into {STASH}/")
        elif args.command == "restore":
            restored, superseded = restore(repo)
            print(f"restore: {len(restored)} files back")
            for n in superseded:
                print(f"  kept the tree's {n} (written since slim); HEAD holds the stashed copy")
        n = call_size(repo, getattr(args, "carry", []))
        over = n > CALL_LIMIT
        verdict = ": too much, `slim` a stage first" if over else ""
        print(f"a call carries {n / 2**20:.1f} MiB of {CALL_LIMIT / 2**20:.0f} MiB{verdict}")
        return 1 if over and args.command == "size" else 0
    except TreeError as e:
        print(f"device_tree: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
