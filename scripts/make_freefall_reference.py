"""Regenerate tests/data/freefall_reference.json: free-fall stats of three grid poses on the CPU.

    python scripts/make_freefall_reference.py

Run it only when the physics is meant to change (model, solver settings, damage kernels), and say
so in the commit: tests/test_freefall_reference.py holds every other change to these numbers.
"""

import json

import numpy as np

from warpfall import robot
from warpfall.env import EPISODE_STATS, EnvConfig
from warpfall.io import atomic_write_text
from warpfall.rollout import run_fixed_episodes
from warpfall.scenarios import pose_grid

POSES, EPISODES, SEED = (0, 312, 624), 2, 0


def compute() -> dict:
    ep = run_fixed_episodes(pose_grid(), np.array(POSES), EPISODES, EnvConfig(seed=SEED), "cpu",
                            batch_worlds=len(POSES) * EPISODES, progress=False)
    return {k: ep[k].tolist() for k in ("pose_id", "episode", *EPISODE_STATS)}


if __name__ == "__main__":
    ref = {"poses": POSES, "episodes": EPISODES, "seed": SEED, "model_id": robot.model_id(), **compute()}
    path = robot.ROOT / "tests" / "data" / "freefall_reference.json"
    atomic_write_text(path, json.dumps(ref, indent=1) + "\n")
    print(f"wrote {path}")
