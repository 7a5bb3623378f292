"""``python -m lease.budget``: see the package docstring and docs/BUDGET.md."""

from __future__ import annotations

import argparse
import shlex
import sys
from pathlib import Path

from lease.budget.plan import (
    BASELINES,
    BudgetError,
    baselines_apart,
    check_fraction,
    clustering_sizes,
    processes,
    train_command,
    units,
    with_train_flags,
)
from lease.budget.plans import STUDY, accepted_plans, evaluate_command, parse_plan, table_iv_files
from lease.budget.store import STORE, device_progress, read_manifest, restore, save, unpack
from warpfall import paper


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="python -m lease.budget",
        description=__import__("lease.budget", fromlist=["_"]).__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    sub = ap.add_subparsers(dest="command", required=True)

    def plan(p: argparse.ArgumentParser, default: str | None = STUDY) -> None:
        p.add_argument(
            "--plan",
            default=default,
            metavar="NAME",
            help=f"which plan (lease/budget/plans.py): {accepted_plans()}; default "
            + (default or "the one study.json names"),
        )

    def common(p: argparse.ArgumentParser) -> None:
        p.add_argument(
            "--fraction", type=float, default=1.0, help="of every budget alike, 0.25..1 (default 1)"
        )
        p.add_argument(
            "--clustering",
            type=Path,
            default=None,
            help="default the plan's: results/clusters.json, results/regimes/NAME/clusters.json",
        )
        plan(p)

    p = sub.add_parser("status", help="done / iterations reached / next per run, and the GPU time left")
    common(p)
    p.add_argument("--store", type=Path, default=Path(STORE))
    p.add_argument("--policies", type=Path, default=Path("policies"))
    p.add_argument("--bench", type=Path, default=Path("results/bench.json"))
    p.add_argument("--commit", default="COMMIT", help="the commit to name in the next call's command")
    p.add_argument("--kcache", type=Path, default=Path(".kcache"), help="the kernel cache to carry")
    p.add_argument("--results", type=Path, default=Path("results"), help="where the evaluation's tables are")
    p = sub.add_parser("restore", help="the store's runs into runs/ (device, start of a call)")
    p.add_argument("--store", type=Path, default=Path(STORE))
    p.add_argument("--runs", type=Path, default=Path("runs"))
    plan(p)
    p = sub.add_parser(
        "commands", help="one line per train.py process left (a unit, or a baseline alone): NAME, command"
    )
    common(p)
    p.add_argument("--runs", type=Path, default=Path("runs"))
    p.add_argument(
        "--train-flags",
        default="",
        metavar="FLAGS",
        help="added to every command (gpu_train.sh's TRAIN_FLAGS, e.g. --train-flags=--graph-update); "
        "a DAgger student's leaves out --graph-update, which it refuses (it has no PPO update)",
    )
    p = sub.add_parser("save", help="the store of the unfinished runs and the finished runs into --out")
    common(p)
    p.add_argument("--runs", type=Path, default=Path("runs"))
    p.add_argument("--out", type=Path, required=True)
    p = sub.add_parser(
        "unpack", help="what `save` wrote into this repository (checkpoints/, policies/, results/)"
    )
    p.add_argument("files", type=Path, help="the folder with study.json, store_<i>.tar and done.tgz")
    p.add_argument("--repo", type=Path, default=Path("."))
    p.add_argument("--clustering", type=Path, default=Path("results/clusters.json"))
    plan(p, None)
    p.add_argument(
        "--archive",
        metavar="NAME",
        help="keep each policy and training run that this replaces in policies/NAME/ and "
        "results/NAME/training_runs/ (a study that retrains committed runs)",
    )
    p = sub.add_parser(
        "interim",
        help="policy files of the stored runs under RUNS (multi: the members, with their manifest) at "
        "their checkpoint or a snapshot, to evaluate an unfinished study",
    )
    p.add_argument("runs", help="a folder of the store, e.g. multi")
    p.add_argument("--at", default="checkpoint", help="checkpoint (default) or a snapshot's iteration")
    p.add_argument("--out", type=Path, required=True, help="an empty or new folder, e.g. runs/interim/multi")
    p.add_argument("--store", type=Path, default=Path(STORE))
    p = sub.add_parser(
        "clusters", help="the highest-force cluster of each named size, one line (the Table III members)"
    )
    p.add_argument("sizes", nargs="+", help="cluster-size names, e.g. large small medium")
    p.add_argument("--clustering", type=Path, default=Path("results/clusters.json"))
    sub.add_parser("methods", help="NAME=policies/PATH of each Table IV method, one per line")
    p = sub.add_parser("prefix", help="the prefix of the plan's run names (empty for the study)")
    plan(p)
    p = sub.add_parser("table-iv", help="the evaluate.py command of an extra plan's Table IV, one line")
    plan(p)
    p.add_argument("--episodes", type=int, default=paper.EPISODES_PER_POSE)
    p.add_argument("--policies", default="policies", help="the folder with the plan's policy files")
    p.add_argument("--out", default=None, help="default results/<prefix>, a regime results/regimes/NAME")
    p.add_argument(
        "--files",
        action="store_true",
        help="instead: the files under --policies it needs, one per line (a multi-policy: its manifest)",
    )
    return ap


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        if args.command == "restore":
            named = parse_plan(args.plan)
            lines = restore(args.store, args.runs, named)
            print("\n".join(lines) or f"restore: {args.store} holds no run of plan {named.name}")
            return 0
        if args.command == "unpack":
            wrote = parse_plan(read_manifest(args.files).get("plan", STUDY))
            if args.plan is not None and parse_plan(args.plan) != wrote:
                raise BudgetError(
                    f"--plan {args.plan}: {args.files}/study.json is of plan {wrote.name}; "
                    f"drop --plan or pass --plan {wrote.name}"
                )
            medium = clustering_sizes(args.clustering)[2]["medium"] if wrote.is_study else None
            print("\n".join(unpack(args.files, args.repo, medium_cluster=medium, archive=args.archive)))
            return 0
        if args.command == "interim":
            from lease.budget.interim import export_interim, parse_at

            print("\n".join(export_interim(args.store, args.runs, args.out, parse_at(args.at))))
            return 0
        if args.command == "clusters":
            _, _, highest = clustering_sizes(args.clustering)
            unknown = [s for s in args.sizes if s not in highest]
            if unknown:
                raise BudgetError(f"{args.clustering}: no chosen size {unknown} (found {sorted(highest)})")
            print(*(highest[s] for s in args.sizes))
            return 0
        if args.command == "methods":
            print("\n".join(f"{m.name}=policies/{m.policy}" for m in paper.METHODS))
            return 0
        if args.command == "prefix":
            print(parse_plan(args.plan).prefix)
            return 0
        if args.command == "table-iv":
            named = parse_plan(args.plan)
            if args.files:
                print("\n".join(table_iv_files(named)))
                return 0
            print(evaluate_command(named, args.episodes, args.policies, args.out))
            return 0
        fraction = check_fraction(args.fraction)
        named = parse_plan(args.plan)
        plan = named.runs(fraction, args.clustering)
        if args.command == "status":
            from lease.budget.status import format_status

            text = format_status(
                plan,
                args.store,
                args.policies,
                args.bench,
                fraction,
                args.commit,
                args.kcache,
                args.results,
                named=named,
            )
            print(text, end="")
        elif args.command == "commands":
            progress = device_progress(plan, args.runs)
            for unit, runs in units(plan):
                why = baselines_apart(runs, [progress[r.name] for r in runs]) if unit == BASELINES else ""
                if why:
                    print(f"commands: the baselines one by one: {why}", file=sys.stderr)
            flags = shlex.split(args.train_flags)
            for name, runs, started in processes(plan, progress):
                if not name.startswith(named.prefix):  # an extra plan's members: its prefix too
                    name = named.prefix + name
                argv = with_train_flags(runs, train_command(runs, started), flags)
                print(name.replace("/", "_"), shlex.join(argv))
        elif args.command == "save":
            manifest = save(plan, args.runs, args.out, fraction, named)
            for name, info in manifest["runs"].items():
                print(f"{name}: {info['state']}, iteration {info['iteration']} of {info['iterations']}")
            print(f"save: {manifest['bytes'] / 2**20:.1f} MiB in {args.out}")
    except BudgetError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
