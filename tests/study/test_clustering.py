import json

import numpy as np
import pytest
from sklearn.metrics import adjusted_rand_score

from warpfall.sim.poses import PoseError, PoseGrid
from warpfall.study.clustering import (
    CLUSTER_COMMAND,
    FREEFALL_COMMAND,
    STAT_NAMES,
    Clustering,
    ClusteringFileError,
    FreefallFileError,
    UnknownClusterError,
    cluster_poses,
    cluster_styles,
    feature_space_figure,
    freefall_pose_stats,
    load_clustering,
    plot_feature_space,
    plot_silhouette,
    read_freefall_csv,
    write_freefall_csv,
)

LOWER = np.array([-1.0, -0.5, -1.5, 0.0])
UPPER = np.array([1.0, 1.5, 1.5, 2.0])
KS = (2, 4, 6, 12)
# well-separated blob centres: median impact time (s), median impact body, p95 Mcf (N)
CENTRES = np.array([[0.6, 10.0, 900.0], [0.9, 40.0, 1500.0], [1.2, 10.0, 2500.0], [0.7, 55.0, 3200.0]])


@pytest.fixture
def grid() -> PoseGrid:
    return PoseGrid(LOWER, UPPER)


def _blobs(num_poses=625, seed=0):
    """Features of ``num_poses`` poses in 4 tight blobs; pose p belongs to blob ``p % 4``."""
    rng = np.random.default_rng(seed)
    truth = np.arange(num_poses) % len(CENTRES)
    spread = np.array([0.01, 1.0, 20.0])
    return CENTRES[truth] + spread * rng.standard_normal((num_poses, 3)), truth


def _stats_from_features(features):
    return {
        "episodes": np.full(len(features), 20),
        "impact_time_mean": features[:, 0] + 0.01,
        "impact_time_median": features[:, 0],
        "impact_body_mean": features[:, 1] + 0.5,
        "impact_body_median": features[:, 1],
        "mcf_mean": features[:, 2] - 10.0,
        "mcf_p95": features[:, 2],
    }


@pytest.fixture(scope="module")
def sweep():
    features, _ = _blobs()
    return cluster_poses(features, ks=KS, seed=0, n_init=4)


@pytest.fixture
def clustering(grid, sweep) -> Clustering:
    return Clustering(model_id="model-abc", grid=grid, sweep=sweep, chosen_sizes={"large": 4, "medium": 12})


# ---------------------------------------------------------------------------- per-pose statistics


def test_freefall_pose_stats_hand_example():
    pose_ids = np.array([0, 1, 0, 1, 0, 2, 1, 0])
    impact_time = np.array([1.0, 2.0, 3.0, 4.0, 5.0, 0.5, 6.0, 7.0])
    impact_body = np.array([3, 9, 5, 9, 5, 1, 2, 60])
    mcf = np.array([100.0, 10.0, 200.0, 20.0, 300.0, 50.0, 30.0, 400.0])
    stats = freefall_pose_stats(pose_ids, impact_time, impact_body, mcf, num_poses=3)
    np.testing.assert_array_equal(stats["episodes"], [4, 3, 1])
    np.testing.assert_allclose(stats["impact_time_mean"], [4.0, 4.0, 0.5])
    np.testing.assert_allclose(stats["impact_time_median"], [4.0, 4.0, 0.5])
    np.testing.assert_allclose(stats["impact_body_mean"], [73 / 4, 20 / 3, 1.0])
    np.testing.assert_allclose(stats["impact_body_median"], [5.0, 9.0, 1.0])
    np.testing.assert_allclose(stats["mcf_mean"], [250.0, 20.0, 50.0])
    # linear percentile: pose 0 sorted [100, 200, 300, 400], rank 0.95 * 3 = 2.85 -> 300 + 0.85 * 100
    np.testing.assert_allclose(stats["mcf_p95"], [385.0, 29.0, 50.0])


def test_freefall_pose_stats_missing_pose_named():
    with pytest.raises(ValueError, match=r"1 of 3 poses have no episodes: 1"):
        freefall_pose_stats([0, 2], [1.0, 1.0], [0, 0], [1.0, 1.0], num_poses=3)


def test_freefall_pose_stats_shape_mismatch():
    with pytest.raises(ValueError, match="mcf has shape"):
        freefall_pose_stats([0, 1], [1.0, 1.0], [0, 0], [1.0], num_poses=2)


def test_freefall_csv_round_trip(tmp_path, grid):
    features, _ = _blobs()
    stats = _stats_from_features(features)
    path = write_freefall_csv(tmp_path / "freefall.csv", grid, stats)
    header = path.read_text().splitlines()[0].split(",")
    assert header[:9] == [
        "pose_id",
        "i1",
        "i2",
        "i3",
        "i4",
        "q_shoulder_sagittal",
        "q_shoulder_frontal",
        "q_shoulder_transversal",
        "q_elbow",
    ]
    for loaded in (read_freefall_csv(path), read_freefall_csv(path, grid=grid)):
        assert set(loaded) == {"episodes", *STAT_NAMES}
        for name, values in stats.items():
            np.testing.assert_array_equal(loaded[name], values)
    assert not list(tmp_path.glob("*.tmp"))


def test_freefall_csv_malformed(tmp_path, grid):
    features, _ = _blobs()
    path = write_freefall_csv(tmp_path / "freefall.csv", grid, _stats_from_features(features))
    lines = path.read_text().splitlines()

    truncated = tmp_path / "truncated.csv"
    truncated.write_text("\n".join(lines[:-1]) + "\n")
    with pytest.raises(FreefallFileError, match="624 data rows"):
        read_freefall_csv(truncated)

    bad_header = tmp_path / "header.csv"
    bad_header.write_text("\n".join([lines[0].replace("mcf_p95", "mcf_max"), *lines[1:]]) + "\n")
    with pytest.raises(FreefallFileError, match="header"):
        read_freefall_csv(bad_header)

    bad_value = tmp_path / "value.csv"
    bad_value.write_text("\n".join([lines[0], lines[1].replace(",20,", ",twenty,"), *lines[2:]]) + "\n")
    with pytest.raises(FreefallFileError, match="not a number"):
        read_freefall_csv(bad_value)

    ragged = tmp_path / "ragged.csv"
    ragged.write_text("\n".join([lines[0], lines[1], lines[2] + ",1.0", *lines[3:]]) + "\n")
    with pytest.raises(FreefallFileError, match="line 3 has a number of fields"):
        read_freefall_csv(ragged)

    other_grid = PoseGrid(LOWER, UPPER + 0.1)
    with pytest.raises(FreefallFileError, match="differ from the expected grid"):
        read_freefall_csv(path, grid=other_grid)

    with pytest.raises(FreefallFileError, match=FREEFALL_COMMAND):
        read_freefall_csv(tmp_path / "missing.csv")


# ---------------------------------------------------------------------------- K-means sweep


def test_well_separated_blobs_recovered(sweep):
    _, truth = _blobs()
    result = sweep.results[4]
    assert adjusted_rand_score(truth, result.labels) == 1.0
    np.testing.assert_array_equal(np.sort(result.sizes), [156, 156, 156, 157])
    # the highest-force cluster is the blob with the largest p95 Mcf
    highest = result.highest_force_cluster
    assert np.all(truth[result.labels == highest] == 3)
    np.testing.assert_allclose(result.centroids[highest], CENTRES[3], rtol=0.02)
    np.testing.assert_allclose(result.cluster_mcf_p95[highest], result.centroids[highest, 2])


def test_centroids_in_both_units(sweep):
    result = sweep.results[6]
    np.testing.assert_allclose(
        result.centroids, result.centroids_standardized * sweep.scaler_scale + sweep.scaler_mean
    )


def test_silhouette_in_range(sweep):
    assert sweep.ks == KS
    scores = [sweep.results[k].silhouette for k in KS]
    assert all(-1.0 <= s <= 1.0 for s in scores)
    assert max(scores) == sweep.results[4].silhouette


def test_same_seed_same_labels(sweep):
    features, _ = _blobs()
    again = cluster_poses(_stats_from_features(features), ks=KS, seed=0, n_init=4)
    for k in KS:
        np.testing.assert_array_equal(again.results[k].labels, sweep.results[k].labels)


def test_invalid_ks_refused():
    features, _ = _blobs(num_poses=10)
    with pytest.raises(ValueError, match=r"\[1, 10\].*2 to 9"):
        cluster_poses(features, ks=[1, 10, 4])


# ---------------------------------------------------------------------------- clustering object and file


def test_cluster_of_and_poses_of(clustering, grid):
    labels = clustering.result(12).labels
    assert clustering.cluster_of(grid.poses[17], 12) == labels[17]
    np.testing.assert_array_equal(clustering.cluster_of(grid.poses, 12), labels)
    # a continuous pose inside pose 17's intervals, as a symmetric 14-joint pose
    lo, hi = grid.interval_bounds[np.arange(4), grid.indices[17]].T
    q = np.random.default_rng(3).uniform(lo, hi)
    pose14 = np.concatenate([q, [0.0, 0.1, 0.2], q, [0.0, 0.1, 0.2]])
    assert clustering.cluster_of(pose14, 12) == labels[17]
    members = clustering.poses_of(12, int(labels[17]))
    assert 17 in members
    np.testing.assert_array_equal(clustering.cluster_of(grid.poses[members], 12), labels[17])
    assert clustering.chosen("large") is clustering.result(4)


def test_unknown_k_and_cluster(clustering, grid):
    with pytest.raises(UnknownClusterError, match=r"k=5.*\[2, 4, 6, 12\]"):
        clustering.result(5)
    with pytest.raises(UnknownClusterError, match=r"12 for k=12.*0 to 11"):
        clustering.poses_of(12, 12)
    with pytest.raises(UnknownClusterError, match="small"):
        clustering.chosen("small")
    with pytest.raises(PoseError, match="elbow"):
        clustering.cluster_of(UPPER + [0.0, 0.0, 0.0, 1.0], 4)
    with pytest.raises(PoseError, match="symmetric"):
        clustering.cluster_of(np.arange(14) * 0.01, 4)


def test_chosen_sizes_must_be_swept(grid, sweep):
    with pytest.raises(ValueError, match="not in the sweep"):
        Clustering(model_id="m", grid=grid, sweep=sweep)  # default small=52 was not swept


def test_json_round_trip(tmp_path, clustering, grid):
    path = clustering.save(tmp_path / "results" / "clusters.json")
    loaded = load_clustering(path, expected_model_id="model-abc", expected_grid=grid)
    assert loaded.model_id == "model-abc"
    assert loaded.grid == grid
    assert loaded.ks == KS
    assert dict(loaded.chosen_sizes) == {"large": 4, "medium": 12}
    np.testing.assert_array_equal(loaded.sweep.scaler_mean, clustering.sweep.scaler_mean)
    for k in KS:
        a, b = clustering.result(k), loaded.result(k)
        np.testing.assert_array_equal(a.labels, b.labels)
        np.testing.assert_array_equal(a.centroids, b.centroids)
        np.testing.assert_array_equal(a.centroids_standardized, b.centroids_standardized)
        np.testing.assert_array_equal(a.sizes, b.sizes)
        assert a.silhouette == b.silhouette
        assert a.highest_force_cluster == b.highest_force_cluster
    data = json.loads(path.read_text())
    assert data["metadata"]["chosen_sizes"] == {"large": 4, "medium": 12}
    assert len(data["clusterings"]["12"]["labels"]) == 625


def test_wrong_model_or_grid_refused(tmp_path, clustering):
    path = clustering.save(tmp_path / "clusters.json")
    with pytest.raises(ClusteringFileError, match=r"'model-abc'.*'model-xyz'"):
        load_clustering(path, expected_model_id="model-xyz")
    other = PoseGrid(LOWER, UPPER, num_values=3)
    with pytest.raises(ClusteringFileError, match=r"5 values per joint.*3 values per joint"):
        load_clustering(path, expected_grid=other)


def test_missing_file_says_how_to_create(tmp_path):
    with pytest.raises(ClusteringFileError) as error:
        load_clustering(tmp_path / "clusters.json")
    assert FREEFALL_COMMAND in str(error.value) and CLUSTER_COMMAND in str(error.value)


def test_malformed_files_refused(tmp_path, clustering):
    bad_json = tmp_path / "bad.json"
    bad_json.write_text("{not json")
    with pytest.raises(ClusteringFileError, match="not valid JSON"):
        load_clustering(bad_json)

    data = clustering.to_json_dict()
    del data["metadata"]["scaler"]
    missing_key = tmp_path / "missing_key.json"
    missing_key.write_text(json.dumps(data))
    with pytest.raises(ClusteringFileError, match="missing key 'scaler' in metadata"):
        load_clustering(missing_key)

    stranger = tmp_path / "hello.json"  # valid JSON, another file altogether: the fix is named
    stranger.write_text('{"hello": 1}')
    with pytest.raises(ClusteringFileError, match="missing key 'format'") as error:
        load_clustering(stranger)
    # outside the checkout git cannot bring it back: the fix is to re-create it, not `git checkout`
    assert "git checkout" not in str(error.value) and CLUSTER_COMMAND in str(error.value)

    data = clustering.to_json_dict()
    data["clusterings"]["4"]["labels"] = data["clusterings"]["4"]["labels"][:-1]
    short = tmp_path / "short.json"
    short.write_text(json.dumps(data))
    with pytest.raises(ClusteringFileError, match=r"clusterings.4.labels has shape \(624,\)"):
        load_clustering(short)


# ---------------------------------------------------------------------------- figures


def test_figures_written(tmp_path, clustering):
    features, _ = _blobs()
    silhouette = plot_silhouette(clustering, tmp_path / "silhouette.png")
    feature_space = plot_feature_space(
        _stats_from_features(features), clustering.result(12).labels, tmp_path / "features_k12.png"
    )
    for path in (silhouette, feature_space):
        assert path.is_file() and path.stat().st_size > 1000
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_feature_space_figure_colours_clusters_apart_and_names_the_bodies():
    """The committed k = 12 clustering: 12 qualitative colours at least 0.25 apart in RGB (the two
    beyond tab10 also another marker), the same in every panel; the impact-body ticks are the
    model's body names."""
    from matplotlib.colors import to_rgb

    from warpfall import paths
    from warpfall.sim.env import RobotLayout, load_robot_builder
    from warpfall.sim.scenarios import pose_grid

    # no grid check: the committed study may predate the moved starts (docs/POSES.md), which the
    # clustering refuses; the figure needs only its statistics
    stats = read_freefall_csv(paths.RESULTS / "freefall.csv")
    assert len(stats["mcf_p95"]) == pose_grid().num_poses
    labels = load_clustering(paths.RESULTS / "clusters.json").result(12).labels
    names = RobotLayout.from_builder(load_robot_builder()).body_names
    assert names[:2] == ("base", "ball") and len(names) == 28  # docs/ROBOT.md's order
    fig = feature_space_figure(stats, labels, body_names=names)
    styles = cluster_styles(12)
    colors = [to_rgb(c) for c, _ in styles]
    assert len(set(colors)) == 12
    assert [m for _, m in styles] == ["o"] * 10 + ["^"] * 2
    assert (
        min(np.linalg.norm(np.subtract(a, b)) for i, a in enumerate(colors) for b in colors[i + 1 :]) > 0.25
    )
    panels = fig.axes[:3]
    for ax in panels:
        assert len(ax.collections) == 12
        drawn = [to_rgb(c.get_facecolor()[0]) for c in ax.collections]
        np.testing.assert_allclose(drawn, colors)
    for ax in (panels[0], panels[2]):  # impact body on the vertical axis
        assert "impact body" in ax.get_ylabel()
        assert [t.get_text() for t in ax.get_yticklabels()] == list(names)
        np.testing.assert_array_equal(ax.get_yticks(), np.arange(len(names)))
    assert [t.get_text() for t in fig.legends[0].get_texts()] == [str(c) for c in range(12)]
    with pytest.raises(ValueError, match="beyond the 5 body names"):
        feature_space_figure(stats, labels, body_names=names[:5])
