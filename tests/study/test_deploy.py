"""The deployable multi-policy (warpfall.study.evaluation.deploy): its gate against Clustering.cluster_of, its
actions against the evaluation's routed MultiPolicy, the ONNX and TorchScript exports against the
torch module, and the committed policies/multi_deployed.{onnx,pt} against the committed policies."""

import json

import numpy as np
import onnxruntime as ort
import pytest
import torch

from warpfall import paths
from warpfall.io import file_sha256
from warpfall.sim import robot
from warpfall.sim.poses import RANGE_TOLERANCE, PoseError
from warpfall.sim.scenarios import pose_grid
from warpfall.study.clustering import load_clustering
from warpfall.study.evaluation.deploy import STEM, build_deployed, main, read_metadata

pytestmark = pytest.mark.filterwarnings("ignore:`torch.jit.load` is deprecated:DeprecationWarning")

FOLDER = paths.POLICIES / "multi"
CLUSTERS = paths.RESULTS / "clusters.json"


@pytest.fixture(scope="module")
def clustering():
    return load_clustering(CLUSTERS, expected_model_id=robot.model_id(), expected_grid=pose_grid())


@pytest.fixture(scope="module")
def deployed(clustering):
    return build_deployed(FOLDER, clustering)[0]


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    """The CLI's files, from the committed policies and clustering, in a temporary folder."""
    out = tmp_path_factory.mktemp("deployed")
    assert main(["--policies", str(FOLDER), "--clustering", str(CLUSTERS), "--out", str(out)]) == 0
    return out / f"{STEM}.onnx", out / f"{STEM}.pt"


def float32_neighbours(x: float) -> list[np.float32]:
    """The float32 nearest ``x`` and the float32 on either side of it (both sides of a boundary)."""
    f = np.float32(x)
    return [np.nextafter(f, np.float32(-np.inf)), f, np.nextafter(f, np.float32(np.inf))]


@pytest.fixture(scope="module")
def poses(clustering):
    """``(P, 4)`` float32 poses [rad]: 300 uniform in the ranges, 300 with joints on the float32
    values next to an interval boundary or a range end (up to the tolerance), and the 625 grid poses."""
    grid = clustering.grid
    rng = np.random.default_rng(7)
    lo, hi = np.asarray(grid.lower), np.asarray(grid.upper)
    uniform = lo + rng.random((300, 4)) * (hi - lo)
    edges = []
    for j in range(4):
        values = [v for m in grid.midpoints[j] for v in float32_neighbours(m)]
        ends = [lo[j], hi[j], lo[j] - 0.5 * RANGE_TOLERANCE, hi[j] + 0.5 * RANGE_TOLERANCE]
        edges.append(np.asarray(values + [v for e in ends for v in float32_neighbours(e)], np.float32))
    near = lo + rng.random((300, 4)) * (hi - lo)
    for row in near:
        for j in rng.choice(4, size=rng.integers(1, 5), replace=False):
            row[j] = rng.choice(edges[j])
    out = np.concatenate([uniform, near, grid.poses]).astype(np.float32)
    # the float32 values are in range up to the tolerance, as float64 (what cluster_of receives)
    assert np.all(out >= lo - RANGE_TOLERANCE) and np.all(out <= hi + RANGE_TOLERANCE)
    return out


@pytest.fixture(scope="module")
def obs(deployed, poses):
    """``(P, 52)`` float32 observations spread like the members' normaliser statistics."""
    gen = torch.Generator().manual_seed(3)
    centre, spread = deployed.mean[:, 0].mean(0), deployed.denom[:, 0].mean(0)
    return (centre + spread * torch.randn(len(poses), 52, generator=gen)).float()


def test_gate_is_cluster_of_on_every_pose(deployed, clustering, poses):
    expected = clustering.cluster_of(poses.astype(np.float64), 12)
    got = deployed.gate(torch.from_numpy(poses)).numpy()
    np.testing.assert_array_equal(got, expected)
    # the poses sit on both sides of every interval boundary, and every cluster is routed to
    index = clustering.grid.discretize(poses.astype(np.float64))
    for j, m in enumerate(clustering.grid.midpoints):
        q = poses[:, j].astype(np.float64)
        for c, mid in enumerate(m):
            assert np.any((q < mid) & (q > mid - 1e-6) & (index[:, j] == c))
            assert np.any((q >= mid) & (q < mid + 1e-6) & (index[:, j] == c + 1))
    assert set(got.tolist()) == set(range(12))


def test_actions_are_the_evaluations_multi_policy(deployed, clustering, poses, obs):
    from warpfall.study.evaluation.run import multi_method

    method = multi_method("multi", FOLDER, "cpu", clustering)
    grid = clustering.grid
    ids = grid.pose_id(grid.discretize(poses.astype(np.float64)))
    method.on_batch(ids)
    with torch.no_grad():
        expected = method.act(obs, torch.from_numpy(ids))
        got = deployed(obs, torch.from_numpy(poses))
    assert got.shape == (len(poses), 14) and got.dtype == torch.float32
    torch.testing.assert_close(got, expected, rtol=0, atol=1e-5)
    assert expected.abs().max() > 0.1  # the members act, and differently from one another
    by_member = deployed.actor((obs[:1][None].expand(12, -1, -1) - deployed.mean) / deployed.denom)
    assert by_member.std(0).max() > 1e-3


def test_onnx_matches_the_torch_module(deployed, exported, poses, obs):
    session = ort.InferenceSession(str(exported[0]), providers=["CPUExecutionProvider"])
    assert [i.name for i in session.get_inputs()] == ["obs", "pose"]
    assert [o.name for o in session.get_outputs()] == ["actions"]
    with torch.no_grad():
        expected = deployed(obs, torch.from_numpy(poses)).numpy()
    (actions,) = session.run(None, {"obs": obs.numpy(), "pose": poses})
    np.testing.assert_allclose(actions, expected, rtol=0, atol=1e-5)
    (one,) = session.run(None, {"obs": obs[:1].numpy(), "pose": poses[:1]})  # dynamic batch axis
    np.testing.assert_allclose(one, expected[:1], rtol=0, atol=1e-5)


def test_torchscript_matches_the_torch_module(deployed, exported, poses, obs):
    scripted = torch.jit.load(str(exported[1]), map_location="cpu")
    with torch.no_grad():
        expected = deployed(obs, torch.from_numpy(poses))
        torch.testing.assert_close(scripted(obs, torch.from_numpy(poses)), expected, rtol=0, atol=1e-5)
        torch.testing.assert_close(
            scripted(obs[:1], torch.from_numpy(poses[:1])), expected[:1], rtol=0, atol=1e-5
        )


def test_metadata_records_the_sources(exported):
    for path in exported:
        meta = read_metadata(path)
        assert meta["format"] == "warpfall-multi-policy-deployed"
        assert meta["policies"]["manifest"]["k"] == 12 and len(meta["policies"]["sha256"]) == 12
        assert meta["clustering"]["model_id"] == robot.model_id()
        assert meta["clustering"]["file"] == "results/clusters.json"
        assert meta["provenance"]["command"].startswith("python -m warpfall.study.evaluation.deploy")
        assert set(meta["inputs"]) == {"obs", "pose"} and set(meta["outputs"]) == {"actions"}


def test_out_of_range_poses(deployed, clustering, exported, obs):
    grid = clustering.grid
    lo, hi = np.asarray(grid.lower), np.asarray(grid.upper)
    pose = np.tile(grid.poses[312], (5, 1)).astype(np.float32)
    pose[0, 0] = lo[0] - 0.3  # beyond the lower end: clamped to grid value 0
    pose[1, 3] = hi[3] + 5.0  # beyond the upper end: clamped to the last grid value
    pose[2, 1] = np.nan
    pose[3, 2] = np.inf
    x = obs[:5]
    for row in range(4):  # from Python: refused, as cluster_of refuses
        with pytest.raises(PoseError, match="outside the accepted range"):
            deployed(x[row : row + 1], torch.from_numpy(pose[row : row + 1]))
    with pytest.raises(PoseError, match="q\\[:, :4\\]"):
        deployed(x, torch.zeros(5, 14))
    with pytest.raises(ValueError, match="obs has shape"):
        deployed(x[:, :40], torch.from_numpy(pose))

    clamped = np.clip(np.nan_to_num(pose, nan=0.0, posinf=0.0), lo, hi).astype(np.float32)
    with torch.no_grad():
        expected = deployed(x, torch.from_numpy(clamped)).numpy()
    session = ort.InferenceSession(str(exported[0]), providers=["CPUExecutionProvider"])
    (onnx_actions,) = session.run(None, {"obs": x.numpy(), "pose": pose})
    with torch.no_grad():
        ts_actions = torch.jit.load(str(exported[1]))(x, torch.from_numpy(pose)).numpy()
    for actions in (onnx_actions, ts_actions):
        np.testing.assert_allclose(actions[[0, 1, 4]], expected[[0, 1, 4]], rtol=0, atol=1e-5)
        assert np.isnan(actions[2:4]).all()  # a non-finite pose joint: NaN actions, that row only


def _run(capsys, *argv):
    rc = main([str(a) for a in argv])
    return rc, capsys.readouterr().err


def test_cli_refuses_bad_input(tmp_path, capsys):
    out = tmp_path / "out"
    rc, err = _run(capsys, "--policies", tmp_path / "nowhere", "--out", out)
    assert rc == 2 and "multi-policy folder" in err and "not found" in err
    (tmp_path / "empty").mkdir()
    rc, err = _run(capsys, "--policies", tmp_path / "empty", "--out", out)
    assert rc == 2 and "manifest.json not found" in err
    (tmp_path / "bad").mkdir()
    (tmp_path / "bad" / "manifest.json").write_text('{"k": 2, "members": {"0": "a.pt"}}')
    rc, err = _run(capsys, "--policies", tmp_path / "bad", "--out", out)
    assert rc == 2 and "not a multi-policy manifest" in err
    other = json.loads(CLUSTERS.read_text())
    other["metadata"]["model_id"] = "0123456789abcdef"
    (tmp_path / "other.json").write_text(json.dumps(other))
    rc, err = _run(capsys, "--clustering", tmp_path / "other.json", "--out", out)
    assert rc == 2 and "was made for model '0123456789abcdef'" in err
    rc, err = _run(capsys, "--clustering", tmp_path / "missing.json", "--out", out)
    assert rc == 2 and "does not exist" in err
    assert not list(out.glob("*"))  # nothing written


def test_committed_files_are_what_the_code_makes(deployed, poses, obs):
    """policies/multi_deployed.{onnx,pt} act as the committed policies do; regenerate them with
    `python -m warpfall.study.evaluation.deploy` after a change to policies/multi, the clustering or
    this code."""
    onnx_path, ts_path = paths.POLICIES / f"{STEM}.onnx", paths.POLICIES / f"{STEM}.pt"
    regenerate = "stale: regenerate with `python -m warpfall.study.evaluation.deploy`"
    for path in (onnx_path, ts_path):
        meta = read_metadata(path)
        files = {f.name: f for f in FOLDER.glob("cluster_*.pt")}
        assert meta["policies"]["sha256"] == {n: file_sha256(f) for n, f in files.items()}, (
            f"{path} {regenerate}"
        )
        assert meta["clustering"]["sha256"] == file_sha256(CLUSTERS), f"{path} {regenerate}"
    with torch.no_grad():
        expected = deployed(obs, torch.from_numpy(poses)).numpy()
    session = ort.InferenceSession(str(onnx_path), providers=["CPUExecutionProvider"])
    (actions,) = session.run(None, {"obs": obs.numpy(), "pose": poses})
    np.testing.assert_allclose(actions, expected, rtol=0, atol=1e-5, err_msg=f"{onnx_path} {regenerate}")
    with torch.no_grad():
        scripted = torch.jit.load(str(ts_path))(obs, torch.from_numpy(poses)).numpy()
    np.testing.assert_allclose(scripted, expected, rtol=0, atol=1e-5, err_msg=f"{ts_path} {regenerate}")
