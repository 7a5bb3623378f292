"""What ``evaluate.py`` is asked to do: :class:`EvalArgs`, its command line typed, and the checks of
values that no device makes right (:func:`check_values`).

Plain data (no torch, no Warp): ``evaluate.py`` builds the arguments once from its parsed flags
(:meth:`EvalArgs.from_namespace`) and checks them before the simulator loads;
:func:`warpfall.study.evaluation.cli.run` does the work.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from pathlib import Path

from warpfall import paths

CPU_BATCH_WORLDS, GPU_BATCH_WORLDS = 64, 12500
"""``--batch-worlds``' defaults."""


@dataclass
class EvalArgs:
    """``evaluate.py``'s arguments. One of ``all_poses`` (Table IV), ``cluster_groups`` (Table III),
    ``asymmetric`` (that many asymmetric samples) and ``replot_heatmap`` (per-pose CSV files) says
    what to do. ``None`` fields take the device's default in :func:`~warpfall.study.evaluation.cli.run`:
    ``episodes`` 20 (1 on the CPU), ``poses`` all (a sample on the CPU), ``batch_worlds``
    :data:`GPU_BATCH_WORLDS` (:data:`CPU_BATCH_WORLDS`), ``out`` ``runs/results/`` (``results/cpu/``).
    ``method`` holds ``NAME=PATH`` specs that replace the committed policies under ``policies``.
    ``regime`` (:mod:`warpfall.study.regimes`) evaluates under that regime's EnvConfig, with
    ``clustering`` defaulting to ``results/regimes/<regime>/clusters.json`` (else
    ``results/clusters.json``) and ``out`` to ``results/regimes/<regime>/`` (the CPU's under
    ``results/cpu/``); a policy trained in another regime is refused."""

    all_poses: bool = False
    cluster_groups: bool = False
    asymmetric: int | None = None
    replot_heatmap: tuple[Path, ...] = ()
    method: tuple[str, ...] = ()
    policies: Path = paths.POLICIES
    clustering: Path | None = None
    episodes: int | None = None
    poses: tuple[int, ...] | None = None
    device: str | None = None
    seed: int = 0
    batch_worlds: int | None = None
    out: Path | None = None
    json: Path | None = None
    overwrite: bool = False
    no_progress: bool = False
    regime: str | None = None

    def __post_init__(self) -> None:
        self.replot_heatmap = tuple(Path(p) for p in self.replot_heatmap or ())
        self.method = tuple(self.method or ())
        if self.poses is not None:  # an empty --poses stays empty: check_values refuses it
            self.poses = tuple(int(p) for p in self.poses)
        for name in ("policies", "clustering", "out", "json"):
            value = getattr(self, name)
            if value is not None:
                setattr(self, name, Path(value))

    @classmethod
    def from_namespace(cls, ns: argparse.Namespace) -> EvalArgs:
        """From ``evaluate.py``'s parsed flags: every flag is a field (a TypeError if they drift apart)."""
        return cls(**vars(ns))


def check_values(args: EvalArgs) -> str | None:
    """The message for a value that no device makes right (``--episodes``, ``--batch-worlds``, a Table
    IV ``--poses`` id), checked before torch and the simulator load; ``None`` when all are fine."""
    if args.replot_heatmap:  # no simulation: the simulation's options do not apply
        return None
    if args.regime is not None:
        from warpfall.study.regimes import check_regime

        try:
            check_regime(args.regime)
        except ValueError as exc:
            return str(exc)
    if args.episodes is not None and args.episodes <= 0:
        return f"--episodes must be a positive integer, got {args.episodes}"
    if args.batch_worlds is not None and args.batch_worlds <= 0:
        return batch_worlds_error(args.batch_worlds)
    if args.all_poses and args.poses is not None:
        from warpfall.sim.scenarios import pose_grid

        n = pose_grid().num_poses
        if not args.poses or min(args.poses) < 0 or max(args.poses) >= n:
            return f"--poses must be pose ids in [0, {n - 1}]"
    return None


def batch_worlds_error(value: int) -> str:
    return (
        f"--batch-worlds must be a positive integer, got {value} (default: "
        f"{CPU_BATCH_WORLDS} on the CPU, {GPU_BATCH_WORLDS} on a GPU)"
    )
