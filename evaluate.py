"""Evaluate trained policies against free fall with the paper's protocol (Tables III and IV).

    python evaluate.py --all-poses                  # Table IV: the policies committed under policies/
    python evaluate.py --all-poses --method mine=runs/single/model_5199.pt
    python evaluate.py --cluster-groups             # Table III: highest-force cluster, k = 4, 12, 52
    python evaluate.py --asymmetric [N]             # beyond the paper: N asymmetric poses (625)
    python evaluate.py --replot-heatmap results/table_iv_per_pose.csv   # redraw its heatmap, no simulation
    python evaluate.py --all-poses --regime coupled_ball --method ...   # Table IV in a regime

Every method runs the 625 grid poses x 20 episodes with deterministic actions and the free-fall
perturbations (paired seeds). On a machine without CUDA the default is small and says so: a
stratified sample of 125 poses that covers every value of each joint
(warpfall/study/evaluation/cpu_sample.py), 1 episode, written to ``results/cpu/`` (ignored by git),
and printed beside the committed GPU table on the same poses; Table III runs its groups' poses x 1
episode. On a GPU results go to ``runs/results/`` (``--out``; ``--out results --overwrite``
regenerates the committed tables, which are replaced only so): ``table_iv.{md,csv,json}``, its
joint-overload table ``table_iv_overload.*``, ``table_iv_per_pose.csv``,
``table_iv_delta_heatmap.png``, ``table_iv.meta.json`` (command, commit, device, hashes), and the
same for ``table_iii``. ``--asymmetric`` writes ``table_asym.{md,csv,json}``,
``table_asym_per_sample.csv`` and ``table_asym.meta.json`` (on the CPU: every 25th sample x 1
episode, into ``results/cpu/``). ``--replot-heatmap`` redraws ``<stem>_delta_heatmap.png`` from a
``<stem>_per_pose.csv`` (after a change to the figure) and updates the heatmap's hash in
``<stem>.meta.json``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from warpfall import paper, paths
from warpfall.study.evaluation.args import CPU_BATCH_WORLDS, GPU_BATCH_WORLDS, EvalArgs, check_values
from warpfall.study.regimes import REGIMES

RESULTS = paths.RESULTS
POLICIES = paths.POLICIES


def sample_count(text: str) -> int:
    """``--asymmetric N``: a positive integer, checked before anything is loaded."""
    try:
        n = int(text)
    except ValueError:
        n = 0
    if n < 1:
        raise argparse.ArgumentTypeError(
            "N must be a positive integer (the number of asymmetric samples, "
            f"default {paper.GRID_POSES}), got {text!r}"
        )
    return n


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    return build_parser().parse_args(argv)


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    what = ap.add_mutually_exclusive_group(required=True)
    what.add_argument(
        "--all-poses", action="store_true", help=f"Table IV: every method on all {paper.GRID_POSES} poses"
    )
    what.add_argument("--cluster-groups", action="store_true", help="Table III: highest-force clusters")
    what.add_argument(
        "--asymmetric",
        type=sample_count,
        nargs="?",
        const=paper.GRID_POSES,
        default=None,
        metavar="N",
        help=f"every method on N asymmetric poses (default {paper.GRID_POSES}; each arm at its own grid "
        "pose, docs/ASYMMETRIC.md); --poses then names sample ids",
    )
    what.add_argument(
        "--replot-heatmap",
        type=Path,
        nargs="+",
        metavar="PER_POSE_CSV",
        help="redraw the ΔM heatmap beside each <stem>_per_pose.csv from it (no simulation)",
    )
    ap.add_argument(
        "--method",
        action="append",
        default=[],
        metavar="NAME=PATH",
        help="evaluate this actor file / checkpoint / multi-policy folder instead of policies/",
    )
    ap.add_argument("--policies", type=Path, default=POLICIES, help="folder of committed policies")
    ap.add_argument(
        "--clustering",
        type=Path,
        default=None,
        help="clustering file: the multi-policy's gate, Table III's groups (default results/clusters.json; "
        "with --regime results/regimes/NAME/clusters.json)",
    )
    ap.add_argument(
        "--regime",
        metavar="NAME",
        default=None,
        help="evaluate in a regime of the clustering study (warpfall/study/regimes.py: "
        f"{', '.join(REGIMES)}) under its EnvConfig; default --clustering and --out under "
        "results/regimes/NAME/; a policy trained in another regime is refused",
    )
    ap.add_argument(
        "--episodes",
        type=int,
        default=None,
        help=f"episodes per pose ({paper.EPISODES_PER_POSE}; 1 on the CPU)",
    )
    ap.add_argument(
        "--poses",
        type=int,
        nargs="*",
        default=None,
        help="only these pose ids (Table IV; sample ids with --asymmetric)",
    )
    ap.add_argument("--device", default=None, help="cuda:N or cpu (default: cuda:0 if present)")
    ap.add_argument(
        "--seed",
        type=int,
        default=0,
        help="seed of the episodes' perturbations, shared by free fall and every method (default 0)",
    )
    ap.add_argument(
        "--batch-worlds",
        type=int,
        default=None,
        help=f"worlds per batch ({GPU_BATCH_WORLDS} GPU, {CPU_BATCH_WORLDS} CPU)",
    )
    ap.add_argument(
        "--out",
        type=Path,
        default=None,
        help="folder for the tables and figures (default runs/results/, results/cpu/ on the CPU; "
        "--out results --overwrite regenerates the committed tables)",
    )
    ap.add_argument("--json", type=Path, default=None, help="also write the table rows to this JSON file")
    ap.add_argument(
        "--overwrite",
        action="store_true",
        help="replace committed results (results/, outside results/cpu/): without it, an output "
        "that would replace one is refused before any simulation",
    )
    ap.add_argument("--no-progress", action="store_true", help="no progress bar (logs, batch jobs)")
    return ap


def main(argv: list[str] | None = None) -> int:
    args = EvalArgs.from_namespace(parse_args(argv))
    error = check_values(args)
    if error is not None:
        print(f"error: {error}", file=sys.stderr)
        return 2
    from warpfall.study.evaluation.cli import run  # after the checks: --help and bad values answer at once

    return run(args)


if __name__ == "__main__":
    sys.exit(main())
