"""Write results/REPORT.md and results/training_curves.png from a finished study.

    python scripts/make_report.py [--runs runs] [--results results] [--policies policies]

Reads the evaluation tables written by ``evaluate.py`` (``table_iv.json``, ``table_iii.json``,
``table_asym.json`` where present, and their ``.meta.json``), the training runs' ``config.json``
and TensorBoard events under ``--runs``, and puts our numbers beside the paper's (Tables III and
IV of Buzzetti et al., quoted below).
``results/REPORT_notes.md``, the hand-written discussion, is appended when it exists.
"""

from __future__ import annotations

import argparse
import functools
import json
import math
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from warpfall.io import atomic_save_figure, atomic_write_text
from warpfall.study.convergence import convergence_section, draw_trend, robust_columns
from warpfall.study.report_asym import asymmetric_section
from warpfall.study.report_learning import end_rule_section, oracle_section

PAPER_IV = {  # Table IV: TΔM %, TS %, sΔM, std, fΔM, std
    "Multi-policy with clustering": (13.79, 72.00, 0.34, 0.1804, -0.37, 0.4124),
    "Single-policy with cluster information": (11.26, 65.44, 0.39, 0.2193, -0.41, 0.3609),
    "Single-policy w/o clustering information": (5.11, 61.12, 0.38, 0.2133, -0.47, 0.4972),
    "Curriculum learning": (-23.63, 39.36, 0.25, 0.1713, -0.55, 0.5375),
}
PAPER_III = {  # Table III: TΔM %, TS (fraction, as printed), sΔM %, std, fΔM %, std
    "Large": (-2.69, 0.54, 26.02, 0.1675, -35.87, 0.2778),
    "Medium": (33.7, 0.92, 38.82, 0.1569, -26.0, 0.2245),
    "Small": (32.6, 0.94, 35.58, 0.1523, -15.02, float("nan")),
}
PAPER_DAYS = {
    "Multi-policy with clustering": 3.67,
    "Single-policy with cluster information": 5.48,
    "Single-policy w/o clustering information": 5.4,
    "Curriculum learning": 5.6,
}
RUN_OF = {
    "Multi-policy with clustering": "multi",
    "Single-policy with cluster information": "single_cluster_info",
    "Single-policy w/o clustering information": "single",
    "Curriculum learning": "curriculum",
}


def fmt(v: float | None, spec: str = "+.2f") -> str:
    return "n/a" if v is None or (isinstance(v, float) and math.isnan(v)) else format(v, spec)


def tdm_ci(r: dict) -> str:
    """A table row's 95 % bootstrap interval of TΔM, in %: ``[lo, hi]``."""
    return f"[{fmt(100 * r['TdM_ci_low'])}, {fmt(100 * r['TdM_ci_high'])}]"


@functools.cache
def _events(run: Path):
    """The TensorBoard events of a run directory, read once (every tag comes from the same files)."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(str(run), size_guidance={"scalars": 0})
    acc.Reload()
    return acc


def scalars(run: Path, tag: str) -> tuple[np.ndarray, np.ndarray]:
    acc = _events(run)
    if tag not in acc.Tags()["scalars"]:
        return np.zeros(0), np.zeros(0)
    ev = acc.Scalars(tag)
    return np.array([e.step for e in ev]), np.array([e.value for e in ev])


def wall_clock_s(run: Path) -> float:
    """Sum of the logged collection and learning time of every iteration of a run [s]."""
    return float(sum(scalars(run, t)[1].sum() for t in ("Perf/collection_s", "Perf/learning_s")))


def trained_iterations(policy: Path) -> int | None:
    """Iterations behind a policy file: its checkpoint's iteration + 1 (None without the file)."""
    import torch

    if not policy.is_file():
        return None
    return int(torch.load(policy, map_location="cpu", weights_only=False)["iteration"]) + 1


PAPER_MOTIVATING = {1: 45.0, 4: 21.0}  # §IV-D: TΔM % after 500 iterations, 1 / all 4 joints randomised
MOTIVATING_ITERATIONS = 500
POLICY_OF = {
    "single_cluster_info": "single_cluster_info.pt",
    "single": "single.pt",
    "curriculum": "curriculum.pt",
}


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
                if run.name == "curriculum":  # its scenario 1 is §IV-D's one-joint task: that curve beside it
                    xr, yr = scalars(runs / "motivating" / "single_j1", tag)
                    if len(xr):
                        keep = xr <= x.max()
                        ax.plot(
                            xr[keep],
                            yr[keep],
                            color="tab:purple",
                            lw=1.0,
                            ls="--",
                            alpha=0.8,
                            label="single, 1 random joint (§IV-D)",
                        )
                    for it, scenario in [(0, 1), *curriculum_switches(run)]:
                        if it > 0:
                            ax.axvline(it, color="k", ls=":", lw=1.1, gid=SWITCH_GID)
                        ax.text(
                            it,
                            0.98,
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
    rows = []
    for joints, paper in PAPER_MOTIVATING.items():
        table = res / "motivating" / f"j{joints}" / "table_iv.json"
        if not table.is_file():
            continue
        r = json.loads(table.read_text())["rows"][f"single_j{joints}"]
        meta = json.loads(table.with_name("table_iv.meta.json").read_text())
        run = runs / "motivating" / f"single_j{joints}"
        its = trained_iterations(policies / "motivating" / f"single_j{joints}.pt")
        gpu = (
            json.loads((run / "config.json").read_text()).get("provenance", {}).get("device_name", "?")
            if (run / "config.json").is_file()
            else "?"
        )
        tdm = f"{fmt(100 * r['TdM'])} {tdm_ci(r)}"
        ratio, median = robust_columns(table, f"single_j{joints}", table.with_name("table_iv_per_pose.csv"))
        rows.append(
            f"| {joints} | {r['num_poses']} x {meta['episodes']} | {its} | {MOTIVATING_ITERATIONS} | "
            f"{tdm} | {paper:+.0f} | {fmt(100 * r['TS'], '.1f')} | "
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
        "evaluated on its own poses (the 5 grid poses of its scenario, and all 625).",
        "",
        "| randomised joints | poses x episodes | iterations (ours) | iterations (paper) | TΔM (%) ours "
        "[95% CI] | TΔM (%) paper | TS (%) ours | GPU time, ours (its share of the simulation) | "
        "Mcf ratio ours [95% CI] | median ΔM (%) ours [95% CI] |",
        "|---:|---|---:|---:|---|---:|---:|---|---|---|",
        *rows,
    ]


NOISE_BOUND_AT = (20, 60, 100, 130, 160, 178, 207)  # iterations compared in the action-noise section
NOISE_BOUND_EVALS = ("eval", "eval_h100_e10")  # res/noise_bound/<name>/table_iv.json, if present


def trailing_means(curve: dict[int, float], n: int = 10) -> dict[int, float]:
    """The mean of ``curve`` over iterations i-n+1..i (those present), for each iteration i of it from
    its first + n - 1 on."""
    first = min(curve)
    return {
        i: float(np.mean([curve[j] for j in range(i - n + 1, i + 1) if j in curve]))
        for i in sorted(curve)
        if i >= first + n - 1
    }


def noise_bound_runs(runs: Path, res: Path) -> list[tuple[str, Path, str, str]]:
    """The single policy with all four joints random (seed 1, 4096 worlds), without and with the σ
    bound: (label, run directory, colour, line style) of those present."""
    cands = [
        ("unbounded, §IV-D run", runs / "motivating" / "single_j4", "tab:brown", "-"),
        ("unbounded, Table IV's single (policy of it. 160)", runs / "single", "tab:orange", "--"),
        ("σ ≤ 1, 179 its", res / "noise_bound" / "capped_j4", "tab:cyan", "-"),
        ("σ ≤ 1, Table IV budget", res / "noise_bound" / "single_208", "tab:blue", "--"),
    ]
    return [c for c in cands if (c[1] / "config.json").is_file()]


def noise_bound_section(runs: Path, res: Path) -> list[str]:
    """The single policy with all four joints random, without (the §IV-D run and Table IV's single
    baseline, under ``runs``) and with the σ bound (``res/noise_bound/capped_j4`` and
    ``res/noise_bound/single_208``), and the evaluations ``res/noise_bound/<NOISE_BOUND_EVALS>``;
    writes ``res/noise_bound.png`` (Mcf, σ and learning rate against the iteration).
    """
    present = noise_bound_runs(runs, res)
    if not any("σ ≤ 1" in label for label, *_ in present):
        return []
    tags = ("Episode/mcf", "Policy/mean_std", "Policy/lr")
    fig = Figure(figsize=(15, 4.4), layout="constrained")
    axes = fig.subplots(1, 3)
    curves = {}
    for label, run, color, style in present:
        for ax, tag in zip(axes, tags, strict=True):
            x, y = scalars(run, tag)
            curves[run, tag] = trailing_means(dict(zip(x.tolist(), y.tolist(), strict=True)))
            if tag == "Policy/lr":  # it swings by decades within an iteration: the 10-iteration mean
                x, y = zip(*curves[run, tag].items(), strict=True)
            ax.plot(x, y, color=color, ls=style, lw=1.1, label=label)
    axes[0].set(
        xlabel="PPO iteration", ylabel="mean episode Mcf [N]", title="peak contact force while training"
    )
    axes[1].set(
        xlabel="PPO iteration",
        ylabel="mean action-noise σ (normalised actions)",
        yscale="log",
        title="action noise; the env clips actions to ±1",
    )
    axes[2].set(
        xlabel="PPO iteration",
        ylabel="Adam learning rate, mean of 10 iterations",
        yscale="log",
        title="adaptive KL schedule (KL threshold 8e-3, cap 1e-2)",
    )
    for a in axes:
        a.grid(alpha=0.3)
    fig.legend(
        *axes[0].get_legend_handles_labels(), loc="outside lower center", ncol=len(present), fontsize=9
    )
    out = atomic_save_figure(fig, res / "noise_bound.png", dpi=100)

    def window(run: Path, tag: str, it: int, spec: str, scale: float = 1.0) -> str:
        """The mean of ``tag`` over iterations it-9..it ("" where the run stops before ``it``)."""
        return format(curves[run, tag][it] * scale, spec) if it in curves[run, tag] else ""

    def row(label: str, run: Path, tag: str, spec: str, scale: float = 1.0) -> str:
        return f"| {label} | " + " | ".join(window(run, tag, a, spec, scale) for a in NOISE_BOUND_AT) + " |"

    configs = {run: json.loads((run / "config.json").read_text()) for _, run, *_ in present}

    def prov(run: Path) -> str:
        p = configs[run].get("provenance", {})
        return f"`{p.get('command', '?')}` at `{p.get('commit', '?')}` on {p.get('device_name', '?')}"

    head = [
        "| run | " + " | ".join(str(a) for a in NOISE_BOUND_AT) + " |",
        "|---|" + "---:|" * len(NOISE_BOUND_AT),
    ]
    lines = [
        "",
        "## The action-noise bound",
        "",
        "The single policy with all four joints random (seed 1, 4096 worlds), trained without the "
        "bound σ ≤ 1 and with it:",
        "",
    ]
    lines += [f"- {label}: {prov(run)}" for label, run, *_ in present]
    lines += [
        "",
        "Mean episode Mcf of the training episodes, kN, over the ten iterations up to the one "
        "named (blank: the run had stopped):",
        "",
        *head,
    ]
    lines += [row(label, run, "Episode/mcf", ".2f", 1e-3) for label, run, *_ in present]
    lines += [
        "",
        "Adam learning rate at the end of each iteration, the same windows (the adaptive schedule "
        "multiplies it by 1.5 after every mini-batch whose KL is below 8e-3 / 2, up to 1e-2):",
        "",
        *head,
    ]
    lines += [row(label, run, "Policy/lr", ".2g") for label, run, *_ in present]
    lines += [
        "",
        "Ten-iteration means, per run: the first iteration at which the learning rate is at 0.9 of "
        "its cap or more, and the iteration and value of the lowest Mcf:",
        "",
        "| run | lr ≥ 0.9 cap from | lowest Mcf at | lowest Mcf (kN) |",
        "|---|---:|---:|---:|",
    ]
    for label, run, *_ in present:
        cap = configs[run]["train"]["ppo"]["max_learning_rate"]
        lr10, mcf10 = curves[run, "Policy/lr"], curves[run, "Episode/mcf"]
        at_cap = next((i for i, v in lr10.items() if v >= 0.9 * cap), "never")
        lowest = min(mcf10, key=mcf10.get)
        lines.append(f"| {label} | {at_cap} | {lowest} | {mcf10[lowest] / 1e3:.2f} |")
    lines += ["", f"![noise bound]({out.name})"]
    for name in NOISE_BOUND_EVALS:
        table = res / "noise_bound" / name / "table_iv.json"
        if not table.is_file():
            continue
        meta = json.loads(table.with_name("table_iv.meta.json").read_text())
        lines += [
            "",
            f"Evaluated against free fall on {meta['poses']} poses x {meta['episodes']} episode(s) "
            f"({meta['device_name']}, commit `{meta['commit']}`, `{meta['command']}`; "
            f"`res/noise_bound/{name}/`):".replace("res/", f"{res.name}/"),
            "",
            "| policy | TΔM (%) [95% CI] | TS (%) | sΔM ± std | fΔM ± std |",
            "|---|---|---:|---|---|",
        ]
        for pname, r in json.loads(table.read_text())["rows"].items():
            lines.append(
                f"| {pname} | {fmt(100 * r['TdM'])} {tdm_ci(r)} | {fmt(100 * r['TS'], '.1f')} | "
                f"{fmt(r['s_mean'], '.2f')} ± {fmt(r['s_std'], '.3f')} | "
                f"{fmt(r['f_mean'], '.2f')} ± {fmt(r['f_std'], '.3f')} |"
            )
    return lines


def ablation_runs(folder: Path) -> dict[str, Path]:
    """``folder/runs/<variant>[/single_j<N>]``: each run directory of an ablation, by its name."""
    out = {}
    for cfg in sorted(folder.glob("runs/**/config.json")):
        out[str(cfg.parent.relative_to(folder / "runs"))] = cfg.parent
    return out


def window_means(y: np.ndarray, n: int) -> np.ndarray:
    """Means of every ``n`` consecutive values of ``y`` (empty when ``y`` is shorter)."""
    return np.convolve(y, np.ones(n) / n, mode="valid") if len(y) >= n else np.zeros(0)


def ablation_section(res: Path) -> list[str]:
    """The learning ablation (docs/LEARNING.md): per folder ``res/ablation/<name>`` its runs' curves
    (critic explained variance, training Mcf, the late-collapse test) and their evaluation
    (``eval_j<N>/table_iv.json``); a figure of the curves per folder."""
    lines = []
    for folder in sorted(p for p in (res / "ablation").glob("*") if p.is_dir()):
        runs = ablation_runs(folder)
        if not runs:
            continue
        evals = {}
        for table in sorted(folder.glob("eval_j*/table_iv.json")):
            meta = json.loads(table.with_name("table_iv.meta.json").read_text())
            for name, r in json.loads(table.read_text())["rows"].items():
                evals[name] = (r, meta)
        cfg0 = json.loads((next(iter(runs.values())) / "config.json").read_text())
        prov = cfg0.get("provenance", {})
        lines += [
            "",
            f"### Ablation `{folder.name}`",
            "",
            f"Trained with `{prov.get('command', '?')}` at commit `{prov.get('commit', '?')}` on "
            f"{prov.get('device_name', '?')}, {cfg0['train_args']['num_envs']} worlds per run, seed "
            f"{cfg0['train_args']['seed']}. Training Mcf: mean Mcf of the episodes that ended in an "
            "iteration; late collapse: the last 20 iterations' mean more than 3 % above the best "
            "20-iteration window.",
            "",
            "| run | iterations | explained variance, its 10-19 | at it 50 | training Mcf its 0-9 "
            "[kN] | last 10 [kN] | best 20-window [kN] | late collapse | evaluated on | "
            "TΔM (%) [95% CI] | TS (%) |",
            "|---|---:|---:|---:|---:|---:|---:|---|---|---|---:|",
        ]
        fig = Figure(figsize=(11, 4), layout="constrained")
        ax1, ax2 = fig.subplots(1, 2)
        for name, run in runs.items():
            _, mcf = scalars(run, "Episode/mcf")
            _, ev = scalars(run, "Critic/explained_variance")
            w20 = window_means(mcf, 20)
            collapse = "n/a" if len(w20) == 0 else ("yes" if w20[-1] > 1.03 * w20.min() else "no")
            ev50 = fmt(float(ev[50]), ".2f") if len(ev) > 50 else "n/a"
            method = name.replace("/single_j", "_j") if "/" in name else name
            r, meta = evals.get(method, evals.get(name.split("/")[0], (None, None)))
            ev_txt = (
                (
                    f"{r['num_poses']} poses x {meta['episodes']} | {fmt(100 * r['TdM'])} {tdm_ci(r)} | "
                    f"{fmt(100 * r['TS'], '.1f')}"
                )
                if r
                else "not evaluated | | "
            )
            its = len(scalars(run, "Loss/value")[0])
            lines.append(
                f"| {name} | {its} | {fmt(float(ev[10:20].mean()), '.2f')} | {ev50} | "
                f"{mcf[:10].mean() / 1e3:.2f} | {mcf[-10:].mean() / 1e3:.2f} | "
                f"{fmt(w20.min() / 1e3 if len(w20) else None, '.2f')} | {collapse} | {ev_txt} |"
            )
            style = {"default": "-", "legacy": "--"}.get(name.split("/")[0], ":")  # a fix alone: dotted
            ax1.plot(window_means(mcf, 5), lw=1.3, ls=style, label=name)
            ax2.plot(ev, lw=1.0, ls=style, label=name)
        ax1.set(
            xlabel="PPO iteration",
            ylabel="training Mcf [N] (5-iteration mean)",
            title=f"peak contact force while training ({folder.name})",
        )
        ax2.set(
            xlabel="PPO iteration",
            ylabel="explained variance of the returns",
            ylim=(-0.2, 1.0),
            title="how much of the return the critic explains",
        )
        for a in (ax1, ax2):
            a.grid(alpha=0.3)
            a.legend(fontsize=7)
        png = atomic_save_figure(fig, res / f"ablation_{folder.name}.png", dpi=110)
        lines += ["", f"![ablation {folder.name}]({png.name})"]
    if not lines:
        return []
    return [
        "",
        "## The learning ablation",
        "",
        "Each learning fix of docs/LEARNING.md alone on top of the settings before them (`legacy`) and "
        "all together (`default`, today's defaults), on §IV-D's scenarios (warpfall/study/variants.py).",
        *lines,
    ]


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
        "",
        "## Table IV: every method on the 625 poses",
        "",
        "| Method | TΔM (%) ours | TΔM (%) paper | TS (%) ours | TS (%) paper | sΔM ± std ours | "
        "sΔM ± std paper | fΔM ± std ours | fΔM ± std paper | TΔM 95% CI ours | "
        "Mcf ratio ours [95% CI] | median ΔM (%) ours [95% CI] |",
        "|---|---:|---:|---:|---:|---|---|---|---|---|---|---|",
    ]
    for name, p in PAPER_IV.items():
        r = iv.get(name)
        if r is None:
            lines.append(
                f"| {name} | not run | {p[0]:+.2f} | | {p[1]:.2f} | | {p[2]:.2f} ± {p[3]:.4f} | | "
                f"{p[4]:.2f} ± {p[5]:.4f} | | | |"
            )
            continue
        ratio, median = robust_columns(res / "table_iv.json", name, res / "table_iv_per_pose.csv")
        lines.append(
            f"| {name} | {fmt(100 * r['TdM'])} | {p[0]:+.2f} | {fmt(100 * r['TS'], '.2f')} | {p[1]:.2f} | "
            f"{fmt(r['s_mean'], '.2f')} ± {fmt(r['s_std'], '.4f')} | {p[2]:.2f} ± {p[3]:.4f} | "
            f"{fmt(r['f_mean'], '.2f')} ± {fmt(r['f_std'], '.4f')} | {p[4]:.2f} ± {p[5]:.4f} | "
            f"{tdm_ci(r)} | {ratio} | {median} |"
        )
    lines += asymmetric_section(res, iv)  # beside Table IV, when evaluate.py --asymmetric has run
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
        for name, p in PAPER_III.items():
            r = iii.get(name)
            if r is None:
                continue
            ratio, median = robust_columns(iii_path, name, res / f"table_iii_{name.lower()}_per_pose.csv")
            lines.append(
                f"| {name} | {r['num_poses']} | {fmt(100 * r['TdM'])} | {p[0]:+.2f} | "
                f"{fmt(100 * r['TS'], '.1f')} | {p[1]:.2f} | {fmt(100 * r['s_mean'])} | "
                f"{p[2]:+.2f} | {fmt(100 * r['f_mean'])} | {p[4]:+.2f} | {ratio} | {median} |"
            )
    lines += [
        "",
        "## Training budget and wall-clock",
        "",
        "| Method | iterations (ours) | iterations (paper) | worlds | GPU time, ours | paper |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    for name, run in RUN_OF.items():
        dirs = member_runs(args.runs) if run == "multi" else [args.runs / run]
        dirs = [d for d in dirs if (d / "config.json").is_file()]
        if not dirs:
            continue
        cfgs = [json.loads((d / "config.json").read_text()) for d in dirs]
        files = (
            [args.policies / "multi" / f"{d.name}.pt" for d in dirs]
            if run == "multi"
            else [args.policies / POLICY_OF[run]]
        )
        trained = [trained_iterations(f) for f in files]
        its = sum(
            t if t is not None else c["train_args"]["iterations"] for t, c in zip(trained, cfgs, strict=True)
        )
        worlds = str(cfgs[0]["train_args"]["num_envs"])
        if "concurrent" in cfgs[0]:  # all members in one simulation of members x num_envs worlds
            worlds += f" each, {cfgs[0]['concurrent']['members']} members in one simulation"
        gpu = cfgs[0].get("provenance", {}).get("device_name", "?")
        wall = sum(wall_clock_s(d) for d in dirs)
        paper_its = 3600 if run == "multi" else 5200
        lines.append(
            f"| {name} | {its} | {paper_its} | {worlds} | {wall / 60:.1f} min ({gpu}) | "
            f"{PAPER_DAYS[name]} days |"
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
    lines += ["", f"![training curves]({curves.name})", ""]
    notes = res / "REPORT_notes.md"  # the hand-written reading of the numbers above
    if notes.is_file():
        lines += [notes.read_text().rstrip(), ""]
    atomic_write_text(res / "REPORT.md", "\n".join(lines) + "\n")
    print(f"wrote {res / 'REPORT.md'} and {curves}")


if __name__ == "__main__":
    main()
