"""The report's learning sections (docs/LEARNING.md): the action-noise bound, the learning ablation, the
end rule on free falls, the open-loop oracle per pose beside the trained policies' ΔM, and the
oracle under the wrist limit (``oracle_wrist/oracle.json``) beside free fall.

Both read what their modules wrote (``python -m warpfall.study.evaluation.end_rule``:
``end_rule/end_rule.json``; ``python -m warpfall.study.evaluation.oracle``: ``oracle/oracle.json``) and
the per-pose CSVs of ``evaluate.py`` (``motivating/j<N>/table_iv_per_pose.csv``); a section is left
out when its file is missing.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np

from warpfall import paper
from warpfall.io import atomic_save_figure
from warpfall.study.evaluation.end_rule import short_episodes_table
from warpfall.study.evaluation.tables import fmt, pct, tdm_ci
from warpfall.study.report.runs import scalars

END_RULE_DIRS = ("end_rule", "end_rule_cpu")  # the GPU run first; the CPU one stands in without it
FULL_STUDY_EPISODES = paper.GRID_POSES * paper.EPISODES_PER_POSE  # what the end-rule criterion asks for
# §IV-D's runs with the settings from before docs/LEARNING.md (the noise-bound study's baseline)
LEGACY_MOTIVATING = "motivating_legacy"
POLICY_COLUMNS = (("single_j1", "motivating/j1"), ("single_j4", "motivating/j4"))  # method, evaluation


def end_rule_section(res: Path) -> list[str]:
    """How often each end rule's Mcf equals the Mcf of the full 5 s free fall."""
    path = next(
        (res / d / "end_rule.json" for d in END_RULE_DIRS if (res / d / "end_rule.json").is_file()), None
    )
    if path is None:
        return []
    d = json.loads(path.read_text())
    prov = d["provenance"]
    lines = [
        "",
        "## When an episode ends: the end rules on free falls",
        "",
        f"`{prov['command']}` at commit `{prov['commit'][:12]}` on {prov['device_name']}: "
        f"{d['poses']} poses x {d['episodes_per_pose']} paired free falls, each run to the 5 s limit "
        "(`time`), with training's `ground` rule and with the evaluation's `rest` rule.",
        "",
        "| end rule | Mcf = full-5 s Mcf | worst shortfall | episodes short by > 1 % | mean length [s] |",
        "|---|---:|---:|---:|---:|",
    ]
    for name, r in d["rules"].items():
        lines.append(
            f"| {name} | {100 * r['exact_fraction']:.2f} % | {100 * r['worst_shortfall']:.2f} % | "
            f"{r['off_by_1pct']} of {r['episodes']} | {r['mean_length_s']:.2f} |"
        )
    verdict = "meets" if d["accepted"] else "misses"
    short = d["poses"] * d["episodes_per_pose"] < FULL_STUDY_EPISODES
    lines += [
        "",
        f"On these episodes the `ground` rule {verdict} the learning issue's criterion (its Mcf equals "
        f"the full one on at least 99 % of the episodes, the others within 1 %)"
        + (
            f", which asks for {paper.GRID_POSES} poses x {paper.EPISODES_PER_POSE} episodes (GPU)"
            if short
            else ""
        )
        + f"; {d['faulted']} faulted episodes left out.",
    ]
    shorts = [(name, e) for name, r in d["rules"].items() for e in r.get("short_episodes", [])]
    if shorts:
        lines += ["", "The episodes a rule cut by more than 1 %:", "", *short_episodes_table(shorts)]
    return lines


def per_pose_delta(csv_path: Path, method: str) -> dict[int, float]:
    """``{pose id: ΔM}`` of ``method`` in an ``evaluate.py`` per-pose CSV (empty if the file is missing)."""
    if not csv_path.is_file():
        return {}
    with csv_path.open(newline="") as f:
        rows = list(csv.DictReader(f))
    col = f"delta[{method}]"
    if not rows or col not in rows[0]:
        return {}
    return {int(r["pose_id"]): float(r[col]) for r in rows}


def oracle_section(res: Path) -> list[str]:
    """The oracle's ΔM per pose beside the §IV-D policies' ΔM on the same poses, and what it implies."""
    path = res / "oracle" / "oracle.json"
    if not path.is_file():
        return []
    d = json.loads(path.read_text())
    prov, cfg = d["provenance"], d["config"]
    ids = [int(p) for p in d["pose_ids"]]
    oracle = dict(zip(ids, d["delta_m"], strict=True))
    policies = {m: per_pose_delta(res / e / "table_iv_per_pose.csv", m) for m, e in POLICY_COLUMNS}
    policies = {m: v for m, v in policies.items() if v}
    cell = lambda v: "" if v is None else f"{100 * v:+.1f}"  # noqa: E731
    lines = [
        "",
        "## What the arms can do at all: the open-loop oracle",
        "",
        f"`{prov['command']}` at commit `{prov['commit'][:12]}` on {prov['device_name']}: the "
        f"cross-entropy method over open-loop arm plans, {cfg['candidates']} candidates x "
        f"{cfg['episodes']} paired falls per pose and generation, {cfg['generations']} generations; "
        f"the best plan measured against free fall on {cfg['eval_episodes']} fresh paired falls. "
        "Beside it, the ΔM of §IV-D's policies on the same pose (their own evaluation's episodes).",
        "",
        "| pose | Mcf free fall [kN] | Mcf oracle [kN] | ΔM oracle (%) | "
        + " | ".join(f"ΔM {m} (%)" for m in policies)
        + " |",
        "|---:|---:|---:|---:|" + "---:|" * len(policies),
    ]
    for p, free, orc in zip(ids, d["mcf_free"], d["mcf_oracle"], strict=True):
        lines.append(
            f"| {p} | {free / 1e3:.3f} | {orc / 1e3:.3f} | {cell(oracle[p])} | "
            + " | ".join(cell(v.get(p)) for v in policies.values())
            + " |"
        )
    lines.append("")
    for m, v in policies.items():
        common = [p for p in ids if p in v]
        if not common:
            continue
        o = np.array([oracle[p] for p in common])
        q = np.array([v[p] for p in common])
        lines.append(
            f"- On the {len(common)} poses that {m} was evaluated on: mean ΔM oracle "
            f"{100 * o.mean():+.1f} %, "
            f"{m} {100 * q.mean():+.1f} %; the policy beats the open-loop oracle on "
            f"{int((q > o).sum())} of them."
        )
    return lines


def oracle_wrist_section(res: Path) -> list[str]:
    """The oracle under the wrist limit (``oracle_wrist/oracle.json``, ``--objective mcf_wrist``):
    whether an arm motion lowers the contact force and keeps the wrists within the limit, on its
    search falls and on fresh ones, beside free fall on the same fresh falls."""
    path = res / "oracle_wrist" / "oracle.json"
    if not path.is_file():
        return []
    d = json.loads(path.read_text())
    prov, cfg, summary = d["provenance"], d["config"], d["summary"]
    limit = cfg["wrist_limit"]
    within = sum(w <= limit for w in d["search_best_wrist_max"])

    def share(s: dict) -> str:
        lo, hi = s["wrist_over_2x_ci"]
        return f"{100 * s['wrist_over_2x']:.0f} [{100 * lo:.0f}, {100 * hi:.0f}]"

    lines = [
        "",
        f"### Under the wrist limit: every wrist at most {limit:g}x its rating",
        "",
        f"`{prov['command']}` at commit `{prov['commit'][:12]}` on {prov['device_name']}: the same "
        f"search ({cfg['candidates']} candidates x {cfg['episodes']} paired falls, "
        f"{cfg['generations']} generations) among plans that keep both wrists within {limit:g}x their "
        f"rating in every search fall; measured on {cfg['eval_episodes']} fresh paired falls per pose.",
        "",
        "| | mean Mcf [kN] | mean ΔM (%) | falls with a wrist over 2x (%) [95 % CI over poses] | "
        "median wrist peak / rating |",
        "|---|---:|---:|---:|---:|",
    ]
    for name, s in (("free fall", summary["free"]), ("oracle", summary["oracle"])):
        lines.append(
            f"| {name} | {s['mean_mcf'] / 1e3:.3f} | {100 * s['mean_delta_m']:+.1f} | {share(s)} | "
            f"{s['wrist_median']:.2f} |"
        )
    lines += [
        "",
        f"- The search found a plan within the limit in all its falls on {within} of "
        f"{len(d['pose_ids'])} poses; on fresh falls those plans put a wrist over 2x in "
        f"{100 * summary['oracle']['wrist_over_2x']:.0f} % of them, free fall in "
        f"{100 * summary['free']['wrist_over_2x']:.0f} % (`oracle_wrist/oracle.md` has every pose).",
    ]
    return lines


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
    bound: (label, run directory, colour, line style) of those present (which runs: docs/LEARNING.md)."""
    unbounded_single = res / "noise_bound" / "single_unbounded_208"
    cands = [
        ("unbounded, §IV-D run", runs / LEGACY_MOTIVATING / "single_j4", "tab:brown", "-"),
        ("unbounded, 12-13 Table IV's single (policy of it. 160)", unbounded_single, "tab:orange", "--"),
        ("σ ≤ 1, 179 its", res / "noise_bound" / "capped_j4", "tab:cyan", "-"),
        ("σ ≤ 1, Table IV budget", res / "noise_bound" / "single_208", "tab:blue", "--"),
    ]
    return [c for c in cands if (c[1] / "config.json").is_file()]


def noise_bound_section(runs: Path, res: Path) -> list[str]:
    """The single policy with all four joints random, without (the §IV-D run under ``runs`` and
    the unbounded Table IV single baseline) and with the σ bound (``res/noise_bound/capped_j4`` and
    ``res/noise_bound/single_208``), and the evaluations ``res/noise_bound/<NOISE_BOUND_EVALS>``;
    writes ``res/noise_bound.png`` (Mcf, σ and learning rate against the iteration).
    """
    present = noise_bound_runs(runs, res)
    if not any("σ ≤ 1" in label for label, *_ in present):
        return []
    tags = ("Episode/mcf", "Policy/mean_std", "Policy/lr")
    from matplotlib.figure import Figure  # here: the text sections need no matplotlib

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
                f"| {pname} | {pct(r['TdM'])} {tdm_ci(r)} | {pct(r['TS'], '.1f')} | "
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
        from matplotlib.figure import Figure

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
                    f"{r['num_poses']} poses x {meta['episodes']} | {pct(r['TdM'])} {tdm_ci(r)} | "
                    f"{pct(r['TS'], '.1f')}"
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
        "all together (`default`, today's defaults), on §IV-D's scenarios "
        "(warpfall/study/training/variants.py).",
        *lines,
    ]
