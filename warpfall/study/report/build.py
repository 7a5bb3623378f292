"""Write results/REPORT.md and results/training_curves.png from a finished study.

    python scripts/make_report.py [--runs runs] [--results results] [--policies policies]

Reads the evaluation tables written by ``evaluate.py`` (``table_iv.json``, ``table_iii.json``,
``table_asym.json`` where present, and their ``.meta.json``; ``robustness/robustness.json`` where
present), the training runs' ``config.json``
and TensorBoard events under ``--runs``, and puts our numbers beside the paper's (Tables III and
IV of Buzzetti et al., quoted below).
``results/REPORT_notes.md``, the hand-written discussion, is appended when it exists.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import TYPE_CHECKING

from warpfall import paper
from warpfall.io import atomic_save_figure, atomic_write_text
from warpfall.study.evaluation.tables import fmt, pct, tdm_ci
from warpfall.study.report.asymmetric import asymmetric_section
from warpfall.study.report.clusters import cluster_section
from warpfall.study.report.convergence import convergence_section, draw_trend, robust_columns
from warpfall.study.report.learning import (
    LEGACY_MOTIVATING,
    ablation_section,
    end_rule_section,
    noise_bound_section,
    oracle_section,
    oracle_wrist_section,
)
from warpfall.study.report.legacy import LEGACY, REMEASURED, legacy_section
from warpfall.study.report.overload import overload_section
from warpfall.study.report.robustness import robustness_section
from warpfall.study.report.runs import scalars, trained_iterations, wall_clock_s
from warpfall.study.report.seeds import seeds_section
from warpfall.study.report.sim2sim import sim2sim_section
from warpfall.study.report.sources import replaced_policies_section
from warpfall.study.report.summary import summary_section

if TYPE_CHECKING:  # matplotlib loads where a figure is drawn: --help answers before it
    from matplotlib.figure import Figure


def member_runs(runs: Path) -> list[Path]:
    return sorted((runs / "multi").glob("cluster_*"), key=lambda p: int(p.name.split("_")[1]))


SWITCH_GID = "curriculum switch"  # the gid of the curriculum's scenario-switch lines in the curves figure
CURVE_TAGS = (("Episode/mcf", "mean episode Mcf [N]"), ("Train/mean_episode_return", "mean episode return"))


def curriculum_switches(run: Path) -> list[tuple[int, int]]:
    """(first iteration, scenario) of each scenario after the first, from the run's curriculum.json."""
    path = run / "curriculum.json"
    if not path.is_file():
        return []
    return [
        (int(t["iteration"]) + 1, int(t["scenario"])) for t in json.loads(path.read_text())["transitions"][1:]
    ]


def curve_groups(runs: Path) -> list[tuple[str, list[tuple[Path, str, dict]]]]:
    """The runs of the curves figure by method group: (title, [(run, label, line style)]), groups
    with no run left out. Each group gets its own panel: their budgets differ by 40x."""
    from warpfall.study.clustering import cluster_styles

    members = member_runs(runs)
    groups = [
        (
            f"multi-policy: {len(members)} members",
            [
                (run, run.name.replace("_", " "), {"color": color, "lw": 1.0, "marker": marker, "ms": 3})
                for run, (color, marker) in zip(members, cluster_styles(len(members)), strict=True)
            ],
        )
    ]
    groups.append(
        (
            "single-policy baselines",
            [
                (
                    runs / "single_cluster_info",
                    "single, cluster information",
                    {"color": "tab:orange", "lw": 1.3},
                ),
                (runs / "single", "single, no cluster information", {"color": "tab:green", "lw": 1.3}),
            ],
        )
    )
    groups.append(
        (
            "curriculum (scenario switches dotted)",
            [(runs / "curriculum", "curriculum", {"color": "tab:red", "lw": 1.3})],
        )
    )
    table_iii = []
    for size, color in (("large", "tab:olive"), ("small", "tab:cyan")):
        run = runs / f"t3_{size}"
        if (run / "config.json").is_file():
            a = json.loads((run / "config.json").read_text())["train_args"]
            table_iii.append(
                (run, f"{size}: k = {a['k']}, cluster {a['cluster']}", {"color": color, "lw": 1.3})
            )
    groups.append(("Table III: a highest-force cluster", table_iii))
    groups.append(
        (
            "§IV-D: randomised joints",
            [
                (
                    runs / "motivating" / f"single_j{j}",
                    f"single, {j} random joint{'s' * (j > 1)}",
                    {"color": color, "lw": 1.2},
                )
                for j, color in ((1, "tab:purple"), (4, "tab:brown"))
            ],
        )
    )
    return [
        (title, present)
        for title, group in groups
        if (present := [g for g in group if len(scalars(g[0], CURVE_TAGS[0][0])[0])])
    ]


def curves_figure(runs: Path) -> Figure:
    """Training Mcf (top) and return (bottom) per PPO iteration, one column per :func:`curve_groups`
    group with its own x range; the curriculum's scenario switches as labelled vertical lines."""
    from matplotlib.figure import Figure

    groups = curve_groups(runs)
    fig = Figure(figsize=(3.6 * len(groups) + 0.8, 7.0), layout="constrained")
    axes = fig.subplots(2, len(groups), sharey="row", squeeze=False)
    for col, (title, group) in enumerate(groups):
        for row, (tag, ylabel) in enumerate(CURVE_TAGS):
            ax = axes[row, col]
            end = 0
            for run, label, style in group:
                x, y = scalars(run, tag)
                ax.plot(x, y, label=label, **style)
                if row == 0:
                    draw_trend(ax, x, y)
                end = max(end, int(x.max()) if len(x) else 0)
                if run.name == "curriculum":  # its scenario 1 is §IV-D's one-joint task, same settings
                    xr, yr = scalars(runs / LEGACY_MOTIVATING / "single_j1", tag)
                    if len(xr):
                        keep = xr <= x.max()
                        ax.plot(
                            xr[keep],
                            yr[keep],
                            color="tab:purple",
                            lw=1.0,
                            ls="--",
                            alpha=0.8,
                            label="single, 1 random joint (§IV-D, legacy)",
                        )
                    # a label within 4 % of the x range of the last one at its height goes lower
                    label_last: dict[float, int] = {}
                    for it, scenario in [(0, 1), *curriculum_switches(run)]:
                        if it > 0:
                            ax.axvline(it, color="k", ls=":", lw=1.1, gid=SWITCH_GID)
                        free = [y for y in (0.98, 0.68, 0.38) if it - label_last.get(y, -end) >= 0.04 * end]
                        label_y = free[0] if free else 0.98
                        label_last[label_y] = it
                        ax.text(
                            it,
                            label_y,
                            f" scenario {scenario}",
                            transform=ax.get_xaxis_transform(),
                            rotation=90,
                            ha="left",
                            va="top",
                            fontsize=7,
                        )
            ax.set_xlim(-0.02 * end - 0.5, end * 1.02 + 0.5)
            ax.grid(alpha=0.3)
            if col == 0:
                ax.set_ylabel(ylabel)
            if row == 0:
                ax.set_title(title, fontsize=10)
                ax.legend(fontsize=6.5 if len(group) > 6 else 7.5, ncol=3 if len(group) > 6 else 1)
            else:
                ax.set_xlabel("PPO iteration")
    fig.suptitle(
        "Training curves: mean over the episodes that ended in each iteration (reward: Table II); "
        "dashed black: the Mcf trend of the last 50 iterations",
        fontsize=11,
    )
    return fig


def plot_curves(runs: Path, out: Path) -> Path:
    """Save :func:`curves_figure` as PNG at ``out``."""
    return atomic_save_figure(curves_figure(runs), out, dpi=110)


def motivating_section(runs: Path, res: Path, policies: Path) -> list[str]:
    """§IV-D's motivating experiment: ``res/motivating/j<N>/table_iv.json`` beside the paper's TΔM."""
    rows, replaced = [], []
    for joints, reported in paper.MOTIVATING_TDM.items():
        table = res / "motivating" / f"j{joints}" / "table_iv.json"
        if not table.is_file():
            continue
        r = json.loads(table.read_text())["rows"][f"single_j{joints}"]
        meta = json.loads(table.with_name("table_iv.meta.json").read_text())
        committed = policies / "motivating" / f"single_j{joints}.pt"
        evaluated = evaluated_file(res, meta, f"single_j{joints}")  # a run's checkpoint, where it is here
        committed_its = trained_iterations(committed)
        its = trained_iterations(evaluated) if evaluated is not None else committed_its
        run = runs / "motivating" / f"single_j{joints}"
        if evaluated is not None and (evaluated.parent / "config.json").is_file():
            run = evaluated.parent  # the evaluated checkpoint's own run: its GPU time
        if its != committed_its:
            replaced.append(f"`{committed.name}` ({committed_its} iterations)")
        gpu = (
            json.loads((run / "config.json").read_text()).get("provenance", {}).get("device_name", "?")
            if (run / "config.json").is_file()
            else "?"
        )
        tdm = f"{pct(r['TdM'])} {tdm_ci(r)}"
        ratio, median = robust_columns(table, f"single_j{joints}", table.with_name("table_iv_per_pose.csv"))
        rows.append(
            f"| {joints} | {r['num_poses']} x {meta['episodes']} ({meta.get('device_name', '?')}) | {its} | "
            f"{paper.MOTIVATING_ITERATIONS} | "
            f"{tdm} | {reported:+.0f} | {pct(r['TS'], '.1f')} | "
            f"{wall_clock_s(run) / 60:.1f} min ({gpu}) | {ratio} | {median} |"
        )
    if not rows:
        return []
    return [
        "",
        "## §IV-D: one randomised joint against four",
        "",
        "The single policy trained with only the first pose joint randomised (the rest at 0) and with "
        "all four, both trained together in one simulation (`python train.py --motivating`), each "
        f"evaluated on its own poses (the 5 grid poses of its scenario, and all {paper.GRID_POSES}).",
        "",
        "| randomised joints | poses x episodes (evaluated on) | iterations (ours) | iterations (paper) | "
        "TΔM (%) ours [95% CI] | TΔM (%) paper | TS (%) ours | GPU time, ours (its share of the "
        "simulation) | Mcf ratio ours [95% CI] | median ΔM (%) ours [95% CI] |",
        "|---:|---|---:|---:|---|---:|---:|---|---|---|",
        *rows,
        *(
            [
                "",
                f"The committed `{policies.name}/motivating/` holds newer policies than these rows': "
                f"{', '.join(replaced)}; evaluate them again to update the rows.",
            ]
            if replaced
            else []
        ),
    ]


def budget_rows(runs: Path, policies: Path) -> dict[str, dict]:
    """Per Table IV method with training runs under ``runs``: its run directories, the iterations
    behind its evaluated policy files (``policies``; a member's sum for the multi-policy) and the
    paper's iterations."""
    out = {}
    for method in paper.METHODS:
        name, run = method.name, method.run
        dirs = member_runs(runs) if run == "multi" else [runs / run]
        dirs = [d for d in dirs if (d / "config.json").is_file()]
        if not dirs:
            continue
        cfgs = [json.loads((d / "config.json").read_text()) for d in dirs]
        files = (
            [policies / "multi" / f"{d.name}.pt" for d in dirs]
            if run == "multi"
            else [policies / method.policy]
        )
        trained = [trained_iterations(f) for f in files]
        its = sum(
            t if t is not None else c["train_args"]["iterations"] for t, c in zip(trained, cfgs, strict=True)
        )
        out[name] = {
            "runs": dirs,
            "iterations": its,
            "paper_iterations": paper.K * paper.MEMBER_ITERATIONS
            if run == "multi"
            else paper.BASELINE_ITERATIONS,
        }
    return out


def evaluated_file(res: Path, meta: dict, method: str) -> Path | None:
    """The one file an evaluation ran for ``method``, where this checkout has it (its ``sources``
    are relative to the checkout's root, the parent of ``res``), else None."""
    sources = meta.get("sources", {}).get(method, [])
    path = res.parent / sources[0] if len(sources) == 1 else None
    return path if path is not None and path.is_file() else None


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--runs", type=Path, default=Path("runs"))
    ap.add_argument("--results", type=Path, default=Path("results"))
    ap.add_argument(
        "--policies",
        type=Path,
        default=Path("policies"),
        help="the evaluated policy files: their checkpoint iteration is the budget reported",
    )
    args = ap.parse_args(argv)
    res = args.results
    iv = json.loads((res / "table_iv.json").read_text())["rows"]
    iv_meta = json.loads((res / "table_iv.meta.json").read_text())
    iii_path = res / "table_iii.json"
    iii = json.loads(iii_path.read_text())["rows"] if iii_path.is_file() else {}
    curves = plot_curves(args.runs, res / "training_curves.png")

    lines = [
        "# warpfall vs the paper: Tables III and IV",
        "",
        f"Evaluation: `{iv_meta['command']}` at commit `{iv_meta['commit']}` on "
        f"{iv_meta['device_name']}, {iv_meta['poses']} poses x {iv_meta['episodes']} episodes, "
        f"seed {iv_meta['seed']}.",
        *replaced_policies_section(res, args.policies),
        "",
        f"## Table IV: every method on the {paper.GRID_POSES} poses",
        "",
        "| Method | TΔM (%) ours | TΔM (%) paper | TS (%) ours | TS (%) paper | sΔM ± std ours | "
        "sΔM ± std paper | fΔM ± std ours | fΔM ± std paper | TΔM 95% CI ours | "
        "Mcf ratio ours [95% CI] | median ΔM (%) ours [95% CI] |",
        "|---|---:|---:|---:|---:|---|---|---|---|---|---|---|",
    ]
    for name, p in paper.TABLE_IV.items():
        r = iv.get(name)
        if r is None:
            lines.append(
                f"| {name} | not run | {p[0]:+.2f} | | {p[1]:.2f} | | {p[2]:.2f} ± {p[3]:.4f} | | "
                f"{p[4]:.2f} ± {p[5]:.4f} | | | |"
            )
            continue
        ratio, median = robust_columns(res / "table_iv.json", name, res / "table_iv_per_pose.csv")
        lines.append(
            f"| {name} | {pct(r['TdM'])} | {p[0]:+.2f} | {pct(r['TS'], '.2f')} | {p[1]:.2f} | "
            f"{fmt(r['s_mean'], '.2f')} ± {fmt(r['s_std'], '.4f')} | {p[2]:.2f} ± {p[3]:.4f} | "
            f"{fmt(r['f_mean'], '.2f')} ± {fmt(r['f_std'], '.4f')} | {p[4]:.2f} ± {p[5]:.4f} | "
            f"{tdm_ci(r)} | {ratio} | {median} |"
        )
    lines += overload_section(res, res / LEGACY / REMEASURED / "table_iv_overload.json")  # beside Table IV
    lines += legacy_section(res)  # the retrained study against the legacy one
    lines += cluster_section(res, list(paper.TABLE_IV))  # Table IV's per-pose CSV over the k = 12 clusters
    lines += asymmetric_section(res, iv)  # beside Table IV, when evaluate.py --asymmetric has run
    lines += seeds_section(res)  # beside Table IV, once a seed plan's table exists
    lines += robustness_section(res)  # when python -m warpfall.study.evaluation.robustness has run
    lines += sim2sim_section(res, args.policies)  # when python -m warpfall.study.sim2sim has run
    if iii:
        lines += [
            "",
            "## Table III: the policy of the highest-force cluster, on its cluster's poses",
            "",
            "| Cluster size | poses | TΔM (%) ours | TΔM (%) paper | TS (%) ours | "
            "TS paper (a fraction, as printed) | "
            "sΔM (%) ours | sΔM (%) paper | fΔM (%) ours | fΔM (%) paper | "
            "Mcf ratio ours [95% CI] | median ΔM (%) ours [95% CI] |",
            "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|---|",
        ]
        for name, p in paper.TABLE_III.items():
            r = iii.get(name)
            if r is None:
                continue
            ratio, median = robust_columns(iii_path, name, res / f"table_iii_{name.lower()}_per_pose.csv")
            lines.append(
                f"| {name} | {r['num_poses']} | {pct(r['TdM'])} | {p[0]:+.2f} | "
                f"{pct(r['TS'], '.1f')} | {p[1]:.2f} | {pct(r['s_mean'])} | "
                f"{p[2]:+.2f} | {pct(r['f_mean'])} | {p[4]:+.2f} | {ratio} | {median} |"
            )
    lines += [
        "",
        "## Training budget and wall-clock",
        "",
        "| Method | iterations (ours) | iterations (paper) | worlds | GPU time, ours | paper |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    budget = budget_rows(args.runs, args.policies)
    for name, b in budget.items():
        cfg = json.loads((b["runs"][0] / "config.json").read_text())
        worlds = str(cfg["train_args"]["num_envs"])
        if "concurrent" in cfg:  # all members in one simulation of members x num_envs worlds
            worlds += f" each, {cfg['concurrent']['members']} members in one simulation"
        gpu = cfg.get("provenance", {}).get("device_name", "?")
        wall = sum(wall_clock_s(d) for d in b["runs"])
        lines.append(
            f"| {name} | {b['iterations']} | {b['paper_iterations']} | {worlds} | "
            f"{wall / 60:.1f} min ({gpu}) | {paper.TRAINING_DAYS[name]} days |"
        )
    lines += convergence_section(
        [(f"{title}: {label}", run) for title, group in curve_groups(args.runs) for run, label, _ in group],
        scalars,
    )
    lines += motivating_section(args.runs, res, args.policies)
    lines += noise_bound_section(args.runs, res)
    lines += ablation_section(res)
    lines += end_rule_section(res)
    lines += oracle_section(res)
    lines += oracle_wrist_section(res)
    lines += ["", f"![training curves]({curves.name})", ""]
    notes = res / "REPORT_notes.md"  # the hand-written reading of the numbers above
    if notes.is_file():
        lines += [notes.read_text().rstrip(), ""]
    headings = [h for h in "\n".join(lines).splitlines() if h.startswith("## ")]
    lines[2:2] = [*summary_section(res, headings, budget), ""]  # after the title
    atomic_write_text(res / "REPORT.md", "\n".join(lines) + "\n")
    print(f"wrote {res / 'REPORT.md'} and {curves}")


if __name__ == "__main__":
    main()
