"""``census.md``: the tables of :mod:`warpfall.study.evaluation.census`'s JSON record, action kinds
side by side, and :func:`added`, what the moving kinds add to the still one."""

from __future__ import annotations

STAT_CELL = ("mean", "p50", "p90", "p99", "max")


def _cell(d: dict) -> str:
    return " / ".join(f"{d[s]:.1f}" if s == "mean" else f"{d[s]:g}" for s in STAT_CELL)


def _table(header: list[str], rows: list[list[str]]) -> list[str]:
    lines = [
        "| " + " | ".join(header) + " |",
        "|" + "|".join("---" if i == 0 else "---:" for i in range(len(header))) + "|",
    ]
    return lines + ["| " + " | ".join(r) + " |" for r in rows]


def _num(v, fmt: str = "{:+.2f}") -> str:
    return "-" if v is None else fmt.format(v)


def added(kinds: dict) -> dict:
    """Per moving kind, what it adds to ``still``: differences of the headline figures."""
    if "still" not in kinds:
        return {}
    base = kinds["still"]

    def heads(k: dict) -> dict:
        h = {f"rows_{s}": k["rows"]["total"][s] for s in ("mean", "p99", "max")}
        h |= {f"contacts_{s}": k["contacts"]["total"][s] for s in ("mean", "p99", "max")}
        h["rows_limit_joint_mean"] = k["rows"]["limit_joint"]["mean"]
        h["rows_contact_self_mean"] = k["rows"]["contact_self"]["mean"]
        h["iterations_mean"] = k["solver_iterations"]["mean"]
        h["iterations_max"] = k["solver_iterations"]["max"]
        h["step_s"] = k["step_s"]
        h["kernel_ms"] = k["profile"]["kernel_ms"] if k["profile"] else None
        return h

    b = heads(base)
    out = {}
    for name, k in kinds.items():
        if name != "still":
            h = heads(k)
            out[name] = {key: None if h[key] is None or b[key] is None else h[key] - b[key] for key in h}
    return out


def census_markdown(result: dict, top_pairs: int = 15, top_kernels: int = 25) -> str:
    """The census report: rows, contacts, iterations, the largest world, step times, what moving
    arms add, contacts by body pair and, where measured, the per-kernel profile."""
    cfg, prov, kinds = result["config"], result["provenance"], result["kinds"]
    names = list(kinds)
    every = "each substep" if cfg["substeps"] else "the last substep"
    out = [
        "# Census: what moving arms add",
        "",
        f"{prov['device']} ({prov['device_name']}), commit `{prov['commit']}`, {prov['date_utc']}. "
        f"`{prov['command']}`",
        "",
        f"{cfg['worlds']} worlds (the evaluation's grid episodes), {cfg['steps']} sampled control steps "
        f"per action kind, every {cfg['every']} control steps from the start (read after {every}); "
        f"capacity njmax {cfg['njmax']} rows per world (EnvConfig {cfg['njmax_config']}), naconmax "
        f"{cfg['naconmax']} contacts of all worlds (EnvConfig nconmax {cfg['nconmax_config']}). "
        "Cells: mean / p50 / p90 / p99 / max over world-samples.",
        "",
        "## Constraint rows per world",
        "",
    ]
    first = kinds[names[0]]
    row_keys = ["total"] + [
        k for k in first["rows"] if k != "total" and any(kinds[n]["rows"][k]["max"] > 0 for n in names)
    ]
    out += _table(["rows", *names], [[k, *(_cell(kinds[n]["rows"][k]) for n in names)] for k in row_keys])
    out += ["", "## Contacts per world (records; solved: with rows; apart: detected at a distance > 0)", ""]
    ckeys = [
        k
        for k in first["contacts"]
        if k in ("total", "solved") or any(kinds[n]["contacts"][k]["max"] > 0 for n in names)
    ]
    out += _table(
        ["contacts", *names], [[k, *(_cell(kinds[n]["contacts"][k]) for n in names)] for k in ckeys]
    )
    out += ["", "## Solver (Newton) iterations per world", ""]
    out += _table(
        ["iterations", *names], [["per solve", *(_cell(kinds[n]["solver_iterations"]) for n in names)]]
    )
    out += ["", "## The largest world against the buffers", ""]
    lw = [
        [
            n,
            str(kinds[n]["largest_world"]["rows"]),
            f"{100 * kinds[n]['largest_world']['rows_of_njmax']:.0f} %",
            f"{kinds[n]['largest_world']['rows_mean_of_sample_max']:.1f}",
            str(kinds[n]["largest_world"]["contacts"]),
            str(kinds[n]["largest_world"]["contacts_all_worlds"]),
            f"{100 * kinds[n]['largest_world']['contacts_of_naconmax']:.1f} %",
        ]
        for n in names
    ]
    out += _table(
        [
            "kind",
            "max rows",
            "of njmax",
            "mean of each sample's max",
            "max contacts",
            "max nacon",
            "of naconmax",
        ],
        lw,
    )
    out += ["", "## Step time (the unsampled control steps, median)", ""]
    st = [
        [
            n,
            _num(kinds[n]["step_s"] and 1000 * kinds[n]["step_s"], "{:.2f}"),
            _num(kinds[n]["world_steps_per_s"], "{:,.0f}"),
            kinds[n]["step_mode"],
        ]
        for n in names
    ]
    out += _table(["kind", "ms per control step", "world-steps/s", "mode"], st)
    out += _phase_table(kinds, names)
    if result.get("added"):
        out += ["", "## What moving arms add (minus still)", ""]
        keys = list(next(iter(result["added"].values())))
        out += _table(
            ["figure", *result["added"]],
            [[k, *(_num(result["added"][n][k], "{:+.4g}") for n in result["added"])] for k in keys],
        )
    out += ["", "## Contacts by body pair (records per world, mean; max in one world)", ""]
    pairs: dict[str, dict] = {}
    for n in names:
        for p in kinds[n]["pairs"]:
            pairs.setdefault(p["pair"], {"class": p["class"]})[n] = p
    ranked = sorted(pairs.items(), key=lambda x: -max(x[1][n]["per_world"] for n in names if n in x[1]))
    prow = [
        [
            name,
            v["class"],
            *(f"{v[n]['per_world']:.3f} ({v[n]['max_in_world']})" if n in v else "-" for n in names),
        ]
        for name, v in ranked[:top_pairs]
    ]
    out += _table(["pair", "class", *names], prow)
    if len(ranked) > top_pairs:
        out += ["", f"{len(ranked) - top_pairs} more pairs in census.json."]
    out += ["", "## Kernel profile of one eager control step", ""]
    profiled = [n for n in names if kinds[n]["profile"]]
    if not profiled:
        out += [result.get("profile_note", "not profiled (--no-profile)")]
        return "\n".join(out) + "\n"
    out += _table(
        ["kind", "kernel ms per control step", "launches"],
        [
            [n, f"{kinds[n]['profile']['kernel_ms']:.2f}", str(kinds[n]["profile"]["launches"])]
            for n in profiled
        ],
    )
    ms: dict[str, dict[str, tuple[float, int]]] = {}
    for n in profiled:
        for k in kinds[n]["profile"]["kernels"]:
            ms.setdefault(k["name"], {})[n] = (k["ms"], k["launches"])
    order = sorted(ms, key=lambda k: -max(v[0] for v in ms[k].values()))[:top_kernels]
    krows = [
        [f"`{k}`", *(f"{ms[k][n][0]:.3f} ({ms[k][n][1]})" if n in ms[k] else "-" for n in profiled)]
        for k in order
    ]
    out += ["", "ms (launches) per control step, kernels ranked by their largest time:", ""]
    out += _table(["kernel", *profiled], krows)
    return "\n".join(out) + "\n"


def _phase_table(kinds: dict, names: list[str]) -> list[str]:
    """Step time by phase of the fall: per sample, the median ms of the timed control steps just
    before it, with the mean contacts there (where the census recorded them)."""
    series = {n: [e for e in kinds[n]["series"] if e.get("step_ms") is not None] for n in names}
    times = sorted({e["t"] for n in names for e in series[n]})
    if not times:
        return []
    at = {n: {e["t"]: e for e in series[n]} for n in names}
    cell = lambda e: "" if e is None else f"{e['step_ms']:.2f} ({e['contacts_mean']:.1f})"  # noqa: E731
    rows = [[f"{t:.2f}", *(cell(at[n].get(t)) for n in names)] for t in times]
    return [
        "",
        "## Step time by phase (median ms of the timed steps before each sample; mean contacts)",
        "",
        *_table(["t (s)", *names], rows),
    ]
