"""Variants of the simulation as :class:`EnvConfig` overrides, for timing and accuracy in one call.

A variant is written ``key=value[;key=value...]``, e.g. ``exclude_pairs=within_hand,adjacent`` or
``"njmax=160;nconmax=32"``: keys are :class:`EnvConfig` fields, a comma makes a tuple, ``none`` is
None, ``true``/``false`` booleans, numbers are numbers, anything else a string. Each is checked by
building the config (plain data), so a bad key or value is refused before torch or Warp loads.
Used by ``warpfall.study.evaluation.bench --variant`` and ``warpfall.study.evaluation.accuracy``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

from warpfall.sim.config import EnvConfig

FIXED = ("world_count", "seed", "auto_reset", "end_rule", "use_graph", "model_path")
"""Fields a variant may not set: the measurement sets them alike for the baseline and every variant."""
TUPLES = ("exclude_pairs", "tilt_deg")
"""Fields that are tuples even with one value (``exclude_pairs=within_hand``)."""


@dataclass(frozen=True)
class Variant:
    """One variant: its text (the label) and the :class:`EnvConfig` overrides it stands for."""

    label: str
    overrides: dict = field(default_factory=dict)

    def config(self, base: EnvConfig) -> EnvConfig:
        """``base`` with this variant's overrides."""
        return dataclasses.replace(base, **self.overrides)


BASELINE = Variant("baseline")


def _value(text: str):
    low = text.strip().lower()
    if low == "none":
        return None
    if low in ("true", "false"):
        return low == "true"
    for cast in (int, float):
        try:
            return cast(text)
        except ValueError:
            pass
    return text.strip()


def parse_variant(text: str) -> Variant:
    """The :class:`Variant` of ``text`` (see the module docstring); a ValueError says what is wrong."""
    names = {f.name for f in dataclasses.fields(EnvConfig)}
    overrides = {}
    for part in (p.strip() for p in text.split(";")):
        if not part:
            continue
        key, eq, raw = part.partition("=")
        key = key.strip().replace("-", "_")
        if not eq or not key:
            raise ValueError(f"variant {text!r}: {part!r} is not key=value (e.g. exclude_pairs=within_hand)")
        if key not in names:
            raise ValueError(f"variant {text!r}: {key!r} is not an EnvConfig field")
        if key in FIXED:
            raise ValueError(f"variant {text!r}: {key} is set by the measurement, not by a variant")
        if key in overrides:
            raise ValueError(f"variant {text!r}: {key} is given twice")
        values = [_value(v) for v in raw.split(",")] if "," in raw or key in TUPLES else None
        overrides[key] = tuple(v for v in values if v != "") if values is not None else _value(raw)
    if not overrides:
        raise ValueError(f"variant {text!r} sets nothing; give key=value (e.g. exclude_pairs=within_hand)")
    try:
        EnvConfig(**overrides)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"variant {text!r}: {exc}") from exc
    return Variant(text.strip(), overrides)


def parse_variants(texts: list[str] | None) -> list[Variant]:
    """:func:`parse_variant` of each text, labels unique (a repeated variant is refused)."""
    out = [parse_variant(t) for t in texts or []]
    labels = [v.label for v in out]
    if len(set(labels)) != len(labels) or BASELINE.label in labels:
        raise ValueError(f"variants must differ from each other and from {BASELINE.label!r}: {labels}")
    return out
