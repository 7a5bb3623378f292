"""Fall recordings, their MuJoCo rendering to MP4/GIF and their USD export (CPU, headless GL).

The renderer needs a headless OpenGL (OSMesa: ``apt-get install libosmesa6``, or Mesa's EGL);
``.ci/run`` installs OSMesa. Without one the rendering tests are skipped with that reason; the
recording and USD tests never need it. ``WARPFALL_REQUIRE_GL=1`` (set by ``.ci/run``) turns
that skip into a failure.
"""

from __future__ import annotations

import math
import os

import numpy as np
import pytest

from warpfall.media import render, usd_anim, video
from warpfall.media.recording import Recording, record_episode

POSE, EPISODES = 312, 2
MAX_TIME = 0.16  # two control steps: 32 substeps + the reset state


@pytest.fixture(scope="module")
def gl():
    import mujoco

    m = mujoco.MjModel.from_xml_string("<mujoco><worldbody><geom size='0.1'/></worldbody></mujoco>")
    try:
        r = mujoco.Renderer(m, 32, 32)
    except Exception as exc:
        reason = (
            f"no headless GL for MuJoCo (MUJOCO_GL={os.environ.get('MUJOCO_GL')!r}): {exc}; "
            "install libosmesa6 (CI does, see .ci/run)"
        )
        if os.environ.get("WARPFALL_REQUIRE_GL", "0") != "0":  # CI: a missing renderer is a failure
            pytest.fail(reason)
        pytest.skip(reason)
    r.close()


@pytest.fixture(scope="module")
def pair() -> list[Recording]:
    """Free fall and a committed policy on the same pose, episode and seed, cut after 0.16 s."""
    return video.record_pair(POSE, 0, 0, "policies/single.pt", "cpu", episodes=EPISODES, max_time=MAX_TIME)


def test_recording_contents_and_round_trip(pair, tmp_path):
    free, pol = pair
    T = 1 + round(MAX_TIME / free.meta["physics_dt"])
    for r in pair:
        assert r.times.shape == (T,) and r.body_q.shape == (T, 28, 7) and r.contact_fz.shape == (T, 28)
        np.testing.assert_allclose(np.diff(r.times), 0.005, atol=1e-9)
        assert r.meta["pose_id"] == POSE and r.meta["episodes"] == EPISODES and not r.stats["finished"]
        # the statistics are the running maxima of the recorded trace
        assert r.max_fz().max() == pytest.approx(r.stats["mcf"], abs=1e-3)
        np.testing.assert_allclose(np.linalg.norm(r.body_q[:, :, 3:], axis=2), 1.0, atol=1e-5)
    # paired perturbation: the same reset state for free fall and the policy
    np.testing.assert_array_equal(free.body_q[0], pol.body_q[0])
    assert pol.label == "Single-policy w/o clustering information" and free.label == "free fall"
    path = pol.save(tmp_path / "rec.npz")
    back = Recording.load(path)
    for k in ("times", "body_q", "joint_q", "contact_fz"):
        np.testing.assert_array_equal(getattr(back, k), getattr(pol, k))
    assert back.body_names == pol.body_names and back.stats == pol.stats and back.meta == pol.meta


def test_recording_is_the_evaluated_episode():
    """The same key as the evaluation: episode 1 of pose 312 is not episode 0, and repeats exactly."""
    a = record_episode(POSE, 1, 0, None, "cpu", episodes=EPISODES, max_time=0.08)
    b = record_episode(POSE, 1, 0, None, "cpu", episodes=EPISODES, max_time=0.08)
    np.testing.assert_array_equal(a.body_q, b.body_q)
    c = record_episode(POSE, 0, 0, None, "cpu", episodes=EPISODES, max_time=0.08)
    assert not np.array_equal(a.body_q[0], c.body_q[0])  # another tilt


def test_render_model_is_posed_like_the_simulation(pair, gl):
    """MuJoCo's kinematics from the recorded joint coordinates reproduce the recorded body transforms."""
    scene = render.FallScene(160, 128)
    rec = pair[1]
    for i in range(0, len(rec.times), 8):
        scene.pose(rec, i)
        pos, quat = scene.body_pose()
        np.testing.assert_allclose(pos, rec.body_q[i, :, :3], atol=2e-5)
        q = np.concatenate([rec.body_q[i, :, 6:7], rec.body_q[i, :, 3:6]], axis=1)
        err = np.minimum(np.abs(quat - q).max(axis=1), np.abs(quat + q).max(axis=1))
        assert err.max() < 2e-5


def test_video_frame_count_and_size(pair, gl, tmp_path):
    import imageio.v2 as imageio
    import imageio.v3 as iio

    cfg = render.VideoConfig(panel_w=160, panel_h=128, plot_h=96, fps=25.0, slow=1.0, hold_s=0.2)
    expected = math.floor(MAX_TIME * 25.0 + 1e-6) + 1 + 5
    assert len(render.frame_times(pair[0].duration, cfg)) == expected
    res = render.write_video(
        pair,
        [r.label for r in pair],
        tmp_path / "fall.mp4",
        cfg,
        gif=tmp_path / "fall.gif",
        frames_dir=tmp_path / "png",
    )
    assert res["frames"] == expected and res["size"] == (320, 224)
    with imageio.get_reader(tmp_path / "fall.mp4", format="FFMPEG") as rd:
        assert rd.count_frames() == expected
        frames = np.stack([f for f in rd])  # noqa: C416  (list(reader) asks for an infinite len)
    assert frames.shape == (expected, 224, 320, 3)
    assert frames[0, :128].std() > 10  # a rendered scene, not a blank panel
    gif = iio.imread(tmp_path / "fall.gif", index=None)
    assert gif.shape[1:3] == (112, 160) and 1 <= gif.shape[0] <= expected
    assert (tmp_path / "png" / "fall_first.png").is_file() and (tmp_path / "png" / "fall_last.png").is_file()


def test_usd_time_samples_match_the_recording(pair, tmp_path):
    from pxr import Usd, UsdGeom

    rec = pair[1]
    path = usd_anim.export_usd(rec, tmp_path / "fall.usda")
    codes, names, q = usd_anim.read_usd_transforms(path)
    assert names == list(rec.body_names)
    np.testing.assert_array_equal(codes, np.arange(len(rec.times)))
    np.testing.assert_array_equal(q, rec.body_q)  # float32 samples, exactly
    stage = Usd.Stage.Open(str(path))
    assert stage.GetTimeCodesPerSecond() == pytest.approx(200.0)
    assert (stage.GetStartTimeCode(), stage.GetEndTimeCode()) == (0.0, float(len(rec.times) - 1))
    assert UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.z
    assert stage.GetPrimAtPath("/fall/torso/shape_0").IsA(UsdGeom.Capsule)
    assert stage.GetPrimAtPath("/fall/base/shape_0").IsA(UsdGeom.Cube)
    # the world pose of a body prim is the recorded transform (the orient op is the body rotation)
    xf = UsdGeom.Xformable(stage.GetPrimAtPath("/fall/head")).ComputeLocalToWorldTransform(Usd.TimeCode(10))
    head = rec.body_names.index("head")
    np.testing.assert_allclose(np.array(xf.ExtractTranslation()), rec.body_q[10, head, :3], atol=1e-6)
    # sub-sampled export: every 4th sample at 50 Hz, binary crate
    usdc = usd_anim.export_usd(rec, tmp_path / "fall.usdc", rate=50.0)
    codes50, _, q50 = usd_anim.read_usd_transforms(usdc)
    np.testing.assert_array_equal(q50, rec.body_q[::4])
    np.testing.assert_array_equal(codes50, np.arange(len(rec.body_q[::4])))
    with pytest.raises(ValueError, match="divide"):
        usd_anim.export_usd(rec, tmp_path / "bad.usda", rate=30.0)


def test_a_comparison_shows_free_fall_then_both_policies_each_titled_by_its_path(gl, tmp_path):
    """``--against``: three recordings of the same episode, free fall first; the two policies keep
    their own clustering and each gets its own USD file."""
    recs = video.record_pair(
        POSE,
        0,
        0,
        "policies/single.pt",
        "cpu",
        episodes=EPISODES,
        max_time=MAX_TIME,
        against="policies/curriculum.pt",
    )
    assert [r.label for r in recs] == ["free fall", "curriculum.pt", "single.pt"]
    assert recs[0].meta["method"] is None and recs[1].meta["method"] == "policies/curriculum.pt"
    np.testing.assert_array_equal(recs[0].body_q[0], recs[2].body_q[0])  # the same start
    cfg = render.VideoConfig(panel_w=96, panel_h=64, plot_h=64, fps=25.0, slow=1.0, hold_s=0.0)
    res = video.make_video(recs, tmp_path, "cmp", cfg, gif=False, usd_rate=50.0)
    assert res["size"] == (3 * 96, 128)
    assert [p.name for p in res["usd"]] == ["cmp_free_fall.usdc", "cmp_policy1.usdc", "cmp_policy2.usdc"]


def test_the_examples_readme_links_the_folders_beside_it(tmp_path):
    """Each subfolder with a README is linked under its heading, in name order; none, no section."""
    assert video.folder_links(tmp_path) == []
    readmes = (("catch_single", "# Single policy, before and after\n\ntext"), ("catch", "no heading"))
    for name, text in readmes:
        (tmp_path / name).mkdir()
        (tmp_path / name / "README.md").write_text(text)
    (tmp_path / "frames").mkdir()  # no README: not linked
    assert video.folder_links(tmp_path) == [
        "",
        "Beside these:",
        "",
        "- [`catch/`](catch/README.md): catch",
        "- [`catch_single/`](catch_single/README.md): Single policy, before and after",
    ]
