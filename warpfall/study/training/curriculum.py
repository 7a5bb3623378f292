"""The curriculum baseline's scenario schedule (§IV-D) and its per-iteration callback."""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from warpfall import distributed, paper
from warpfall.io import atomic_write_text
from warpfall.ppo import (
    OnPolicyRunner,
)
from warpfall.sim.config import EnvConfig
from warpfall.sim.env import FallEnv
from warpfall.sim.scenarios import pose_grid, random_pose_box
from warpfall.study.training.args import (
    CURRICULUM_FILE,
    CURRICULUM_THRESHOLD,
    TrainError,
    log,
)

CURRICULUM_SCENARIOS = 4
R_EB_SCALAR = "Episode/r_eb"  # the runner's per-iteration mean r_eb of finished episodes [N^2]


# ---------------------------------------------------------------------------- curriculum


@dataclass
class Curriculum:
    """Scenario schedule of the curriculum baseline (§IV-D).

    Scenario ``s`` = 1..4 randomises the first ``s`` pose joints (:func:`random_pose_box`). After
    each iteration :meth:`update` moves to ``s + 1`` when the mean ``r_eb`` of the episodes that
    finished in the iteration (the runner's ``Episode/r_eb`` [N^2]) is ``<= threshold``, or when the
    scenario has had ``max_iterations`` iterations (1200, the paper). Scenario 4 is kept to the end.
    The threshold is ignored during the first ``settle_iterations`` iterations of a scenario: the
    episodes finishing then may have started in the previous, easier scenario (an episode lasts at
    most 5 s = 63 control steps, i.e. it spans at most ``ceil(63 / 24) = 3`` iterations).

    **Threshold.** The paper's ``r_eb <= 2200`` is in Isaac Gym's force units, which cannot be
    converted; ours, 3e6 N^2 (``--curriculum-threshold``), is 0.3 x free fall's ``r_eb``: about where
    the paper's single-joint policy stood after 500 iterations (derivation: docs/LEARNING.md).

    ``transitions`` lists ``{"iteration": it, "scenario": s, ...}``: from iteration ``it + 1`` on,
    scenario ``s`` is trained; the first entry is ``{"iteration": -1, "scenario": 1}``.
    """

    threshold: float = CURRICULUM_THRESHOLD
    max_iterations: int = paper.CURRICULUM_MAX_ITERATIONS
    settle_iterations: int = 3
    transitions: list[dict[str, Any]] = field(default_factory=lambda: [{"iteration": -1, "scenario": 1}])

    @property
    def scenario(self) -> int:
        return int(self.transitions[-1]["scenario"])

    @property
    def start(self) -> int:
        """First iteration of the current scenario."""
        return int(self.transitions[-1]["iteration"]) + 1

    def update(self, iteration: int, r_eb: float | None) -> str | None:
        """Decide after ``iteration``; returns why the scenario advanced, or ``None``."""
        if self.scenario >= CURRICULUM_SCENARIOS:
            return None
        done = iteration - self.start + 1
        if r_eb is not None and done > self.settle_iterations and r_eb <= self.threshold:
            reason = f"r_eb {r_eb:.4g} N^2 <= threshold {self.threshold:.4g} N^2"
        elif done >= self.max_iterations:
            reason = f"{done} iterations in scenario {self.scenario} (the maximum)"
        else:
            return None
        self.transitions.append(
            {"iteration": iteration, "scenario": self.scenario + 1, "reason": reason, "r_eb": r_eb}
        )
        return reason

    def rewind(self, last_iteration: int) -> None:
        """Forget transitions after ``last_iteration`` (resuming from its checkpoint)."""
        self.transitions = [t for t in self.transitions if t["iteration"] <= last_iteration]

    def to_json(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> Curriculum:
        return cls(**data)


def settle_iterations(cfg: EnvConfig, steps_per_iteration: int) -> int:
    """Iterations after which every finishing episode started after a scenario switch."""
    episode_steps = math.ceil(cfg.max_substeps / cfg.substeps)
    return math.ceil(episode_steps / steps_per_iteration)


def save_curriculum(run_dir: Path, curriculum: Curriculum) -> None:
    atomic_write_text(run_dir / CURRICULUM_FILE, json.dumps(curriculum.to_json(), indent=1) + "\n")


def load_curriculum(run_dir: Path, last_iteration: int, fresh: Curriculum) -> Curriculum:
    """The schedule of a resumed run as it was after ``last_iteration`` (``fresh`` if never saved)."""
    path = run_dir / CURRICULUM_FILE
    if not path.is_file():
        return fresh
    try:
        curriculum = Curriculum.from_json(json.loads(path.read_text(encoding="utf-8")))
    except (ValueError, TypeError) as exc:
        raise TrainError(
            f"{path} is unreadable ({exc}); delete it to restart the curriculum at scenario 1"
        ) from None
    curriculum.rewind(last_iteration)
    return curriculum


def curriculum_callback(
    env: FallEnv,
    run_dir: Path,
    curriculum: Curriculum,
    data_parallel: bool = False,
    apply: Callable[[int], None] | None = None,
) -> Callable:
    """``extra_log`` for the runner: logs the scenario and switches the pose boxes between iterations.

    ``data_parallel``: every rank decides on rank 0's ``r_eb`` (broadcast), so that all ranks switch
    at the same iteration; only rank 0 writes ``curriculum.json``. ``apply(scenario)`` sets the new
    scenario's boxes (default: on every world of ``env``; a curriculum trained beside other runs sets
    its block's only, :mod:`warpfall.study.training.together`).
    """
    grid = pose_grid()
    if apply is None:

        def apply(scenario: int) -> None:
            env.set_pose_boxes(*random_pose_box(grid, scenario), symmetric=True)

    def extra_log(runner: OnPolicyRunner, iteration: int, scalars: Mapping[str, float]) -> dict[str, float]:
        trained = curriculum.scenario
        r_eb = scalars.get(R_EB_SCALAR)  # None: no episode finished in the iteration
        if data_parallel:
            r_eb = distributed.broadcast_from_main(r_eb)
        reason = curriculum.update(iteration, r_eb)
        if reason is not None:
            apply(curriculum.scenario)
            if not data_parallel or runner.is_main:
                save_curriculum(run_dir, curriculum)
            log(f"curriculum: scenario {curriculum.scenario} from iteration {iteration + 1} ({reason})")
        return {"Curriculum/scenario": float(trained)}

    return extra_log
