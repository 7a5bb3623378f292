"""Variants as EnvConfig overrides, and the accuracy comparison of a variant with the baseline."""

from __future__ import annotations

import json

import pytest

from warpfall import paths
from warpfall.io import file_sha256
from warpfall.study.evaluation import accuracy
from warpfall.study.evaluation.variants import parse_variant, parse_variants


def test_parse_variant():
    v = parse_variant("exclude_pairs=within_hand,adjacent")
    assert v.overrides == {"exclude_pairs": ("within_hand", "adjacent")}
    assert parse_variant("exclude_pairs=left_right").overrides == {"exclude_pairs": ("left_right",)}
    v = parse_variant("njmax=160; nconmax=32; cone=elliptic; impratio=none")
    assert v.overrides == {"njmax": 160, "nconmax": 32, "cone": "elliptic", "impratio": None}
    assert parse_variant("joint_friction=damping").config(accuracy.EnvConfig()).joint_friction == "damping"


@pytest.mark.parametrize(
    "text, message",
    [
        ("exclude_pairs=hands", "accepted: within_hand"),
        ("speed=2", "not an EnvConfig field"),
        ("world_count=3", "set by the measurement"),
        ("njmax", "not key=value"),
        ("njmax=1;njmax=2", "given twice"),
    ],
)
def test_bad_variants_refused(text, message):
    with pytest.raises(ValueError, match=message):
        parse_variant(text)
    with pytest.raises(ValueError, match="differ"):
        parse_variants(["njmax=200", "njmax=200"])


def test_cli_refuses_before_loading(tmp_path, capsys):
    assert accuracy.main(["--variant", "exclude_pairs=hands", "--out", str(tmp_path)]) == 2
    assert "accepted" in capsys.readouterr().err
    assert accuracy.main(["--variant", "njmax=200", "--episodes", "0", "--out", str(tmp_path)]) == 2
    assert accuracy.main(["--variant", "njmax=200", "--policy", str(tmp_path / "x.pt")]) == 2
    assert "no such file" in capsys.readouterr().err


def test_accuracy_two_poses(tmp_path):
    out = tmp_path / "acc"
    args = ["--device", "cpu", "--poses", "0", "312", "--episodes", "1", "--out", str(out)]
    variants = ["--variant", "njmax=200", "--variant", "exclude_pairs=within_hand,adjacent"]
    policy = paths.POLICIES / "motivating" / "single_j4.pt"
    assert accuracy.main(args + variants + ["--policy", str(policy), "--policy-episodes", "1"]) == 0
    r = json.loads((out / "accuracy.json").read_text())
    assert r["config"]["poses"] == 2
    assert r["config"]["policy_sha256"] == file_sha256(policy)  # the file, should it be replaced
    for row in r["variants"]:  # neither changes the physics: bit for bit the baseline's falls
        assert row["episodes"] == 2
        assert row["mcf_ratio_median"] == 1.0 and row["mcf_change_max"] == 0.0
        assert row["impact_body_agree"] == 1.0 and row["within_budget"]
    assert "exclude_pairs=within_hand,adjacent" in (out / "accuracy.md").read_text()


def test_verdict_budget():
    row = {"mcf_change_median": 0.005, "mcf_change_max": 0.04, "impact_body_agree": 0.995}
    assert accuracy.verdict(row)
    assert not accuracy.verdict({**row, "mcf_change_max": 0.06})
    assert not accuracy.verdict({**row, "tdm_points": -0.6})
    assert accuracy.verdict({**row, "tdm_points": 0.4})


def test_bench_refuses_a_bad_variant(capsys):
    from warpfall.study.evaluation import bench

    with pytest.raises(SystemExit) as e:
        bench.main(["--worlds", "2", "--device", "cpu", "--variant", "exclude_pairs=hands"])
    assert e.value.code == 2
    assert "accepted: within_hand" in capsys.readouterr().err
