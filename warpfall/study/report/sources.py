"""Whether the report's tables are of the committed policies.

Every evaluation records the SHA-256 of the policy files it ran (``sources_sha256`` in its
``.meta.json``, aligned with ``sources``). A study lease that finishes a run replaces its policy
under ``policies/`` (docs/BUDGET.md), so a table can outlive the files it was made with; the
report names every such table at its top instead of letting a retrained policy stand beside an
older one's numbers.
"""

from __future__ import annotations

import json
from pathlib import Path

from warpfall.io import file_sha256


def shown(res: Path, path: Path) -> str:
    """``path`` as the report names it: under the results folder's own name (``results/...``), not
    where the script was pointed, so that the report reads the same from any checkout."""
    return str(Path(Path(res).name) / Path(path).relative_to(res))


# the `evaluate` stage's tables (scripts/gpu_train.sh): the paper's Tables IV and III and §IV-D
PAPER_TABLES = (
    ("Table IV", "table_iv.meta.json"),
    ("Table III, large", "table_iii_large.meta.json"),
    ("Table III, medium", "table_iii_medium.meta.json"),
    ("Table III, small", "table_iii_small.meta.json"),
    # §IV-D's rows ran a run's checkpoint so far, which has no committed twin (report.motivating_section
    # compares its iterations instead); an evaluation of policies/motivating/ is compared here
    ("§IV-D, one joint", "motivating/j1/table_iv.meta.json"),
    ("§IV-D, four joints", "motivating/j4/table_iv.meta.json"),
)
# the report's tables that name committed policy files, in the report's order
TABLES = PAPER_TABLES + (
    ("asymmetric poses", "table_asym.meta.json"),
    ("robustness", "robustness/robustness.json"),
)


def committed_path(source: str, policies: Path) -> Path | None:
    """The file under ``policies`` that an evaluated source names: the part of its path after the
    last ``policies`` folder (``runs/policies/multi/cluster_0.pt`` -> ``policies/multi/cluster_0.pt``
    on the device's layout); None for a source outside any policies folder (a run's checkpoint)."""
    parts = Path(source).parts
    if "policies" not in parts[:-1]:
        return None
    last = max(i for i, p in enumerate(parts[:-1]) if p == "policies")
    return policies.joinpath(*parts[last + 1 :])


def replaced_sources(meta: dict, policies: Path) -> dict[str, list[str]]:
    """{method: names of its committed files that differ from the evaluated ones} for ``meta``.

    Only files that exist under ``policies`` and whose evaluated hash is recorded are compared; a
    meta without ``sources_sha256`` (written before it was recorded) is not checked."""
    recorded = meta.get("sources_sha256") or {}
    out: dict[str, list[str]] = {}
    for name, sources in meta.get("sources", {}).items():
        digests = recorded.get(name) or []
        replaced = []
        for source, digest in zip(sources, digests, strict=False):
            path = committed_path(source, policies)
            if digest is None or path is None or not path.is_file():
                continue
            if file_sha256(path) != digest:
                replaced.append(str(Path(policies.name) / path.relative_to(policies)))
        if replaced:
            out[name] = replaced
    return out


def short_list(files: list[str]) -> str:
    """``policies/multi/cluster_0.pt ... cluster_11.pt (12 files)`` for many files, all of them for few."""
    if len(files) <= 2:
        return ", ".join(f"`{f}`" for f in files)
    return f"`{files[0]}` ... `{Path(files[-1]).name}` ({len(files)} files)"


def replaced_policies_section(res: Path, policies: Path) -> list[str]:
    """The report's list of tables made with policy files that the committed ones have replaced;
    ``[]`` when every checked table is of the committed policies."""
    rows = []
    for label, rel in TABLES:
        path = res / rel
        if not path.is_file():
            continue
        for name, files in replaced_sources(json.loads(path.read_text()), policies).items():
            rows.append(f"| {label} | {name} | {short_list(files)} |")
    if not rows:
        return []
    return [
        "",
        "## Tables of replaced policies",
        "",
        "These tables were made with policy files that have since been replaced under `policies/` "
        "(the file's SHA-256 is not the one the evaluation recorded), so their rows below are of the "
        "earlier policies, not of the committed ones. Evaluate the committed policies again to "
        "update them (`bash scripts/gpu_train.sh <commit> evaluate 20`, docs/BUDGET.md).",
        "",
        "| table | method | replaced files |",
        "|---|---|---|",
        *rows,
    ]
