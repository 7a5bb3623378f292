"""Regimes of the clustering study: fixed EnvConfig conditions in which the fall may be harder to
catch with one motion, each with its own free-fall study, clustering, policies and Table IV.

    python -m warpfall.study.regimes list                      # the regimes and their settings
    python -m warpfall.study.regimes measure --policy policies/single.pt --out runs/regimes/measure

``measure`` is a CPU screening tool (:mod:`warpfall.study.evaluation.regime_measure`,
docs/REGIMES.md). ``--regime NAME`` on ``python -m warpfall.study.freefall``, ``train.py`` and
``evaluate.py`` runs the study in a regime; its results live in ``results/regimes/<name>/``
(freefall.csv, clusters.json, table_iv.*), its training runs in ``runs/regimes/<name>/``.

Plain data (no Warp, no torch): the command lines check a regime name before anything loads.
Nothing under :mod:`warpfall.sim` imports it: a regime is a study's choice, not the simulator's.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from warpfall import paths


@dataclass(frozen=True)
class Regime:
    """A named, fixed set of EnvConfig overrides and what they stand for physically."""

    name: str
    description: str
    overrides: dict[str, Any] = field(default_factory=dict)


PUSH_SPEED = 1.0  # [m/s]
"""The ``push`` regime's initial speed: a firm shove or a stumble at walking pace, 3x the
robustness table's 0.3 m/s row (PERTURBATIONS allows 0-5 m/s), towards a random azimuth."""

REGIMES: dict[str, Regime] = {
    r.name: r
    for r in (
        Regime("nominal", "the model as it is: the paper's fall from a small tilt at rest"),
        Regime(
            "coupled_ball",
            "the back-driven wheels couple ball and body: ball damping 5 N m s/rad (model: 0.05)",
            {"ball_damping": 5.0},
        ),
        Regime(
            "weak_arms",
            "weaker arm motors: every arm joint's drive clamped at half its effort limit (ratings kept)",
            {"effort_scale": 0.5},
        ),
        Regime(
            "push",
            f"free fall from a push: the whole robot starts at {PUSH_SPEED:g} m/s towards a random azimuth",
            {"push_speed": PUSH_SPEED},
        ),
    )
}
"""The regimes, ``nominal`` first (the reference every other is compared with)."""
NOMINAL = "nominal"
RESULTS = paths.RESULTS / "regimes"
RUNS = paths.RUNS / "regimes"


def check_regime(name: str, flag: str = "--regime") -> Regime:
    """The regime called ``name``, or a ValueError naming the value, the accepted names and the fix."""
    if name not in REGIMES:
        raise ValueError(
            f"{flag} {name!r} is not a regime; accepted: {', '.join(REGIMES)} "
            "(`python -m warpfall.study.regimes list` shows their settings)"
        )
    return REGIMES[name]


def overrides(name: str | None) -> dict[str, Any]:
    """The EnvConfig overrides of regime ``name`` (``None``: none, the nominal model)."""
    return {} if name is None else dict(check_regime(name).overrides)


def results_dir(name: str) -> Path:
    """``results/regimes/<name>``: the regime's free-fall study, clustering and Table IV."""
    return RESULTS / check_regime(name).name


def runs_dir(name: str) -> Path:
    """``runs/regimes/<name>``: the regime's training runs, one folder per method name."""
    return RUNS / check_regime(name).name


def clustering_file(name: str) -> Path:
    return results_dir(name) / "clusters.json"


def freefall_csv(name: str) -> Path:
    return results_dir(name) / "freefall.csv"


def make_clustering_hint(name: str) -> str:
    """The commands that make regime ``name``'s clustering file."""
    return (
        f"make it with `python -m warpfall.study.freefall --regime {name}` (the free-fall study) and "
        f"then `python -m warpfall.study.freefall --regime {name} --cluster`"
    )


def check_clustering_exists(name: str, path: Path) -> None:
    """A FileNotFoundError naming the commands that make ``path``, regime ``name``'s clustering."""
    if not Path(path).is_file():
        raise FileNotFoundError(
            f"no clustering file {path} for regime {name!r}; {make_clustering_hint(name)}"
        )


def policy_regime(run_config: dict | None) -> str | None:
    """The regime a policy file's stored run config was trained in: ``train_args.regime``,
    ``nominal`` for a run of train.py without one, ``None`` where the file records no run."""
    if not run_config or "train_args" not in run_config:
        return None
    return run_config["train_args"].get("regime") or NOMINAL


def regime_mismatch(run_config: dict | None, asked: str | None) -> str | None:
    """Why a policy trained with ``run_config`` must not be evaluated in regime ``asked`` (``None``:
    nominal), or ``None`` where it may: its recorded regime differs, or its stored EnvConfig
    differs from a recorded regime's overrides. Files without a run record are accepted."""
    trained = policy_regime(run_config)
    want = asked or NOMINAL
    if trained is None:
        return None
    if trained != want:
        return f"it was trained in regime {trained!r}, not {want!r}"
    env = run_config.get("env") or {}
    for key, value in REGIMES[want].overrides.items():
        if key in env and env[key] != value:
            return f"its stored env has {key}={env[key]!r}, regime {want!r} sets {value!r}"
    return None


def list_lines() -> list[str]:
    return [f"{r.name}: {r.overrides or 'no override'} - {r.description}" for r in REGIMES.values()]


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["list"]:
        print("\n".join(list_lines()))
        return 0
    if argv[:1] == ["measure"]:
        from warpfall.study.evaluation.regime_measure import main as measure

        return measure(argv[1:])
    print(
        f"usage: python -m warpfall.study.regimes {{list,measure}} ... (got {' '.join(argv) or 'nothing'}); "
        "`measure --help` for its flags",
        file=sys.stderr,
    )
    return 2


if __name__ == "__main__":
    sys.exit(main())
