"""What the arms can do at all: an open-loop oracle per pose, found by the cross-entropy method.

    python -m warpfall.study.evaluation.oracle               # GPU: §IV-D's 5 one-joint + 25 spread poses
    python -m warpfall.study.evaluation.oracle --device cpu  # CPU: 2 poses, 8 candidates, into results/cpu/
    python -m warpfall.study.evaluation.oracle --objective mcf_wrist   # the same, wrists kept <= 2x

For each grid pose it searches an open-loop arm plan: the 14 normalised joint speeds held for
``segment_steps`` control steps, ``segments`` times (default 8 x 2 steps = the first 1.28 s, which
hold every free-fall impact peak's approach; the arms then hold their targets). Each generation
samples ``candidates`` plans around the current mean, runs each on ``episodes`` paired perturbations
of the pose (every candidate of a pose meets the same falls) and refits mean and spread to the best
``elite`` fraction by the objective's score (:func:`plan_scores`). Candidate 0 is always the current
mean, which starts at zero speed, so the search never loses free fall. The best plan is then
measured on ``eval_episodes`` fresh perturbations against free fall: its ΔM bounds what a
closed-loop policy is shown to be able to reach in this model (a lower bound on the best: the oracle
is open loop and its search is finite).

Objectives (``--objective``): ``mcf`` minimises the mean Mcf; ``mcf_wrist`` minimises it among
plans that keep every wrist joint's peak |torque| at or below ``--wrist-limit`` (default 2) times
its rating in every search fall, to tell whether the model allows a catch that lowers Mcf without
overloading the wrists, and at what cost in ΔM. Either way the measurement also reports, per pose
and over all poses, the share of falls with a wrist over 2x its rating and the median wrist
peak/rating (:mod:`~warpfall.study.evaluation.overload`), for free fall and the oracle's plan.
Writes ``<out>/oracle.{md,json}`` and the plans ``<out>/oracle_plans.npz``. Torch and the
simulator load inside the functions that search, after the options are checked.
"""

from __future__ import annotations

import argparse
import io
import json
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from warpfall import paper, paths
from warpfall.committed import refuse_to_replace
from warpfall.io import atomic_write_bytes, atomic_write_text, check_writable_dir
from warpfall.provenance import provenance
from warpfall.sim.config import EnvConfig
from warpfall.sim.scenarios import pose_grid, scenario_pose_ids
from warpfall.sim.start_poses import start_poses
from warpfall.study.evaluation.overload import group_ratios, summarize_overload

if TYPE_CHECKING:
    import torch

    from warpfall.sim.env import FallEnv

RESULTS = paths.RESULTS
OBJECTIVES = ("mcf", "mcf_wrist")
BREACH = 1e9
"""Score offset [N] of a plan that breaks the wrist limit under ``mcf_wrist``: far above any mean Mcf
(free falls peak at a few kN), so every such plan ranks below every plan that keeps the limit."""
REPORTED_OVER = 2.0
"""The rating multiple whose exceedance share the measurement reports (as the overload table's)."""


@dataclass
class OracleConfig:
    """Search settings; the defaults are the GPU run's."""

    candidates: int = 128
    episodes: int = 4  # perturbations per candidate in the search
    generations: int = 10
    segments: int = 8
    segment_steps: int = 2  # control steps per segment (0.16 s)
    elite: float = 0.1
    init_std: float = 0.6
    min_std: float = 0.05
    smoothing: float = 0.8  # weight of the elites' statistics in each refit
    eval_episodes: int = paper.EPISODES_PER_POSE
    seed: int = 0
    objective: str = "mcf"  # one of OBJECTIVES, see plan_scores
    wrist_limit: float = 2.0  # mcf_wrist: the allowed wrist peak over its rating [1]


def default_poses() -> np.ndarray:
    """§IV-D's five one-joint poses and 25 poses spread evenly over the grid's ids."""
    grid = pose_grid()
    spread = np.linspace(0, grid.num_poses - 1, 25).round().astype(np.int64)
    return np.unique(np.concatenate([scenario_pose_ids(grid, 1), spread]))


class PlanPolicy:
    """Acts out open-loop plans ``(n, segments, 14)``: world ``i`` follows plan ``i // per_plan``.

    :func:`warpfall.study.protocol.episodes.run_fixed_episodes` calls it once per control step of its
    single batch;
    :meth:`restart` (its ``on_batch``) sets the clock back to 0.
    """

    def __init__(self, plans: torch.Tensor, per_plan: int, segment_steps: int) -> None:
        self.plans, self.per_plan, self.segment_steps = plans, per_plan, segment_steps
        self.step = 0

    def restart(self, _poses: np.ndarray) -> None:
        self.step = 0

    def __call__(self, obs: torch.Tensor, _pose: torch.Tensor) -> torch.Tensor:
        import torch

        seg = self.step // self.segment_steps
        self.step += 1
        world_plan = torch.arange(obs.shape[0], device=obs.device) // self.per_plan
        if seg >= self.plans.shape[1]:
            return torch.zeros(obs.shape[0], self.plans.shape[2], device=obs.device)
        return self.plans[world_plan.clamp_max(self.plans.shape[0] - 1), seg]


def run_plans(
    plans: torch.Tensor,
    pose_ids: np.ndarray,
    episodes: int,
    device: str,
    seed: int,
    env: FallEnv | None,
    segment_steps: int,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The falls of each plan ``(P, C, segments, 14)`` on ``episodes`` paired perturbations of its
    pose: Mcf [N] ``(P, C, episodes)``, the joints' peak |torque| [N m] ``(P, C, episodes, 20)`` and
    the faults ``(P, C, episodes)``. Plan ``c`` of pose ``p`` meets the falls keyed
    ``pose_ids[p] * episodes + e``; :func:`plan_scores` ranks them."""
    from warpfall.study.protocol.episodes import run_fixed_episodes

    P, C = plans.shape[:2]
    ids = np.repeat(np.asarray(pose_ids, np.int64), C)
    policy = PlanPolicy(plans.reshape(P * C, *plans.shape[2:]).to(device), episodes, segment_steps)
    ep = run_fixed_episodes(
        pose_grid(),
        ids,
        episodes,
        EnvConfig(seed=seed),
        device,
        policy=policy,
        batch_worlds=len(ids) * episodes,
        progress=False,
        env=env,
        on_batch=policy.restart,
    )
    peak = ep["joint_peak"]
    return (
        ep["mcf"].reshape(P, C, episodes),
        peak.reshape(P, C, episodes, peak.shape[-1]),
        ep["fault"].reshape(P, C, episodes),
    )


def wrist_ratios(joint_peak: np.ndarray) -> np.ndarray:
    """``(..., 20)`` peak |torque| [N m] -> ``(...)``: the overload ratio of the wrist group (the
    largest peak/rating of both wrists' joints, :func:`~warpfall.study.evaluation.overload.group_ratios`)."""
    peak = np.asarray(joint_peak, np.float64)
    return group_ratios(peak.reshape(-1, peak.shape[-1]))["wrist"].reshape(peak.shape[:-1])


def plan_scores(
    mcf: np.ndarray,
    joint_peak: np.ndarray,
    fault: np.ndarray,
    objective: str = "mcf",
    wrist_limit: float = 2.0,
) -> np.ndarray:
    """Each plan's score ``(P, C)`` from its falls (:func:`run_plans`' arrays); lower ranks first.

    ``mcf``: the mean Mcf [N]. ``mcf_wrist``: the mean Mcf where the wrist ratio
    (:func:`wrist_ratios`) stayed at or below ``wrist_limit`` in every fall; otherwise
    :data:`BREACH` plus the mean over its falls of the excess ``max(0, ratio - wrist_limit)``, so a
    plan that breaks the limit once ranks below every plan that keeps it, and breakers rank by how
    far over they go. A plan with a faulted fall scores inf under either objective.
    """
    fault = np.asarray(fault, bool)
    score = np.asarray(mcf, np.float64).mean(axis=-1)
    if objective == "mcf_wrist":
        ratio = np.where(fault, 0.0, wrist_ratios(joint_peak))  # a fault's NaN peaks: inf below
        excess = np.clip(ratio - wrist_limit, 0.0, None)
        score = np.where((excess > 0).any(axis=-1), BREACH + excess.mean(axis=-1), score)
    elif objective != "mcf":
        raise ValueError(f"objective must be one of {OBJECTIVES}, got {objective!r}")
    return np.where(fault.any(axis=-1), np.inf, score)


def wrist_stats(joint_peak: np.ndarray, fault: np.ndarray) -> tuple[float, float]:
    """Falls ``(episodes, 20)`` -> the share of those without a fault whose wrist ratio is over
    :data:`REPORTED_OVER`, and their median wrist ratio; NaN, NaN if every fall faulted."""
    ok = ~np.asarray(fault, bool)
    if not ok.any():
        return math.nan, math.nan
    r = wrist_ratios(np.asarray(joint_peak)[ok])
    return float(np.mean(r > REPORTED_OVER)), float(np.median(r))


def search(pose_ids: np.ndarray, device: str, cfg: OracleConfig, log=print) -> dict:
    """The cross-entropy search and the final measurement (see the module docstring)."""
    import torch

    from warpfall.sim.env import FallEnv
    from warpfall.study.protocol.episodes import measure_config

    P, C, E = len(pose_ids), cfg.candidates, cfg.episodes
    gen = torch.Generator().manual_seed(cfg.seed)
    mean = torch.zeros(P, cfg.segments, 14)
    std = torch.full((P, cfg.segments, 14), cfg.init_std)
    best_plan, best_score = mean.clone(), np.full(P, np.inf)
    best_mcf, best_wrist = np.full(P, np.inf), np.full(P, np.nan)  # the best plans' search falls
    n_elite = max(1, int(round(cfg.elite * C)))
    env = FallEnv(measure_config(EnvConfig(seed=cfg.seed), P * C * E), device=device)
    history = []
    rows = np.arange(P)
    for g in range(cfg.generations):
        t0 = time.perf_counter()
        plans = (mean[:, None] + std[:, None] * torch.randn(P, C, cfg.segments, 14, generator=gen)).clamp(
            -1, 1
        )
        plans[:, 0] = mean
        mcf, peak, fault = run_plans(plans, pose_ids, E, device, cfg.seed, env, cfg.segment_steps)
        score = plan_scores(mcf, peak, fault, cfg.objective, cfg.wrist_limit)
        order = np.argsort(score, axis=1)
        elites = plans[torch.arange(P)[:, None], torch.as_tensor(order[:, :n_elite])]  # (P, n_elite, S, 14)
        a = cfg.smoothing
        mean = (1 - a) * mean + a * elites.mean(dim=1)
        std = ((1 - a) * std + a * elites.std(dim=1, unbiased=False)).clamp_min(cfg.min_std)
        first = order[:, 0]
        better = score[rows, first] < best_score
        best_score = np.where(better, score[rows, first], best_score)
        best_mcf = np.where(better, mcf[rows, first].mean(axis=-1), best_mcf)
        best_wrist = np.where(better, wrist_ratios(peak[rows, first]).max(axis=-1), best_wrist)
        best_plan[torch.as_tensor(better)] = plans[torch.arange(P), torch.as_tensor(first)][
            torch.as_tensor(better)
        ]
        kept = int((best_wrist <= cfg.wrist_limit).sum())
        history.append(
            {
                "generation": g,
                "mean_best_mcf": float(best_mcf.mean()),
                "free_fall_mcf": float(mcf[:, 0].mean()) if g == 0 else None,
                "poses_within_wrist_limit": kept,
                "wall_s": time.perf_counter() - t0,
            }
        )
        log(
            f"oracle: generation {g + 1}/{cfg.generations}: mean best Mcf {best_mcf.mean() / 1e3:.3f} kN, "
            f"wrists <= {cfg.wrist_limit:g}x on {kept}/{P} poses ({history[-1]['wall_s']:.1f} s)"
        )
    # the best plans against free fall, on eval_episodes fresh paired perturbations
    zero = torch.zeros_like(best_plan)
    both = torch.stack([zero, best_plan], dim=1)  # (P, 2, S, 14): free fall, oracle
    mcf, peak, fault = run_plans(both, pose_ids, cfg.eval_episodes, device, cfg.seed, None, cfg.segment_steps)
    ev = plan_scores(mcf, peak, fault, "mcf")  # mean Mcf, inf where a fall faulted
    free, oracle = ev[:, 0], ev[:, 1]
    delta = (free - oracle) / free
    wrist = [[wrist_stats(peak[p, k], fault[p, k]) for p in range(P)] for k in range(2)]  # [pass][pose]
    summary = {}
    for k, name in enumerate(("free", "oracle")):
        falls = {
            "joint_peak": peak[:, k].reshape(-1, peak.shape[-1]),
            "pose_id": np.repeat(np.asarray(pose_ids), cfg.eval_episodes),
            "fault": fault[:, k].reshape(-1),
        }
        try:
            w = summarize_overload(falls)["groups"]["wrist"]
        except ValueError:  # every fall faulted
            w = {"median": math.nan, "over_2x": math.nan, "over_2x_ci": [math.nan, math.nan]}
        summary[name] = {
            "mean_mcf": float(ev[:, k].mean()),
            "mean_delta_m": float(delta.mean()) if k else 0.0,
            "wrist_over_2x": w["over_2x"],
            "wrist_over_2x_ci": w["over_2x_ci"],
            "wrist_median": w["median"],
            "faulted_falls": int(fault[:, k].sum()),
        }
    return {
        "pose_ids": np.asarray(pose_ids).tolist(),
        "mcf_free": free.tolist(),
        "mcf_oracle": oracle.tolist(),
        "delta_m": delta.tolist(),
        "wrist_over_2x_free": [s for s, _ in wrist[0]],
        "wrist_over_2x_oracle": [s for s, _ in wrist[1]],
        "wrist_median_free": [m for _, m in wrist[0]],
        "wrist_median_oracle": [m for _, m in wrist[1]],
        "summary": summary,
        "search_best_score": best_score.tolist(),
        "search_best_mcf": best_mcf.tolist(),
        "search_best_wrist_max": best_wrist.tolist(),
        "history": history,
        "plans": best_plan.numpy(),
    }


def objective_text(cfg: OracleConfig) -> str:
    """What the search minimised, in words."""
    if cfg.objective == "mcf_wrist":
        return (
            f"the mean Mcf among plans that keep every wrist joint at or below {cfg.wrist_limit:g}x its "
            "rating in every search fall (`mcf_wrist`)"
        )
    return "the mean Mcf (`mcf`)"


def table(res: dict, cfg: OracleConfig, prov: dict) -> str:
    """Markdown: per pose Mcf, ΔM and the wrist overload in free fall and with the oracle's plan;
    means per pose set and the wrist overload over all poses."""
    grid = pose_grid()
    j1 = set(scenario_pose_ids(grid, 1).tolist())
    pct = lambda v: "n/a" if not math.isfinite(v) else f"{100 * v:.0f}"  # noqa: E731
    lines = [
        f"# Open-loop oracle (cross-entropy method, {prov['device_name']}, commit {prov['commit']})",
        "",
        f"`{prov['command']}`: {cfg.candidates} candidates x {cfg.episodes} falls, {cfg.generations} "
        f"generations, {cfg.segments} segments x {cfg.segment_steps} control steps, minimising "
        f"{objective_text(cfg)}; measured on {cfg.eval_episodes} fresh paired falls per pose. Wrist: "
        "the larger peak |torque| over its rating of both wrists' joints (warpfall.study.evaluation."
        "overload), share of the falls over 2x and the median.",
        "",
        "| pose | joints 1-4 [deg] | §IV-D one-joint pose | Mcf free fall [kN] | Mcf oracle [kN] | ΔM (%) "
        "| wrist > 2x free fall (%) | wrist > 2x oracle (%) | wrist median free fall | wrist median oracle |",
        "|---:|---|:---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    cols = zip(
        res["pose_ids"],
        res["mcf_free"],
        res["mcf_oracle"],
        res["delta_m"],
        res["wrist_over_2x_free"],
        res["wrist_over_2x_oracle"],
        res["wrist_median_free"],
        res["wrist_median_oracle"],
        strict=True,
    )
    for p, f, o, d, wf, wo, mf, mo in cols:
        deg = ", ".join(f"{v:.0f}" for v in np.degrees(start_poses(grid)[p, :4]))
        lines.append(
            f"| {p} | {deg} | {'yes' if p in j1 else ''} | {f / 1e3:.3f} | {o / 1e3:.3f} | {100 * d:+.1f} "
            f"| {pct(wf)} | {pct(wo)} | {mf:.2f} | {mo:.2f} |"
        )
    dm = np.asarray(res["delta_m"])
    ids = np.asarray(res["pose_ids"])
    lines.append("")
    for name, sel in (
        ("§IV-D's one-joint poses", np.isin(ids, list(j1))),
        ("all poses above", np.ones_like(dm, bool)),
    ):
        if sel.any():
            lines.append(
                f"- {name}: mean ΔM {100 * dm[sel].mean():+.1f} % over {int(sel.sum())} poses "
                f"(min {100 * dm[sel].min():+.1f}, max {100 * dm[sel].max():+.1f})"
            )
    for name, key in (("free fall", "free"), ("oracle", "oracle")):
        sm = res["summary"][key]
        lo, hi = (pct(v) for v in sm["wrist_over_2x_ci"])
        lines.append(
            f"- all poses above, {name}: mean Mcf {sm['mean_mcf'] / 1e3:.3f} kN, mean ΔM "
            f"{100 * sm['mean_delta_m']:+.1f} %; a wrist over 2x its rating in {pct(sm['wrist_over_2x'])} % "
            f"of {len(ids) * cfg.eval_episodes} falls [{lo}, {hi}, 95 % CI over poses], median wrist "
            f"ratio {sm['wrist_median']:.2f}"
            + (f" ({sm['faulted_falls']} faulted falls left out)" if sm["faulted_falls"] else "")
        )
    if cfg.objective == "mcf_wrist":
        kept = int((np.asarray(res["search_best_wrist_max"]) <= cfg.wrist_limit).sum())
        lines.append(
            f"- the search found a plan within {cfg.wrist_limit:g}x in all its falls on {kept} of "
            f"{len(ids)} poses (on the others its best plan is the one least over)"
        )
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--device", help="cuda:N or cpu (default: cuda:0 if present)")
    ap.add_argument(
        "--poses", type=int, nargs="+", help="grid pose ids (default: the 5 + 25 of the module doc)"
    )
    ap.add_argument("--candidates", type=int)
    ap.add_argument("--episodes", type=int, help="falls per candidate in the search")
    ap.add_argument("--generations", type=int)
    ap.add_argument("--eval-episodes", type=int)
    ap.add_argument(
        "--objective",
        choices=OBJECTIVES,
        default="mcf",
        help="mcf: minimise the mean Mcf (default); mcf_wrist: the same among plans that keep every "
        "wrist joint at or below --wrist-limit x its rating",
    )
    ap.add_argument(
        "--wrist-limit", type=float, help="mcf_wrist: allowed wrist peak over its rating (default 2.0)"
    )
    ap.add_argument(
        "--out",
        type=Path,
        help="output folder (default results/oracle, results/oracle_wrist for mcf_wrist; under "
        "results/cpu/ on a CPU)",
    )
    ap.add_argument("--overwrite", action="store_true", help="replace committed results in --out")
    args = ap.parse_args(argv)
    sizes = ("candidates", "episodes", "generations", "eval_episodes")
    for name in sizes:  # the values first: a mistake is told before torch and the simulator load
        value = getattr(args, name)
        if value is not None and value <= 0:
            print(
                f"error: --{name.replace('_', '-')} must be a positive integer, got {value}", file=sys.stderr
            )
            return 2
    limit = args.wrist_limit
    if limit is not None and not (math.isfinite(limit) and limit > 0):
        print(
            f"error: --wrist-limit must be a finite number > 0 (a multiple of the wrist's rating), "
            f"got {limit}",
            file=sys.stderr,
        )
        return 2
    if limit is not None and args.objective != "mcf_wrist":
        print("error: --wrist-limit applies to --objective mcf_wrist only", file=sys.stderr)
        return 2
    n = pose_grid().num_poses
    if args.poses and (min(args.poses) < 0 or max(args.poses) >= n):
        print(f"error: --poses must be grid pose ids in [0, {n - 1}], got {args.poses}", file=sys.stderr)
        return 2
    from warpfall.sim.env import resolve_device

    try:
        device = resolve_device(args.device)
    except ValueError as exc:
        print(f"error: --device: {exc}", file=sys.stderr)
        return 2
    cpu = device == "cpu"
    cfg = OracleConfig(
        **({"candidates": 8, "episodes": 1, "generations": 2, "eval_episodes": 2} if cpu else {})
    )
    for name in sizes:
        if getattr(args, name) is not None:
            setattr(cfg, name, getattr(args, name))
    cfg.objective = args.objective
    if limit is not None:
        cfg.wrist_limit = limit
    poses = np.asarray(args.poses) if args.poses else (np.array([10, 312]) if cpu else default_poses())
    folder = "oracle_wrist" if cfg.objective == "mcf_wrist" else "oracle"
    out = args.out or (RESULTS / "cpu" / folder if cpu else RESULTS / folder)
    try:
        check_writable_dir(out, "--out")  # before the search, not after it
        refuse_to_replace([out / n for n in ("oracle.md", "oracle.json", "oracle_plans.npz")], args.overwrite)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if cpu and args.out is None:
        print(
            f"oracle: no CUDA device: a small CPU run ({len(poses)} poses, {cfg.candidates} candidates) "
            f"into {out}",
            file=sys.stderr,
        )
    t0 = time.perf_counter()
    res = search(poses, device, cfg)
    prov = provenance(device, wall_s=time.perf_counter() - t0)
    plans = res.pop("plans")
    buf = io.BytesIO()
    np.savez_compressed(buf, pose_ids=poses, plans=plans, segment_steps=cfg.segment_steps)
    atomic_write_bytes(out / "oracle_plans.npz", buf.getvalue())
    atomic_write_text(
        out / "oracle.json", json.dumps({**res, "config": vars(cfg), "provenance": prov}, indent=1) + "\n"
    )
    text = table(res, cfg, prov)
    atomic_write_text(out / "oracle.md", text)
    print(text)
    print(f"oracle: wrote {out / 'oracle.md'}, oracle.json, oracle_plans.npz")
    return 0


if __name__ == "__main__":
    sys.exit(main())
