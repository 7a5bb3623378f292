"""The budget curves' x axes and files: environment samples and GPU seconds of each evaluated
point (:func:`add_axes`), ``curves.md`` (:func:`curves_markdown`), ``curves.png``
(:func:`curves_figure`) and ``curves.json`` (:func:`write_curves`).

A point is a method's policy after ``n`` of its iterations (a snapshot or the final policy file):

* **environment samples** = ``n`` x worlds x steps per iteration (x data-parallel ranks), from the
  run config its policy file carries (``train_args.num_envs``, ``train.ppo.num_steps_per_env``,
  ``world_size``); the multi-policy's members are summed, all 12 of them;
* **GPU seconds** = the sum of the run's logged time over its first ``n`` iterations
  (``Perf/collection_s + Perf/learning_s`` in its TensorBoard events under
  ``results/training_runs/<run>/``, every lease's file): the collection and the update, not the
  process starts or the checkpoints. A run of a shared simulation logs its share of the collection
  (1/K), so the members' sum counts their one simulation once, and each baseline of
  ``train.py --baselines`` is charged a third of theirs. Where some iterations were not logged,
  the mean of the logged ones stands in for them and the value is marked estimated; where a run
  has no record (a device call that did not carry them), it is n/a: ``--replot`` here fills it in.

Plain numpy and matplotlib (no torch, no simulator), so that a replot is quick.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from warpfall.io import atomic_save_figure, atomic_write_text

PERF_TAGS = ("Perf/collection_s", "Perf/learning_s")
COLORS = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown")


def samples_per_iteration(run_config: dict[str, Any]) -> int:
    """Environment steps one iteration of a run collects: worlds x steps per world (x ranks)."""
    worlds = int(run_config["train_args"]["num_envs"])
    steps = int(run_config["train"]["ppo"]["num_steps_per_env"])
    return worlds * steps * int(run_config.get("world_size", 1))


def logged_seconds(run_dir: Path) -> dict[int, float] | None:
    """``{iteration: seconds}`` logged by a run (collection share + update), the last value of each
    step where a resumed lease logged it again; None where the folder has no events with them."""
    run_dir = Path(run_dir)
    if not any(run_dir.glob("events.out.tfevents.*")):
        return None
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(str(run_dir), size_guidance={"scalars": 0})
    acc.Reload()
    if not all(t in acc.Tags()["scalars"] for t in PERF_TAGS):
        return None
    per_tag = [{e.step: e.value for e in acc.Scalars(t)} for t in PERF_TAGS]
    steps = set(per_tag[0]) & set(per_tag[1])
    return {s: per_tag[0][s] + per_tag[1][s] for s in sorted(steps)}


def gpu_seconds(
    runs: list[str], iterations: int, training_runs: Path, cache: dict[str, Any] | None = None
) -> tuple[float | None, str]:
    """The runs' summed seconds over their first ``iterations`` iterations and how it was found:
    ``"measured"``, ``"estimated: <k> of <n> iterations logged"`` or why it is missing."""
    cache = {} if cache is None else cache
    total, logged = 0.0, 0
    for run in runs:
        if run not in cache:
            cache[run] = logged_seconds(Path(training_runs) / run)
        per_it = cache[run]
        if per_it is None:
            return None, f"no training record {Path(training_runs) / run}"
        have = [v for s, v in per_it.items() if s < iterations]
        if not have:
            return None, f"{run}: none of its first {iterations} iterations logged"
        logged += len(have)
        total += float(np.mean(have)) * iterations if len(have) < iterations else float(np.sum(have))
    want = iterations * len(runs)
    return total, "measured" if logged == want else f"estimated: {logged} of {want} iterations logged"


def add_axes(doc: dict[str, Any], training_runs: Path) -> dict[str, Any]:
    """Fill every point's ``env_samples`` and ``gpu_s`` (with ``gpu_s_source``) of a curves
    document from its recorded samples per iteration and the training records ``training_runs``."""
    cache: dict[str, Any] = {}
    doc["training_runs"] = str(training_runs)
    for method in doc["methods"].values():
        method["devices"] = training_devices(method["runs"], training_runs)
        for p in method["points"]:
            done = p["iteration"] + 1
            p["env_samples"] = done * int(p["samples_per_iteration"])
            p["gpu_s"], p["gpu_s_source"] = gpu_seconds(method["runs"], done, training_runs, cache)
    return doc


def training_devices(runs: list[str], training_runs: Path) -> list[str]:
    """The devices the runs were trained on (their records' ``config.json``: the start and every
    resume), in order of first use; GPU seconds of different cards do not compare."""
    seen: dict[str, None] = {}
    for run in runs:
        path = Path(training_runs) / run / "config.json"
        if not path.is_file():
            continue
        record = json.loads(path.read_text())
        for prov in [record.get("provenance") or {}, *record.get("resumes", [])]:
            if prov.get("device_name"):
                seen.setdefault(str(prov["device_name"]), None)
    return list(seen)


# ---------------------------------------------------------------------------- text


def _samples(n: int) -> str:
    return f"{n / 1e6:.1f} M"


def _seconds(p: dict[str, Any]) -> str:
    if p.get("gpu_s") is None:
        return "n/a"
    return f"{p['gpu_s']:.0f}" + (" (est.)" if p["gpu_s_source"] != "measured" else "")


def _pct(v: float | None) -> str:
    return "n/a" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{100 * v:+.2f}"


def curves_markdown(doc: dict[str, Any]) -> str:
    """The table (method, fraction, iteration, environment samples, GPU seconds, TΔM with its 95 %
    interval, episodes per pose) and the notes: missing snapshots, where the axes come from."""
    lines = [
        f"TΔM of each Table IV method at fractions of its training budget, on {doc['poses']} grid pose(s) "
        f"(seed {doc['seed']}); episodes per pose: {doc['episodes']} for the snapshots, "
        f"{doc['final_episodes']} for the final policies, each against free fall at the same count. "
        "95 % CI: percentile bootstrap over poses. Iteration: of the checkpoint (iterations done = it + 1).",
        "",
        "| method | fraction | iteration | env samples | GPU s | TΔM (%) [95 % CI] | episodes |",
        "|---|---:|---:|---:|---:|---|---:|",
    ]
    notes = []
    for name, m in doc["methods"].items():
        for p in m["points"]:
            tdm = f"{_pct(p['TdM'])} [{_pct(p['TdM_ci_low'])}, {_pct(p['TdM_ci_high'])}]"
            lines.append(
                f"| {name} | {100 * p['fraction']:.0f} % | {p['iteration']} of {m['iterations']} | "
                f"{_samples(p['env_samples'])} | {_seconds(p)} | {tdm} | {p['episodes']} |"
            )
        for missing in m["missing"]:
            notes.append(f"- {name}: {missing}")
        sources = sorted({p["gpu_s_source"] for p in m["points"] if p["gpu_s_source"] != "measured"})
        notes += [f"- {name}: GPU seconds {s}" for s in sources]
        if m.get("devices"):
            notes.append(f"- {name}: trained on {', '.join(m['devices'])}")
    lines.append("")
    lines.append(
        "Environment samples: iterations x worlds x steps per iteration from each run's config (the "
        "multi-policy: its members summed). GPU seconds: the logged collection and update time of "
        f"those iterations in {doc.get('training_runs', 'the training records')} (a shared "
        "simulation's collection split among its runs; the members' sum counts theirs once)."
    )
    if notes:
        lines += ["", "Notes:", *notes]
    return "\n".join(lines) + "\n"


# ---------------------------------------------------------------------------- figure


def curves_figure(doc: dict[str, Any]) -> Figure:
    """TΔM against environment samples (left) and GPU seconds (right), one line per method, the 95 %
    intervals as error bars; a final policy evaluated with more episodes is a square."""
    fig = Figure(figsize=(11.5, 4.6), layout="constrained")
    axes = fig.subplots(1, 2, sharey=True)
    for i, (name, m) in enumerate(doc["methods"].items()):
        color = COLORS[i % len(COLORS)]
        pts = m["points"]
        for ax, key, scale in ((axes[0], "env_samples", 1e6), (axes[1], "gpu_s", 1.0)):
            shown = [p for p in pts if p.get(key) is not None]
            if not shown:
                continue
            x = np.array([p[key] / scale for p in shown])
            y = np.array([100 * p["TdM"] for p in shown])
            low = np.array([100 * _or(p["TdM_ci_low"], p["TdM"]) for p in shown])
            high = np.array([100 * _or(p["TdM_ci_high"], p["TdM"]) for p in shown])
            err = np.stack([y - low, high - y], axis=1)
            ax.plot(x, y, "-", color=color, alpha=0.6, label=m.get("label", name))
            for j, p in enumerate(shown):
                marker = "s" if p["episodes"] != doc["episodes"] else "o"
                ax.errorbar(x[j], y[j], yerr=err[j][:, None], fmt=marker, color=color, capsize=3, ms=5)
                ax.annotate(
                    f"{100 * p['fraction']:.0f}%",
                    (x[j], y[j]),
                    textcoords="offset points",
                    xytext=(4, 4),
                    fontsize=7,
                    color=color,
                )
    for ax in axes:
        ax.axhline(0.0, color="0.5", lw=0.8, ls=":")
        ax.set_xlim(left=0.0)
        ax.grid(alpha=0.3)
    axes[0].set_xlabel("environment samples [millions]")
    axes[1].set_xlabel("GPU seconds (logged collection + update)")
    axes[0].set_ylabel("TΔM (%)")
    axes[0].legend(fontsize=8, loc="best")
    square = f" (squares: final policies at {doc['final_episodes']} episodes per pose)"
    fig.suptitle(
        f"TΔM at fractions of each budget: {doc['poses']} pose(s), {doc['episodes']} episode(s) per pose, "
        f"95 % CI{square if doc['final_episodes'] != doc['episodes'] else ''}",
        fontsize=10,
    )
    return fig


def _or(value: float | None, default: float) -> float:
    return default if value is None else value


def write_curves(out: Path, doc: dict[str, Any]) -> dict[str, Path]:
    """``curves.json``, ``curves.md`` and ``curves.png`` in ``out``, each atomically."""
    out = Path(out)
    return {
        "json": atomic_write_text(out / "curves.json", json.dumps(doc, indent=1, allow_nan=False) + "\n"),
        "md": atomic_write_text(out / "curves.md", curves_markdown(doc)),
        "png": atomic_save_figure(curves_figure(doc), out / "curves.png", dpi=110),
    }
