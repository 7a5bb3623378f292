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
"""Named randomisations. ``robust`` is the hardware preset: the perturbations a real robot brings,
drawn per episode and world; it spans the robustness table's rows (its "all random" row plus the
damping ratio and the ball's coupling) and is what ``--randomize robust`` trains a single policy or
the ``--distill`` student with (docs/ROBUSTNESS.md). Range by range, why:

* ``mass_scale`` 0.9-1.1, each body its own draw: a CAD model's masses miss cables, covers and
  batteries by about this much, and per-body draws also move the centre of mass. The table's
  ±10 % rows cost every policy about 1 point: cheap to cover.
* ``contact_timeconst`` 0.01-0.04 s (MuJoCo's solref, the model's 0.02 s in the middle, a factor of
  2 either way): the floor's and the covers' stiffness is not known; 0.01 s, 2 x the 200 Hz physics
  step, is MuJoCo's stable minimum and doubles free fall's Mcf, 0.04 s halves it. The soft end is
  a row that costs every policy 8-15 points.
* ``contact_dampratio`` 0.7-1.3 about critical damping: how much the impact rebounds is not
  known either; the table's 0.5 moved no method, so a moderate range.
* ``friction`` 0.5-1.5 x the model's 1.0: polished floor to carpet; it changes free fall's Mcf by
  x1.17 / x0.83 and where the robot slides.
* ``ball_damping`` 0.05-5 N m s/rad: how strongly the back-driven wheels couple ball and body in a
  fall is not measured (docs/ROBOT.md): 0.05 is the model's nearly free ball, 5 the coupled one of
  the table's row that costs the untrained policies 23-93 points. Drawn uniformly, most episodes
  are well coupled (median 2.5).
* ``action_latency`` 0-1 control steps (0 or 1, even odds): at 12.5 Hz one step is 80 ms, more than
  state estimation, inference and the motor bus add on a robot, so one step bounds it; the
  costliest row for the baselines (53-57 points). The env delays by at most one step (0-2 would
  need it to hold two actions).
* ``obs_noise_std`` 0.02 in each entry's unit (rad, rad/s, quaternion, m/s, rad/s), every step:
  about an IMU's velocity noise, above encoder noise; the table tests 2.5 x that (0.05).
* ``tilt_deg`` 0.5-5 and ``push_speed`` 0-0.3 m/s: falls that start further over, or moving, as a
  push or a stumble starts them (the paper's start is 0.5-2 degrees at rest).
"""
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
