"""``python -m warpfall.study.evaluation.deploy``: the multi-policy and its gate as one ONNX and one
TorchScript file. Parses and refuses before torch loads (:mod:`.graph` does the work)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from warpfall import paths
from warpfall.committed import refuse_to_replace
from warpfall.io import check_writable_dir
from warpfall.sim import robot
from warpfall.sim.scenarios import pose_grid
from warpfall.study.clustering.file import load_clustering
from warpfall.study.evaluation.deploy import STEM
from warpfall.study.protocol.manifest import read_manifest


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        description="Export the multi-policy and its cluster gate as one ONNX and one TorchScript file: "
        "(obs (N, 52), initial arm pose (N, 4) rad) -> actions (N, 14)."
    )
    ap.add_argument("--policies", type=Path, default=paths.POLICIES / "multi", help="multi-policy folder")
    ap.add_argument("--clustering", type=Path, default=paths.RESULTS / "clusters.json")
    ap.add_argument(
        "--out",
        type=Path,
        default=paths.POLICIES,
        help=f"folder for {STEM}.onnx and {STEM}.pt (default policies/: the committed files, replaced "
        "only with --overwrite)",
    )
    ap.add_argument("--overwrite", action="store_true", help="replace the committed files in --out")
    argv = sys.argv[1:] if argv is None else list(argv)
    args = ap.parse_args(argv)
    command = " ".join(["python -m warpfall.study.evaluation.deploy", *argv])
    try:  # the checks of export_deployed that need no torch, before it loads
        refuse_to_replace([args.out / f"{STEM}.onnx", args.out / f"{STEM}.pt"], args.overwrite)
        check_writable_dir(args.out, "--out")
        read_manifest(args.policies)
        load_clustering(args.clustering, expected_model_id=robot.model_id(), expected_grid=pose_grid())
    except (ValueError, FileNotFoundError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    from warpfall.ppo import CheckpointError
    from warpfall.study.evaluation.deploy.graph import export_deployed

    try:
        written = export_deployed(args.policies, args.clustering, args.out, command=command)
    except (ValueError, FileNotFoundError, CheckpointError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    for path in written:
        print(f"deploy: wrote {path} ({path.stat().st_size / 1e6:.1f} MB)", file=sys.stderr)
    return 0
