"""Training with randomisation: ``train.py --randomize SPEC`` draws perturbations per episode.

``SPEC`` is a preset name (:data:`PRESETS`) or a comma-separated list of EnvConfig perturbations,
each ``name=value`` (fixed) or ``name=low:high`` (drawn per episode and world), e.g.
``mass_scale=0.9:1.1,friction=0.5:1.5,action_latency=0:1``. The names and units are those of
:data:`warpfall.sim.config.PERTURBATIONS`, plus ``obs_noise_std`` and ``tilt_deg`` (a range). The
resulting settings go into the run's EnvConfig, so its ``config.json`` and checkpoints carry them
and a resumed run keeps them. Plain data: the command line reads it before torch is loaded.
"""

from __future__ import annotations

from typing import Any

from warpfall.sim.config import PERTURBATIONS, EnvConfig

PRESETS: dict[str, dict[str, Any]] = {
    "robust": {
        "mass_scale": (0.9, 1.1),
        "contact_timeconst": (0.01, 0.04),
        "contact_dampratio": (0.7, 1.3),
        "friction": (0.5, 1.5),
        "ball_damping": (0.05, 5.0),
        "action_latency": (0, 1),
        "obs_noise_std": 0.02,
        "tilt_deg": (0.5, 5.0),
        "push_speed": (0.0, 0.3),
    },
}
"""Named randomisations: ``robust`` spans the robustness table's perturbations (its 'all random'
row plus damping ratio and ball coupling)."""
KNOBS = (*PERTURBATIONS, "obs_noise_std", "tilt_deg")
RANGE_ONLY = ("tilt_deg",)


def parse_randomize(spec: str | None) -> dict[str, Any]:
    """The EnvConfig settings of ``spec`` (``{}`` for ``None``), checked by EnvConfig itself.

    Raises:
        ValueError: an unknown preset or knob, a malformed value, or a value out of its range; the
            message names it and what is accepted.
    """
    if spec is None:
        return {}
    if spec in PRESETS:
        out = dict(PRESETS[spec])
    else:
        if "=" not in spec:
            raise ValueError(
                f"--randomize {spec!r} is neither a preset ({', '.join(PRESETS)}) nor a list of "
                "name=value or name=low:high (e.g. mass_scale=0.9:1.1,action_latency=0:1)"
            )
        out = {}
        for item in spec.split(","):
            name, _, value = item.partition("=")
            name = name.strip()
            if name not in KNOBS:
                raise ValueError(f"--randomize: unknown knob {name!r}; accepted: {', '.join(KNOBS)}")
            try:
                parts = tuple(float(v) for v in value.split(":"))
            except ValueError:
                raise ValueError(f"--randomize {name}={value!r}: give a number or low:high") from None
            if name == "action_latency":
                parts = tuple(int(v) if float(v).is_integer() else v for v in parts)
            if len(parts) == 1 and name in RANGE_ONLY:
                parts = parts * 2
            if len(parts) not in (1, 2) or (len(parts) == 1 and name == "tilt_deg"):
                raise ValueError(f"--randomize {name}={value!r}: give a number or low:high")
            out[name] = parts[0] if len(parts) == 1 else parts
    try:
        EnvConfig(**out)
    except ValueError as exc:
        raise ValueError(f"--randomize: {exc}") from None
    return out


def randomize_suffix(spec: str | None) -> str:
    """Run-name suffix: ``""`` without randomisation, ``_<preset>`` or ``_randomized``."""
    if spec is None:
        return ""
    return f"_{spec}" if spec in PRESETS else "_randomized"
