"""Regenerate tests/data/freefall_reference.json: free-fall stats of three grid poses on the CPU.

    python scripts/make_freefall_reference.py
    python scripts/make_freefall_reference.py --check --device cuda:0   # compare a device with it

Run it only when the physics is meant to change (model, solver settings, damage kernels), and say
so in the commit: tests/sim/test_freefall_reference.py holds every other change to these numbers.
"""

import argparse
import json
import sys

import numpy as np

from warpfall import paths
from warpfall.io import atomic_write_text
from warpfall.sim import robot
from warpfall.sim.config import EPISODE_STATS, EnvConfig
from warpfall.sim.scenarios import pose_grid

POSES, EPISODES, SEED = (0, 312, 624), 2, 0


PATH = paths.ROOT / "tests" / "data" / "freefall_reference.json"
# the test's tolerances: impact body exact, impact time one substep, Mcf 2 %, length one control step
TOLERANCES = {"impact_time": ("atol", 0.0051), "mcf": ("rtol", 0.02), "length": ("atol", 0.081)}


def compute(device: str = "cpu") -> dict:
    from warpfall.study.protocol.episodes import run_fixed_episodes  # here: --help answers before it loads

    ep = run_fixed_episodes(
        pose_grid(),
        np.array(POSES),
        EPISODES,
        EnvConfig(seed=SEED),
        device,
        batch_worlds=len(POSES) * EPISODES,
        progress=False,
    )
    return {k: ep[k].tolist() for k in ("pose_id", "episode", *EPISODE_STATS)}


def check(device: str) -> bool:
    """Print the stats on ``device`` beside the stored reference; True if within the tolerances."""
    ref, now = json.loads(PATH.read_text()), compute(device)
    ok = ref["model_id"] == robot.model_id() and now["impact_body"] == ref["impact_body"]
    print(f"free-fall reference check on {device}: model {robot.model_id()} (reference {ref['model_id']})")
    print("| pose | episode | impact body now / ref | impact time [s] now / ref | Mcf [N] now / ref |")
    print("|---:|---:|---|---|---|")
    for i in range(len(ref["pose_id"])):
        print(
            f"| {ref['pose_id'][i]} | {ref['episode'][i]} | "
            f"{now['impact_body'][i]} / {ref['impact_body'][i]} | "
            f"{now['impact_time'][i]:.3f} / {ref['impact_time'][i]:.3f} | "
            f"{now['mcf'][i]:.1f} / {ref['mcf'][i]:.1f} |"
        )
    for key, (kind, tol) in TOLERANCES.items():
        a, b = np.asarray(now[key]), np.asarray(ref[key])
        err = np.abs(a - b) / (np.abs(b) if kind == "rtol" else 1.0)
        ok &= bool(np.all(err <= tol))
        rel = "relative " if kind == "rtol" else ""
        print(f"{key}: worst {rel}difference {err.max():.4g} (tolerance {tol})")
    print("PASS" if ok else "FAIL")
    return ok


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--check", action="store_true", help="compare with the stored reference, write nothing")
    ap.add_argument("--device", default="cpu")
    args = ap.parse_args()
    if args.check:
        sys.exit(0 if check(args.device) else 1)
    ref = {"poses": POSES, "episodes": EPISODES, "seed": SEED, "model_id": robot.model_id(), **compute()}
    atomic_write_text(PATH, json.dumps(ref, indent=1) + "\n")
    print(f"wrote {PATH}")
