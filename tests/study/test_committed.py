"""No command replaces a committed result or policy without --overwrite: each refuses before any
simulation, names the file and the fix, and leaves the checkout as it was. Nothing simulates here."""

from __future__ import annotations

import hashlib
import importlib.util
import shutil

import pytest

from warpfall import committed, paths
from warpfall.study.clustering import freefall
from warpfall.study.evaluation import deploy, end_rule, oracle, regime_measure, robustness

_spec = importlib.util.spec_from_file_location("evaluate", paths.ROOT / "evaluate.py")
evaluate = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(evaluate)

R = paths.RESULTS
CPU = ["--device", "cpu"]


def fingerprint(*folders) -> dict[str, str]:
    files = [p for f in folders for p in sorted(f.rglob("*")) if p.is_file()]
    return {str(p): hashlib.sha256(p.read_bytes()).hexdigest() for p in files}


def test_what_counts_as_committed(tmp_path):
    assert committed.is_committed(R / "table_iv.md") and committed.is_committed(paths.POLICIES / "single.pt")
    assert not committed.is_committed(R / "cpu" / "table_iv.md")  # ignored scratch, even if present
    assert not committed.is_committed(R / "no_such_file.md")
    (tmp_path / "x.md").write_text("x")
    assert not committed.is_committed(tmp_path / "x.md")
    committed.refuse_to_replace([R / "table_iv.md"], overwrite=True)  # asked for: no refusal


@pytest.mark.parametrize(
    ("main", "argv", "named"),
    [
        (  # §IV-D's evaluation as the README wrote it
            evaluate.main,
            ["--all-poses", "--method", "j1=policies/motivating/single_j1.pt", "--out", R / "motivating/j1"],
            "results/motivating/j1/table_iv",
        ),
        (evaluate.main, ["--cluster-groups", "--out", R], "results/table_iii"),
        (evaluate.main, ["--asymmetric", "--out", R], "results/table_asym"),
        (evaluate.main, ["--replot-heatmap", R / "table_iv_per_pose.csv"], "results/table_iv"),
        (deploy.main, [], "policies/multi_deployed"),
        (freefall.main, ["--cluster"], "results/"),
        (freefall.main, ["--csv", R / "freefall.csv"], "results/freefall."),
        (oracle.main, ["--out", R / "oracle"], "results/oracle/oracle"),
        (robustness.main, ["--out", R / "robustness"], "results/robustness/robustness."),
        (end_rule.main, ["--out", R / "end_rule_cpu"], "results/end_rule_cpu/end_rule."),
        (
            regime_measure.main,
            ["--out", R / "regimes_screening_cpu"],
            "results/regimes_screening_cpu/regimes_measure.",
        ),
    ],
)
def test_committed_outputs_need_overwrite(main, argv, named, capsys):
    before = fingerprint(R, paths.POLICIES)
    assert main([*map(str, argv), *([] if main is deploy.main else CPU)]) == 2
    err = capsys.readouterr().err
    assert f"this would replace the committed {named}" in err and "--overwrite" in err, err
    assert "Traceback" not in err
    assert fingerprint(R, paths.POLICIES) == before


def test_a_replot_of_a_copy_is_free(tmp_path, capsys):
    for name in ("table_iv_per_pose.csv", "table_iv.meta.json"):
        shutil.copy(R / name, tmp_path / name)
    assert evaluate.main(["--replot-heatmap", str(tmp_path / "table_iv_per_pose.csv")]) == 0
    assert (tmp_path / "table_iv_delta_heatmap.png").is_file()


def test_the_documented_replot_of_the_committed_heatmap_changes_no_file(tmp_path, capsys):
    """`evaluate.py --replot-heatmap results/table_iv_per_pose.csv --overwrite` draws the committed
    figure again and leaves its meta file as it is, so git sees no change (here on a copy)."""
    for name in ("table_iv_per_pose.csv", "table_iv.meta.json"):
        shutil.copy(R / name, tmp_path / name)
    assert evaluate.main(["--replot-heatmap", str(tmp_path / "table_iv_per_pose.csv"), "--overwrite"]) == 0
    for name in ("table_iv_delta_heatmap.png", "table_iv.meta.json"):
        assert (tmp_path / name).read_bytes() == (R / name).read_bytes(), name


def test_the_end_rule_check_writes_to_runs_by_default(tmp_path, monkeypatch):
    """Its default folder is under runs/ (here a stand-in), so it passes the check and starts."""

    def reached(*args, **kwargs):
        raise RuntimeError("simulation reached")

    monkeypatch.setattr(paths, "RUNS", tmp_path / "runs")
    monkeypatch.setattr("warpfall.study.protocol.episodes.run_fixed_episodes", reached)
    with pytest.raises(RuntimeError, match="simulation reached"):
        end_rule.main([*CPU, "--poses", "0"])
    assert (tmp_path / "runs" / "end_rule").is_dir()
