"""The report's sim-to-sim section (warpfall.study.report.sim2sim), on hand-made runs: one row per
committed run, archived ones too, and a run whose policy file was replaced says so."""

from __future__ import annotations

import hashlib
import json

from warpfall.study.report.sim2sim import sim2sim_runs, sim2sim_section


def side(tdm, lo, hi, ts) -> dict:
    return {"TdM": tdm, "TdM_ci_low": lo, "TdM_ci_high": hi, "TS": ts}


def overload(wrist, joints) -> dict:
    return {"joints_over_2x": joints, "groups": {"wrist": {"over_2x": wrist}}}


def write_run(folder, policy, digest, gap=0.008, faulted=0) -> None:
    """25 poses x 4 episodes: Warp +72.0 % [+60.8, +81.2], MuJoCo C +72.8 % [+63.3, +80.9]."""
    folder.mkdir(parents=True)
    overall = {
        "poses": 25,
        "episodes": 100,
        "faulted_episodes": faulted,
        "warp": side(0.720, 0.608, 0.812, 0.96),
        "mjc": side(0.728, 0.633, 0.809, 1.0),
        "TdM_gap": gap,
        "TdM_gap_ci": [-0.007, 0.032],
        "same_impact_body_policy": 0.55,
        "overload": {"policy": {"warp": overload(0.08, 0.67), "mjc": overload(0.05, 0.65)}},
    }
    (folder / "sim2sim.json").write_text(json.dumps({"rows": [], "overall": overall}))
    (folder / "sim2sim.meta.json").write_text(json.dumps({"policy": policy, "policy_sha256": digest}))


def test_one_row_per_run_and_a_replaced_policy_is_named(tmp_path):
    res, policies = tmp_path / "results", tmp_path / "policies"
    policies.mkdir()
    (policies / "single.pt").write_bytes(b"retrained")
    write_run(res / "sim2sim", "policies/single.pt", hashlib.sha256(b"retrained").hexdigest())
    older = hashlib.sha256(b"older").hexdigest()
    write_run(res / "legacy" / "sim2sim", "policies/single.pt", older, faulted=2)
    (res / "sim2sim_j4").mkdir()  # a folder without a run is no row
    assert [p.relative_to(res).as_posix() for p in sim2sim_runs(res)] == ["legacy/sim2sim", "sim2sim"]

    lines = sim2sim_section(res, policies)
    rows = [line for line in lines if line.startswith("| `")]
    assert rows == [
        "| `results/legacy/sim2sim/` | `policies/single.pt` (replaced since) | 25 x 4, 2 faulted | "
        "+72.0 [+60.8, +81.2] | +72.8 [+63.3, +80.9] | +0.8 [-0.7, +3.2] | 96 / 100 | 55 | 8 / 5 | "
        "0.67 / 0.65 |",
        "| `results/sim2sim/` | `policies/single.pt` | 25 x 4 | +72.0 [+60.8, +81.2] | "
        "+72.8 [+63.3, +80.9] | +0.8 [-0.7, +3.2] | 96 / 100 | 55 | 8 / 5 | 0.67 / 0.65 |",
    ]


def test_no_run_no_section(tmp_path):
    assert sim2sim_section(tmp_path, tmp_path / "policies") == []
