"""Fall videos and USD animations of evaluation episodes, rendered headless on the CPU.

    python -m warpfall.media.video --pose 312 --episode 0 --seed 0 --gif   # into runs/videos/
    python -m warpfall.media.video --examples --overwrite   # remake the committed results/videos/

One (pose, episode, seed) of the evaluation is recorded twice at physics rate (200 Hz,
:mod:`warpfall.media.recording`): free fall and the chosen method, with the same perturbation (paired
key). Each recording is rendered with MuJoCo's offscreen renderer (``mujoco.Renderer``) on the
single-world MuJoCo model that Newton's :class:`~newton.solvers.SolverMuJoCo` exports for the
robot, posed from the recorded joint coordinates (``mj_kinematics``); the two views stand side by
side above the contact-force trace (``max_b |cf_bz|`` over the damage bodies, the curve whose
maximum is Mcf) with the impact body named and a time cursor (matplotlib, Agg). Frames are encoded
with imageio-ffmpeg (H.264 MP4) and, optionally, Pillow (GIF). Each recording is also written as a
time-sampled USD stage (``/fall/<body>`` Xforms with the collision shapes) that opens in usdview.

Rendering: :mod:`warpfall.media.render` (headless GL: ``apt-get install libosmesa6``, or Mesa's
EGL); USD: :mod:`warpfall.media.usd_anim`.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from warpfall import paper, paths
from warpfall.committed import refuse_to_replace
from warpfall.media.recording import RESULTS, Recording, record_episode, table_episodes
from warpfall.media.render import GLUnavailableError, VideoConfig, use_headless_gl, write_video
from warpfall.media.usd_anim import export_usd

VIDEOS = RESULTS / "videos"
MULTI = paper.METHODS[0].name  # Multi-policy with clustering


def record_pair(
    pose: int,
    episode: int,
    seed: int,
    method: str,
    device: str,
    episodes: int | None = None,
    max_time: float | None = None,
    against: str | None = None,
    against_clustering: Path | None = None,
) -> list[Recording]:
    """Free fall and ``method`` on the same (pose, episode, seed): the paired perturbation; with
    ``against`` (another policy, routed by ``against_clustering`` where given) shown between them,
    labelled by its path, e.g. the legacy policies beside today's."""
    recs = [record_episode(pose, episode, seed, None, device, episodes, max_time)]
    if against is not None:
        recs.append(
            record_episode(pose, episode, seed, against, device, episodes, max_time, against_clustering)
        )
    recs.append(record_episode(pose, episode, seed, method, device, episodes, max_time))
    if against is not None:  # two policies of one kind: each titled by its path
        for rec, path in zip(recs[1:], (against, method), strict=True):
            rec.meta["method_name"] = str(path).removeprefix("policies/")
    return recs


def make_video(
    recs: list[Recording],
    out: Path,
    stem: str,
    cfg: VideoConfig,
    gif: bool,
    usd_rate: float | None = 50.0,
    usd_ext: str = "usdc",
    frames_dir: Path | None = None,
) -> dict:
    titles = [r.label for r in recs]
    res = write_video(
        recs, titles, out / f"{stem}.mp4", cfg, out / f"{stem}.gif" if gif else None, frames_dir
    )
    res["usd"] = []
    several = sum(r.meta.get("method") is not None for r in recs) > 1
    n = 0
    for r in recs:
        if r.meta.get("method") is None:
            tag = "free_fall"
        else:  # several policies: each by its place, left to right
            n += 1
            tag = f"policy{n}" if several else "policy"
        res["usd"].append(export_usd(r, out / f"{stem}_{tag}.{usd_ext}", rate=usd_rate))
    return res


def choose_examples(csv_path: Path = RESULTS / "table_iv_per_pose.csv", method: str = MULTI) -> list[dict]:
    """A clear success (largest ΔM), a typical pose (median ΔM) and a failure (most negative ΔM)."""
    import csv

    with open(csv_path, newline="") as f:
        rows = list(csv.DictReader(f))
    col = f"delta[{method}]"
    if not rows or col not in rows[0]:
        raise ValueError(f"{csv_path} has no column {col!r}")
    rows = [r for r in rows if np.isfinite(float(r[col]))]
    rows.sort(key=lambda r: float(r[col]))
    picks = [("success", rows[-1]), ("typical", rows[(len(rows) - 1) // 2]), ("failure", rows[0])]
    return [
        {
            "kind": k,
            "pose": int(r["pose_id"]),
            "delta": float(r[col]),
            "mcf_free": float(r["mcf_free_fall"]),
            "mcf_method": float(r[f"mcf[{method}]"]),
        }
        for k, r in picks
    ]


def folder_links(out: Path) -> list[str]:
    """Markdown lines linking each subfolder of ``out`` that has a README (other comparisons made
    beside the examples, e.g. ``catch/``), titled by its README's heading; ``[]`` when none."""
    links = []
    for readme in sorted(out.glob("*/README.md")):
        first = readme.read_text().splitlines()[:1]
        title = first[0].lstrip("# ").strip() if first and first[0].startswith("#") else readme.parent.name
        links.append(f"- [`{readme.parent.name}/`]({readme.parent.name}/README.md): {title}")
    return ["", "Beside these:", "", *links] if links else []


def write_examples(out: Path, device: str, cfg: VideoConfig, frames_dir: Path | None) -> list[dict]:
    import json

    examples = choose_examples()
    lines = [
        "# Fall videos: the multi-policy set against free fall",
        "",
        "Made by `python -m warpfall.media.video --examples` (episode 0, seed 0, the evaluation's "
        "random "
        f"key with {table_episodes()} episodes per pose; recorded on the {device.upper()}). Left: free "
        "fall, right: the multi-policy set (`policies/multi`), with the same perturbation; below: "
        "max_b |cf_z| over the damage bodies (all but the ball), whose peak is Mcf. Bodies in ground "
        f"contact turn red. Video slowed x{cfg.slow:g}. ΔM is the committed Table IV value "
        "(`results/table_iv_per_pose.csv`, mean over its episodes, CUDA); the Mcf columns are this "
        "recorded episode. The `.usdc` files are the same falls at 50 Hz for usdview.",
        "",
        "| example | pose | ΔM (table) | Mcf free fall [N] (impact body) "
        "| Mcf multi-policy [N] (impact body) | files |",
        "|---|---:|---:|---|---|---|",
    ]
    done = []
    for ex in examples:
        recs = record_pair(ex["pose"], 0, 0, "policies/multi", device)
        stem = f"{ex['kind']}_pose{ex['pose']}"
        res = make_video(recs, out, stem, cfg, gif=True, frames_dir=frames_dir)
        f, p = recs
        files = ", ".join(f"[{Path(x).name}]({Path(x).name})" for x in [res["mp4"], res["gif"], *res["usd"]])
        lines.append(
            f"| {ex['kind']} | {ex['pose']} | {100 * ex['delta']:+.1f} % | {f.stats['mcf']:.0f} "
            f"({f.impact_body_name()}) | {p.stats['mcf']:.0f} ({p.impact_body_name()}) | {files} |"
        )
        done.append(
            {
                **ex,
                "free_fall": f.stats,
                "policy": p.stats,
                "files": [Path(x).name for x in [res["mp4"], res["gif"], *res["usd"]]],
            }
        )
        print(
            f"{stem}: ΔM {100 * ex['delta']:+.1f} %, free {f.stats['mcf']:.0f} N ({f.impact_body_name()}), "
            f"multi {p.stats['mcf']:.0f} N ({p.impact_body_name()}), {res['frames']} frames"
        )
    lines += folder_links(out)
    (out / "README.md").write_text("\n".join(lines) + "\n")
    (out / "examples.json").write_text(json.dumps(done, indent=1, default=str) + "\n")
    return done


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--pose", type=int, help="grid pose id (0..624)")
    ap.add_argument("--episode", type=int, default=0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument(
        "--method",
        default="policies/multi",
        help="policy file or multi-policy folder shown beside free fall (default policies/multi)",
    )
    ap.add_argument(
        "--against",
        default=None,
        help="another policy file or multi-policy folder, shown between free fall and --method "
        "(e.g. policies/study_s025_legacy/multi beside policies/multi)",
    )
    ap.add_argument(
        "--against-clustering",
        type=Path,
        default=None,
        help="the clustering that routes --against (default results/clusters.json; the legacy set's: "
        "results/study_s025_legacy/clusters.json)",
    )
    ap.add_argument(
        "--episodes",
        type=int,
        default=None,
        help="episodes per pose of the evaluation, which fixes the random key "
        "(default: results/table_iv.meta.json's)",
    )
    ap.add_argument(
        "--out",
        type=Path,
        default=None,
        help="folder (default runs/videos; with --examples results/videos, the committed ones)",
    )
    ap.add_argument("--overwrite", action="store_true", help="replace committed videos in --out")
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--gif", action="store_true", help="also write a small GIF")
    ap.add_argument("--slow", type=float, default=2.0, help="playback slow-down (1: real time)")
    ap.add_argument("--fps", type=float, default=25.0)
    ap.add_argument(
        "--usd-rate", type=float, default=50.0, help="USD samples per second (200: every substep)"
    )
    ap.add_argument("--usda", action="store_true", help="write text .usda instead of binary .usdc")
    ap.add_argument("--max-time", type=float, default=None, help="stop the recording after this many seconds")
    ap.add_argument("--frames", type=Path, default=None, help="save first/impact/last frames as PNG here")
    ap.add_argument(
        "--examples",
        action="store_true",
        help="the committed examples: success, typical, failure of the multi-policy set",
    )
    return ap.parse_args(argv)


def check_values(args: argparse.Namespace) -> None:
    """A ValueError for a pose, episode or rate that cannot be recorded, before the simulator loads."""
    from warpfall.sim.scenarios import pose_grid

    n = pose_grid().num_poses
    if args.pose is not None and not 0 <= args.pose < n:
        raise ValueError(f"pose id must be in [0, {n - 1}], got {args.pose}")
    if args.episodes is not None and args.episodes <= 0:
        raise ValueError(f"--episodes must be a positive integer, got {args.episodes}")
    episodes = table_episodes() if args.episodes is None else args.episodes
    if not 0 <= args.episode < episodes:
        raise ValueError(f"episode must be in [0, {episodes - 1}] (episodes per pose: {episodes})")
    defaults = vars(parse_args([]))
    for name in ("fps", "slow", "usd_rate", "max_time"):
        value = getattr(args, name)
        if value is not None and not (np.isfinite(value) and value > 0):
            usual = "none: the whole episode" if defaults[name] is None else defaults[name]
            flag = "--" + name.replace("_", "-")
            raise ValueError(f"{flag} must be a positive number, got {value} (default {usual})")


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    try:
        check_values(args)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    use_headless_gl()  # before anything imports MuJoCo
    cfg = VideoConfig(fps=args.fps, slow=args.slow)
    try:
        if args.out is None:
            args.out = VIDEOS if args.examples else paths.RUNS / "videos"
        mine = "" if args.examples else f"pose{args.pose}_ep{args.episode}_seed{args.seed}_"
        if args.out.is_dir():  # the README beside the committed examples is not written here
            outputs = [p for p in args.out.iterdir() if p.name != "README.md" and p.name.startswith(mine)]
            refuse_to_replace(outputs, args.overwrite)
        if args.examples:
            write_examples(args.out, args.device, cfg, args.frames)
            return 0
        if args.pose is None:
            raise ValueError("give --pose (or --examples)")
        recs = record_pair(
            args.pose,
            args.episode,
            args.seed,
            args.method,
            args.device,
            args.episodes,
            args.max_time,
            args.against,
            args.against_clustering,
        )
        stem = f"pose{args.pose}_ep{args.episode}_seed{args.seed}_{Path(args.method).stem}"
        if args.against is not None:
            stem += f"_vs_{Path(args.against).parent.name}_{Path(args.against).stem}"
        res = make_video(
            recs, args.out, stem, cfg, args.gif, args.usd_rate, "usda" if args.usda else "usdc", args.frames
        )
        for r in recs:
            print(
                f"{r.label}: Mcf {r.stats['mcf']:.0f} N on {r.impact_body_name()} at "
                f"{r.stats['impact_time']:.3f} s, episode {r.stats['length']:.2f} s"
            )
        print(
            f"wrote {res['mp4']} ({res['frames']} frames, {res['size'][0]}x{res['size'][1]})"
            + (f", {res['gif']}" if res["gif"] else "")
            + ", "
            + ", ".join(str(u) for u in res["usd"])
        )
        return 0
    except (ValueError, FileNotFoundError, GLUnavailableError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
