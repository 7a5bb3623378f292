"""The robustness evaluation (issue #22): its rows, its refusals and one small paired run."""

from __future__ import annotations

import json
import zlib
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from warpfall import paths
from warpfall.sim import robot
from warpfall.sim.config import PERTURBATIONS, EnvConfig
from warpfall.study.evaluation import robustness
from warpfall.study.protocol.metrics import compare_to_free_fall


def test_every_row_is_a_valid_perturbation():
    """Each row is an EnvConfig that differs from the model in exactly what its settings name."""
    default = EnvConfig()
    for name, settings in robustness.ROWS.items():
        cfg = EnvConfig(**settings)
        assert set(settings) <= set(PERTURBATIONS) | {"obs_noise_std", "tilt_deg"}, name
        changed = {k for k in settings if getattr(cfg, k) != getattr(default, k)}
        assert changed == set(settings), name
    assert robustness.ROWS["nominal"] == {}
    assert set(robustness.CPU_ROWS) <= set(robustness.ROWS)


def test_rows_are_checked_and_nominal_goes_first():
    assert robustness.check_rows(["push 0.3 m/s", "nominal"]) == ["nominal", "push 0.3 m/s"]
    with pytest.raises(ValueError, match=r"unknown robustness rows \['mass \+20 %'\].*accepted"):
        robustness.check_rows(["nominal", "mass +20 %"])


@pytest.mark.parametrize(
    "argv, match",
    [
        (["--rows", "bogus"], "unknown robustness rows"),
        (["--episodes", "0"], "--episodes"),
        (["--poses", "700"], "--poses"),
    ],
)
def test_bad_input_is_refused_before_any_simulation(argv, match, capsys, tmp_path):
    assert robustness.main([*argv, "--device", "cpu", "--out", str(tmp_path)]) == 2
    assert match in capsys.readouterr().err
    assert not any(tmp_path.iterdir())


def test_a_latency_row_pairs_free_fall_and_the_policy(tmp_path, monkeypatch):
    """One pose, the nominal model and one step of latency: free fall does not act, so its falls
    are the same under both rows (ratio 1, bit for bit), while the policy's change; both documents
    are complete and carry their provenance. (Episodes cut at 1.2 s, after the impact at ~0.85 s,
    to keep the test short.)"""
    short = {"episode_length_s": 1.2}
    rows = {"nominal": short, "latency 1 step": {"action_latency": 1, **short}}
    monkeypatch.setattr(robustness, "ROWS", rows)
    single = paths.POLICIES / "single.pt"
    argv = ["--rows", "nominal", "latency 1 step", "--poses", "260", "--episodes", "1", "--device", "cpu"]
    argv += ["--method", f"single={single}", "--out", str(tmp_path), "--no-progress"]
    assert robustness.main(argv) == 0
    doc = json.loads((tmp_path / "robustness.json").read_text())
    assert doc["complete"] and doc["provenance"]["device"] == "cpu" and doc["poses"] == 1
    nominal, late = doc["rows"]
    assert (nominal["name"], late["name"]) == ("nominal", "latency 1 step")
    assert late["settings"] == {"action_latency": 1, **short}
    assert late["free_fall"]["pose_mcf_N"] == nominal["free_fall"]["pose_mcf_N"]
    assert late["free_fall"]["mcf_ratio_to_nominal"] == 1.0
    d0, d1 = (r["methods"]["single"]["delta"][0] for r in (nominal, late))
    assert np.isfinite(d0) and np.isfinite(d1) and d0 != d1
    md = (tmp_path / "robustness.md").read_text()
    assert "| latency 1 step | single |" in md and "Incomplete" not in md
    # the joint overload of every pass under every row: free fall's is the same under latency
    for r in (nominal, late):
        for o in (r["free_fall"]["overload"], r["methods"]["single"]["overload"]):
            assert o["episodes"] == 1 and set(o["groups"]) == set(robot.JOINT_GROUPS)
            assert o["groups"]["wrist"]["median"] > 0
    assert late["free_fall"]["overload"] == nominal["free_fall"]["overload"]
    assert md.split("## Joint overload")[1].count("| latency 1 step | ") == 1


# --continue: a table finished over two calls, without physics. The fake evaluation draws every
# per-pose Mcf from the row's EnvConfig (its repr seeds the draw), so that a row evaluated by
# either call gives the same numbers, as the paired seeds of the real one do.

ROWS4 = ["nominal", "mass +10 %", "latency 1 step", "push 0.3 m/s"]


class FakeEvaluation:
    """Stands in for :func:`evaluate_methods` (the rows it was asked for in ``calls``) and for
    :func:`table_iv_methods` (one method per ``--method NAME=PATH``); ``stop_after`` rows, it
    raises, as a call cut off by its time limit stops."""

    def __init__(self, stop_after: int | None = None):
        self.calls: list = []
        self.joint: list[bool] = []  # each call's evaluate_methods(joint=)
        self.stop_after = stop_after

    def methods(self, specs, policies, device, clustering):
        return [SimpleNamespace(name=s.split("=")[0], sources=[s.split("=", 1)[1]]) for s in specs]

    def evaluate(
        self, methods, grid, ids, episodes, cfg, device, clustering, batch, progress=True, joint=True
    ):
        if self.stop_after is not None and len(self.calls) == self.stop_after:
            raise RuntimeError("time limit")
        self.calls.append(cfg)
        self.joint.append(joint)
        rng = np.random.default_rng(zlib.crc32(repr(cfg).encode()))
        free = 2000.0 + 1000.0 * rng.random(ids.size)
        n = ids.size * episodes

        def episodes_of(peak_scale: float) -> dict:
            return {
                "fault": np.zeros(n, bool),
                "impact_time": np.full(n, 0.85),
                "pose_id": np.repeat(ids, episodes),
                "joint_peak": peak_scale * rng.random((n, len(robot.LOADED_JOINTS))),
            }

        res = {
            "free_fall": free,
            "free_episodes": episodes_of(10.0),
            "faults": {"free fall": [], **{m.name: [] for m in methods}},
            "methods": {},
        }
        for m in methods:
            policy = free * (0.8 + 0.3 * rng.random(ids.size))
            res["methods"][m.name] = {
                "comparison": compare_to_free_fall(free, policy, bootstrap=200),
                "episodes": episodes_of(20.0),
            }
        return res


@pytest.fixture
def fake(monkeypatch, tmp_path):
    """A :class:`FakeEvaluation` in place of the simulator; two policy files A and B; each call's
    command line taken from ``fake.command``."""
    from warpfall import provenance as prov
    from warpfall.study.evaluation import cli as tables
    from warpfall.study.evaluation import run as evaluation

    f = FakeEvaluation()
    monkeypatch.setattr(tables, "table_iv_methods", f.methods)
    monkeypatch.setattr(evaluation, "evaluate_methods", f.evaluate)
    f.command = "first"
    monkeypatch.setattr(prov, "command_line", lambda: f.command)
    for name in ("A", "B"):
        (tmp_path / f"{name}.pt").write_bytes(name.encode())
    f.policy = {name: str(tmp_path / f"{name}.pt") for name in ("A", "B")}
    return f


def cli(fake, out, rows=ROWS4, *extra, methods=("A", "B")) -> int:
    argv = ["--rows", *rows, "--poses", "10", "135", "260", "--episodes", "1", "--device", "cpu"]
    argv += [a for m in methods for a in ("--method", f"{m}={fake.policy[m]}")]
    return robustness.main([*argv, "--out", str(out), "--no-progress", *extra])


def read(out):
    return json.loads((out / "robustness.json").read_text())


def test_continue_finishes_a_cut_off_table_as_one_call_would(fake, tmp_path):
    """Cut off after 2 of 4 rows, then continued: the second call runs only the last two rows, and
    the rows are those of one uninterrupted call, bit for bit (the kept nominal free fall is the
    reference of the new rows' ratios); both calls are recorded, wall_s sums them."""
    assert cli(fake, tmp_path / "whole") == 0
    whole = read(tmp_path / "whole")
    fake.calls.clear()
    fake.stop_after = 2
    with pytest.raises(RuntimeError, match="time limit"):
        cli(fake, tmp_path / "cut")
    cut = read(tmp_path / "cut")
    assert not cut["complete"] and [r["name"] for r in cut["rows"]] == ROWS4[:2]
    assert "**Incomplete (2 of 4 rows)" in (tmp_path / "cut" / "robustness.md").read_text()

    fake.calls.clear()
    fake.stop_after = None
    fake.command = "second"
    assert cli(fake, tmp_path / "cut", ROWS4, "--continue") == 0
    assert [c.action_latency for c in fake.calls] == [1, 0]  # latency 1 step, then push: 2 rows
    assert fake.calls[1].push_speed == 0.3
    doc = read(tmp_path / "cut")
    assert doc["complete"] and doc["rows"] == whole["rows"]
    assert doc["rows"][2]["free_fall"]["mcf_ratio_to_nominal"] is not None
    p = doc["provenance"]
    assert p["command"] == "first"
    assert [(c["command"], c["rows"]) for c in p["calls"]] == [("first", ROWS4[:2]), ("second", ROWS4[2:])]
    assert p["wall_s"] == pytest.approx(sum(c["wall_s"] for c in p["calls"]), abs=0.15)
    md = (tmp_path / "cut" / "robustness.md").read_text()
    assert "Continued by `second` (commit " in md and "2 rows" in md and "Incomplete" not in md


def test_continue_gives_rows_run_before_the_nominal_one_their_ratio(fake, tmp_path):
    """A first call without the nominal row has no reference (ratio n/a); the call that adds it
    fills the kept row's ratio with the paired one an uninterrupted call computes."""
    rows = ["nominal", "latency 1 step"]
    assert cli(fake, tmp_path / "whole", rows) == 0
    assert cli(fake, tmp_path / "two", rows[1:]) == 0
    assert read(tmp_path / "two")["rows"][0]["free_fall"]["mcf_ratio_to_nominal"] is None
    fake.calls.clear()
    assert cli(fake, tmp_path / "two", rows, "--continue") == 0
    assert len(fake.calls) == 1 and fake.calls[0].action_latency == 0  # only the nominal row ran
    assert read(tmp_path / "two")["rows"] == read(tmp_path / "whole")["rows"]


@pytest.mark.parametrize(
    "change, match",
    [
        (["--episodes", "2"], "episodes 1, this call has 2 (set by --episodes)"),
        (["--poses", "10", "135"], "pose_ids [10, 135, 260], this call has [10, 135] (set by --poses)"),
        (["--seed", "3"], "seed 0, this call has 3 (set by --seed)"),
        ("methods", "methods ['A', 'B'], this call has ['A'] (set by --method / --policies)"),
        ("policy file", "sources_sha256 "),
        ("rows", "holds rows this call does not ask for, ['mass +10 %', 'latency 1 step']"),
        ("settings", "row 'latency 1 step' ran with settings {'action_latency': 1}, ROWS now says"),
    ],
)
def test_continue_refuses_another_table_and_says_which_setting_differs(
    fake, tmp_path, monkeypatch, capsys, change, match
):
    out = tmp_path / "out"
    assert cli(fake, out, ROWS4[:3]) == 0
    before = (out / "robustness.json").read_bytes()
    fake.calls.clear()
    capsys.readouterr()
    kw, rows = {}, ROWS4
    if change == "methods":
        kw["methods"] = ("A",)
    elif change == "policy file":
        Path(fake.policy["B"]).write_bytes(b"retrained")
    elif change == "rows":
        rows = ["nominal"]
    elif change == "settings":
        monkeypatch.setitem(robustness.ROWS, "latency 1 step", {"action_latency": (0, 1)})
    argv = change if isinstance(change, list) else []  # a repeated flag: the last one counts
    code = cli(fake, out, rows, *argv, "--continue", **kw)
    err = capsys.readouterr().err
    assert code == 2 and match in err, err
    assert "pass another --out" in err and "drop --continue" in err
    assert fake.calls == [] and (out / "robustness.json").read_bytes() == before


def test_continue_without_a_document_starts_one_and_with_a_complete_one_runs_nothing(fake, tmp_path, capsys):
    out = tmp_path / "out"
    assert cli(fake, out, ROWS4[:2], "--continue") == 0
    assert "no " in capsys.readouterr().err and read(out)["complete"]
    before = (out / "robustness.json").read_bytes()
    fake.calls.clear()
    assert cli(fake, out, ROWS4[:2], "--continue") == 0
    assert "nothing to run" in capsys.readouterr().err
    assert fake.calls == [] and (out / "robustness.json").read_bytes() == before


def test_rows_run_their_passes_jointly_unless_told_to_run_them_one_by_one(fake, tmp_path):
    """Free fall and the methods of a row share one simulation by default; ``--separate-passes``
    runs them one by one (to time the difference), and each call records which it did."""
    assert cli(fake, tmp_path / "joint", ROWS4[:2]) == 0
    assert cli(fake, tmp_path / "separate", ROWS4[:2], "--separate-passes") == 0
    assert fake.joint == [True, True, False, False]
    for name, joint in (("joint", True), ("separate", False)):
        assert read(tmp_path / name)["provenance"]["calls"][0]["joint_passes"] is joint


def test_without_continue_an_existing_document_is_replaced_with_a_note(fake, tmp_path, capsys):
    """As evaluate.py replaces its tables: a run without --continue starts afresh (the CPU default
    writes under results/cpu/, never over the committed GPU table), and says so first."""
    out = tmp_path / "out"
    assert cli(fake, out, ROWS4[:3]) == 0
    capsys.readouterr()
    fake.command = "again"
    assert cli(fake, out, ROWS4[:1]) == 0
    assert "exists and is replaced" in capsys.readouterr().err
    doc = read(out)
    assert [r["name"] for r in doc["rows"]] == ["nominal"]
    assert [c["command"] for c in doc["provenance"]["calls"]] == ["again"]


def test_a_document_of_one_call_before_continue_existed_is_continued(fake, tmp_path):
    """A document without provenance.calls or sources (the format before --continue) is one call,
    read off its provenance."""
    out = tmp_path / "out"
    assert cli(fake, out, ROWS4[:2]) == 0
    doc = read(out)
    for key in ("calls",):
        del doc["provenance"][key]
    for key in ("sources", "sources_sha256", "planned_rows"):
        del doc[key]
    (out / "robustness.json").write_text(json.dumps(doc))
    fake.command = "second"
    assert cli(fake, out, ROWS4[:3], "--continue") == 0
    calls = read(out)["provenance"]["calls"]
    assert [(c["command"], c["rows"]) for c in calls] == [("first", ROWS4[:2]), ("second", ROWS4[2:3])]


def test_a_long_pose_list_is_named_short_in_an_error():
    assert robustness._short(list(range(625))) == "625 ids [0, 1, 2, ..., 623, 624]"
    assert robustness._short([10, 135]) == "[10, 135]"


def test_overload_table_gives_each_pass_its_wrist_share_and_na_for_older_rows():
    wrist = {"median": 1.5, "over_1x": 0.5, "over_2x": 0.25, "over_2x_ci": [0.1, 0.4]}
    summary = {"groups": {"wrist": wrist}}
    doc = {
        "methods": ["single"],
        "rows": [
            {"name": "nominal", "free_fall": {"overload": summary}, "methods": {"single": {}}},
            {"name": "push 0.3 m/s", "free_fall": {}, "methods": {"single": {"overload": summary}}},
        ],
    }
    lines = robustness.overload_table(doc)
    assert lines[2] == "| perturbation | Free fall | single |"
    assert lines[4] == "| nominal | 25.0 [10.0, 40.0], 1.50x | n/a |"
    assert lines[5] == "| push 0.3 m/s | n/a | 25.0 [10.0, 40.0], 1.50x |"
