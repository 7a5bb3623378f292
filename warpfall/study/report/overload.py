"""The report's damage section: what the damage measure counts, and the joint overload table."""

from __future__ import annotations

from pathlib import Path

from warpfall.study.evaluation.overload import format_overload_table, read_overload_json
from warpfall.study.report.sources import shown

DAMAGE_COUNTS = (
    "What the damage counts. TΔM, TS and the Mcf columns compare the largest vertical ground-contact "
    "force on any body but the ball (paper §III-C). The reward's joint term r_ej counts the torque "
    "each actuated joint carries about its axis: drive + end stop + friction loss (the paper's total "
    "joint force; before it, the drive torque alone, which the model clamps at the effort limit). "
    "The overload table below is beyond the paper: each episode's peak |torque| of every arm joint "
    "and passive finger over its rating. Not counted: loads on a joint's other axes (bending of "
    "bearings and links), contact between the robot's own bodies, the ball's ground contact, and how "
    "long a load lasts."
)


def overload_section(res: Path, legacy: Path | None = None) -> list[str]:
    """``res/table_iv_overload.json`` as a table under :data:`DAMAGE_COUNTS`, with ``legacy``'s (the
    same table of earlier policies) below it when given and present; a line saying it is missing
    otherwise."""
    lines = ["", "## Damage beyond the paper: joint overload", "", DAMAGE_COUNTS, ""]
    path = Path(res) / "table_iv_overload.json"
    if not path.is_file():
        return [*lines, "Not evaluated yet: `evaluate.py --all-poses` writes `table_iv_overload.*`."]
    now = read_overload_json(path)
    lines.append(format_overload_table(now).rstrip())
    if legacy is not None and Path(legacy).is_file():
        before = read_overload_json(legacy)
        lines += ["", f"The same measure for the earlier policies (`{shown(res, legacy)}`):", ""]
        lines.append(format_overload_table(before).rstrip())
        lines += catch_change_lines(now, before)
    return lines


def _top_body(row: dict) -> str:
    bodies = row.get("impact_bodies") or {}
    if not bodies:
        return "n/a"
    body, share = next(iter(bodies.items()))
    return f"{body} {100 * share:.0f} %"


def catch_change_lines(now: dict, before: dict) -> list[str]:
    """Markdown lines: how the catch changed, per pass that both summaries hold: the share of
    episodes with a wrist over 2x its rating and the most frequent impact body, before and now."""
    common = [name for name in now if name in before]
    if not common:
        return []
    lines = [
        "",
        "How the catch changed (the earlier policies, trained with the drive torque alone, against "
        "today's, both under today's measure): wrist over 2x its rating (share of episodes) and the "
        "body that most often takes the largest contact force.",
        "",
        "| Pass | wrist > 2x, before | wrist > 2x, now | impact body, before | impact body, now |",
        "|---|---:|---:|---|---|",
    ]
    for name in common:
        w0, w1 = (r["groups"]["wrist"]["over_2x"] for r in (before[name], now[name]))
        lines.append(
            f"| {name} | {100 * w0:.1f} % | {100 * w1:.1f} % | {_top_body(before[name])} | "
            f"{_top_body(now[name])} |"
        )
    return lines
