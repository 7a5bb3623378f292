"""No change may alter the physics silently: free-fall stats of three grid poses against a stored reference.

The reference (``tests/data/freefall_reference.json``) was computed by
``scripts/make_freefall_reference.py`` on Warp's CPU device. A fall is chaotic (a contact that
lands a substep earlier changes the peak), so the tolerance is stated per quantity: the body and
the time of the peak exactly as stored up to one substep, Mcf within 2 %. An intended change of the
physics regenerates the file in the same commit.
"""

from __future__ import annotations

import importlib.util
import json

import numpy as np

from warpfall import paths
from warpfall.sim import robot

_spec = importlib.util.spec_from_file_location("ref", paths.ROOT / "scripts" / "make_freefall_reference.py")
ref_mod = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(ref_mod)


def test_free_fall_stats_match_the_stored_reference():
    ref = json.loads((paths.ROOT / "tests" / "data" / "freefall_reference.json").read_text())
    assert ref["model_id"] == robot.model_id(), "the model changed: regenerate the reference on purpose"
    now = ref_mod.compute()
    assert now["pose_id"] == ref["pose_id"] and now["episode"] == ref["episode"]
    np.testing.assert_array_equal(now["impact_body"], ref["impact_body"])
    tol = ref_mod.TOLERANCES
    np.testing.assert_allclose(now["impact_time"], ref["impact_time"], atol=tol["impact_time"][1])
    np.testing.assert_allclose(now["mcf"], ref["mcf"], rtol=tol["mcf"][1])
    np.testing.assert_allclose(now["length"], ref["length"], atol=tol["length"][1])  # one control step
