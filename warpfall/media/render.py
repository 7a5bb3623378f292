"""Fall videos rendered headless on the CPU: MuJoCo's offscreen renderer beside a force trace.

Each :class:`~warpfall.media.recording.Recording` is posed on the single-world MuJoCo model that
Newton's :class:`~newton.solvers.SolverMuJoCo` exports for the robot (``mj_kinematics`` from the
recorded joint coordinates); two panels stand above the contact-force trace (``max_b |cf_bz|``
over the damage bodies, the curve whose maximum is Mcf) with the impact body named and a time
cursor (matplotlib, Agg). Frames are encoded with imageio-ffmpeg (H.264 MP4) and Pillow (GIF).

Headless GL: :func:`use_headless_gl` picks ``MUJOCO_GL`` (``osmesa`` where libOSMesa is installed,
else Mesa's surfaceless ``egl``); it must run before MuJoCo is first imported, so the CLI calls it
first thing.
"""

from __future__ import annotations

import ctypes.util
import math
import os
import sys
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from warpfall.media.recording import Recording


def use_headless_gl() -> str:
    """Set ``MUJOCO_GL`` for headless rendering unless it is set (or MuJoCo is already imported)."""
    if "MUJOCO_GL" not in os.environ and "mujoco" not in sys.modules:
        os.environ["MUJOCO_GL"] = "osmesa" if ctypes.util.find_library("OSMesa") else "egl"
    return os.environ.get("MUJOCO_GL", "")


class GLUnavailableError(RuntimeError):
    """No headless OpenGL context could be created for MuJoCo's renderer."""


@dataclass
class VideoConfig:
    """Layout and timing of a fall video. ``slow``: playback slow-down (2 = half speed)."""

    panel_w: int = 480
    panel_h: int = 352
    plot_h: int = 224
    fps: float = 25.0
    slow: float = 2.0
    hold_s: float = 0.8  # [s of video] the last frame held at the end
    distance: float = 3.0  # camera distance [m]
    elevation: float = -20.0  # [deg]
    side_deg: float = 90.0  # camera azimuth from the fall direction [deg] (90: straight side view)
    crf: int = 24  # H.264 quality (lower: better, larger)
    gif_scale: float = 0.5
    gif_every: int = 2  # every n-th video frame goes into the GIF
    panels: int = 2  # views side by side: free fall and one policy (write_video sets it per video)

    @property
    def size(self) -> tuple[int, int]:
        """Frame (width, height) in pixels."""
        return self.panels * self.panel_w, self.panel_h + self.plot_h


def frame_times(duration: float, cfg: VideoConfig) -> np.ndarray:
    """Simulation time [s] shown by each video frame: ``duration`` slowed by ``cfg.slow``, then a hold."""
    step = 1.0 / (cfg.fps * cfg.slow)
    n = int(math.floor(duration / step + 1e-6)) + 1
    hold = int(round(cfg.hold_s * cfg.fps))
    return np.concatenate([np.arange(n) * step, np.full(hold, (n - 1) * step)])


# --------------------------------------------------------------------------------------------- model

_BODY_COLOURS = {
    "base": (0.30, 0.32, 0.36),
    "ball": (0.12, 0.12, 0.14),
    "omniwheel": (0.55, 0.55, 0.58),
    "torso": (0.92, 0.92, 0.90),
    "neck_link": (0.6, 0.6, 0.62),
    "head": (0.95, 0.95, 0.95),
    "r_": (0.20, 0.45, 0.80),
    "l_": (0.95, 0.55, 0.15),
}
CONTACT_RGBA = (0.90, 0.10, 0.10, 1.0)


def body_colour(name: str) -> tuple[float, float, float]:
    for key, c in _BODY_COLOURS.items():
        if name == key or name.startswith(key):
            return c
    return (0.6, 0.6, 0.6)


def export_mjcf(path: Path) -> Path:
    """The single-world MJCF that Newton's SolverMuJoCo builds from ``models/miroki.usda``."""
    import newton

    from warpfall.sim.usd_import import load_robot_builder

    b = newton.ModelBuilder(up_axis=newton.Axis.Z)
    newton.solvers.SolverMuJoCo.register_custom_attributes(b)
    b.add_builder(load_robot_builder())
    b.add_ground_plane()
    model = b.finalize(device="cpu")
    newton.solvers.SolverMuJoCo(model, use_mujoco_cpu=True, save_to_mjcf=str(path))
    return path


class FallScene:
    """The MuJoCo render model of the robot, posed from :class:`Recording` samples.

    The model is Newton's own MuJoCo export (the simulated geometry), with a checkered ground,
    lights, a sky gradient and colours added. ``pose(rec, i)`` maps the Newton joint coordinates of
    sample ``i`` to ``qpos`` (free and ball joint quaternions xyzw -> wxyz) and runs ``mj_kinematics``.
    """

    def __init__(self, width: int, height: int):
        import mujoco
        import newton

        from warpfall.sim.usd_import import load_robot_builder, short_names

        self.mj = mujoco
        with tempfile.TemporaryDirectory() as tmp:
            spec = mujoco.MjSpec.from_file(str(export_mjcf(Path(tmp) / "miroki.xml")))
        spec.visual.global_.offwidth = max(width, 640)
        spec.visual.global_.offheight = max(height, 480)
        spec.visual.quality.shadowsize = 2048
        spec.visual.headlight.ambient = [0.4, 0.4, 0.4]
        spec.visual.headlight.diffuse = [0.5, 0.5, 0.5]
        spec.visual.headlight.specular = [0.05, 0.05, 0.05]
        spec.add_texture(
            name="sky",
            type=mujoco.mjtTexture.mjTEXTURE_SKYBOX,
            builtin=mujoco.mjtBuiltin.mjBUILTIN_GRADIENT,
            rgb1=[0.55, 0.7, 0.9],
            rgb2=[0.95, 0.97, 1.0],
            width=256,
            height=256,
        )
        spec.add_texture(
            name="grid",
            type=mujoco.mjtTexture.mjTEXTURE_2D,
            builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER,
            rgb1=[0.86, 0.86, 0.84],
            rgb2=[0.70, 0.72, 0.74],
            mark=mujoco.mjtMark.mjMARK_EDGE,
            markrgb=[0.35, 0.35, 0.35],
            width=256,
            height=256,
        )
        mat = spec.add_material(
            name="grid", texrepeat=[2.0, 2.0], texuniform=True, reflectance=0.0, specular=0.1, shininess=0.1
        )
        mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = "grid"
        for g in spec.geoms:
            if g.type == mujoco.mjtGeom.mjGEOM_PLANE:
                g.material = "grid"
                g.rgba = [1.0, 1.0, 1.0, 1.0]
                g.size = [30.0, 30.0, 0.1]
        spec.worldbody.add_light(
            type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL,
            dir=[-0.3, 0.2, -1.0],
            pos=[0.0, 0.0, 5.0],
            diffuse=[0.7, 0.7, 0.7],
            specular=[0.1, 0.1, 0.1],
            castshadow=True,
        )
        self.model = m = spec.compile()
        self.data = mujoco.MjData(m)

        # Newton body / joint order of one robot, and the MuJoCo ids by name
        b = load_robot_builder()
        self.body_names = tuple(short_names(b.body_label))
        mj_body = {mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, i): i for i in range(m.nbody)}
        self.mj_body_of = np.array([mj_body["_miroki_" + n] for n in self.body_names])
        perm = np.full(m.nq, -1, np.int64)
        self.ball_joints: list[tuple[int, int, int, np.ndarray]] = []
        free, ball, fixed = (
            int(newton.JointType.FREE),
            int(newton.JointType.BALL),
            int(newton.JointType.FIXED),
        )
        for j, lbl in enumerate(b.joint_label):
            kind = int(b.joint_type[j])
            if kind == fixed:
                continue  # no coordinates (the torso is welded to the base in both models)
            jid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, lbl.replace("/", "_"))
            if jid < 0:
                raise RuntimeError(f"joint {lbl} has no MuJoCo counterpart in the exported model")
            s = b.joint_q_start[j]
            a = m.jnt_qposadr[jid]
            if kind == free:
                perm[a : a + 7] = [s, s + 1, s + 2, s + 6, s + 3, s + 4, s + 5]
            elif kind == ball:
                perm[a : a + 4] = [s + 3, s, s + 1, s + 2]
                # Newton's ball coordinates live in the joint frame (rotated by the USD joint's
                # localRot), MuJoCo's in the body frame: pose the ball from the body transforms
                child = b.joint_child[j]
                self.ball_joints.append(
                    (a, b.joint_parent[j], child, m.body_quat[mj_body["_miroki_" + self.body_names[child]]])
                )
            else:
                perm[a] = s
        if (perm < 0).any():
            raise RuntimeError("some MuJoCo coordinates have no Newton joint coordinate")
        self.qpos_perm = perm
        self.geom_body = np.full(m.ngeom, -1, np.int64)  # Newton body index of every robot geom
        newton_of_mj = {int(mb): i for i, mb in enumerate(self.mj_body_of)}
        for g in range(m.ngeom):
            nb = newton_of_mj.get(int(m.geom_bodyid[g]), -1)
            self.geom_body[g] = nb
            if nb >= 0:
                m.geom_rgba[g] = (*body_colour(self.body_names[nb]), 1.0)
        self.base_rgba = m.geom_rgba.copy()

    def pose(self, rec: Recording, i: int, touch_threshold: float = 1.0) -> None:
        """Pose the model at sample ``i`` and tint the bodies in ground contact (damage bodies)."""
        if tuple(rec.body_names) != self.body_names:
            raise ValueError("the recording's bodies are not the render model's; re-record it")
        self.data.qpos[:] = rec.joint_q[i, self.qpos_perm]
        mj = self.mj
        for a, parent, child, q_offset in self.ball_joints:
            qp, qc = (np.roll(rec.body_q[i, k, 3:7].astype(np.float64), 1) for k in (parent, child))
            rel, inv = np.zeros(4), np.zeros(4)
            mj.mju_negQuat(inv, qp)
            mj.mju_mulQuat(rel, inv, qc)  # child in the parent frame
            mj.mju_negQuat(inv, q_offset)
            mj.mju_mulQuat(self.data.qpos[a : a + 4], inv, rel)
        self.mj.mj_kinematics(self.model, self.data)
        rgba = self.base_rgba.copy()
        touching = (np.abs(rec.contact_fz[i]) > touch_threshold) & rec.damage_mask()
        hit = (self.geom_body >= 0) & touching[np.maximum(self.geom_body, 0)]
        rgba[hit] = CONTACT_RGBA
        self.model.geom_rgba[:] = rgba

    def body_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """World positions ``(B, 3)`` and quaternions ``(B, 4)`` (w, x, y, z) of the posed bodies."""
        return self.data.xpos[self.mj_body_of].copy(), self.data.xquat[self.mj_body_of].copy()


def fall_azimuth(rec: Recording) -> float:
    """Horizontal direction [deg] in which the head moved away from the ball's start."""
    h, b = rec.body_names.index("head"), rec.body_names.index("ball")
    d = rec.body_q[-1, h, :2] - rec.body_q[0, b, :2]
    return math.degrees(math.atan2(d[1], d[0])) if np.linalg.norm(d) > 1e-3 else 0.0


class PanelRenderer:
    """``mujoco.Renderer`` of one panel with a camera following the robot of a recording."""

    def __init__(self, scene: FallScene, cfg: VideoConfig):
        import mujoco

        self.scene, self.cfg = scene, cfg
        try:
            self.renderer = mujoco.Renderer(scene.model, cfg.panel_h, cfg.panel_w)
        except Exception as exc:  # no display, no OSMesa/EGL: say which backend failed
            raise GLUnavailableError(
                f"MuJoCo cannot open a headless GL context (MUJOCO_GL={os.environ.get('MUJOCO_GL')!r}): "
                f"{type(exc).__name__}: {exc}. Install libosmesa6 (apt-get install libosmesa6) and set "
                "MUJOCO_GL=osmesa, or use MUJOCO_GL=egl with Mesa's EGL, before importing mujoco"
            ) from exc
        self.cam = mujoco.MjvCamera()
        self.cam.type = mujoco.mjtCamera.mjCAMERA_FREE
        self.cam.distance, self.cam.elevation = cfg.distance, cfg.elevation
        self.option = mujoco.MjvOption()

    def render(self, rec: Recording, i: int, azimuth: float) -> np.ndarray:
        self.scene.pose(rec, i)
        names = rec.body_names
        # follow the robot: the middle of ball and head (horizontally), at a fixed height
        c = 0.5 * (rec.body_q[i, names.index("ball"), :2] + rec.body_q[i, names.index("torso"), :2])
        self.cam.lookat[:] = (c[0], c[1], 0.45)
        self.cam.azimuth = azimuth
        self.renderer.update_scene(self.scene.data, camera=self.cam, scene_option=self.option)
        return self.renderer.render().copy()

    def close(self) -> None:
        self.renderer.close()


# --------------------------------------------------------------------------------------------- frames


class FrameComposer:
    """The frame layout: two panels side by side over the contact-force plot (matplotlib Agg)."""

    def __init__(self, recs: list[Recording], titles: list[str], cfg: VideoConfig):
        from matplotlib.figure import Figure

        self.cfg = cfg
        W, H = cfg.size
        dpi = 100
        self.fig = fig = Figure(figsize=(W / dpi, H / dpi), dpi=dpi, facecolor="white")
        from matplotlib.backends.backend_agg import FigureCanvasAgg

        self.canvas = FigureCanvasAgg(fig)
        ph = cfg.panel_h / H
        self.images, self.clock = [], []
        blank = np.zeros((cfg.panel_h, cfg.panel_w, 3), np.uint8)
        for k, (rec, title) in enumerate(zip(recs, titles, strict=True)):
            ax = fig.add_axes((k / len(recs), 1 - ph, 1 / len(recs), ph))
            ax.set_axis_off()
            self.images.append(ax.imshow(blank, interpolation="nearest", aspect="auto"))
            st = rec.stats
            ax.text(
                0.02,
                0.97,
                title,
                transform=ax.transAxes,
                va="top",
                fontsize=11,
                fontweight="bold",
                bbox={"facecolor": "white", "alpha": 0.75, "edgecolor": "none", "pad": 2},
            )
            ax.text(
                0.02,
                0.89,
                f"Mcf {st['mcf']:.0f} N on {rec.impact_body_name()} at {st['impact_time']:.2f} s",
                transform=ax.transAxes,
                va="top",
                fontsize=9,
                bbox={"facecolor": "white", "alpha": 0.75, "edgecolor": "none", "pad": 2},
            )
        self.time_text = fig.text(
            0.5,
            1 - ph + 0.012,
            "",
            ha="center",
            va="bottom",
            fontsize=10,
            bbox={"facecolor": "white", "alpha": 0.8, "edgecolor": "none", "pad": 2},
        )
        ax = fig.add_axes((60 / W, 34 / H, 1 - 72 / W, (cfg.plot_h - 34 - 26) / H))
        colours = ["#555555", "#d95f02", "#1b9e77"]
        top = 1.0
        for k, (rec, title, col) in enumerate(zip(recs, titles, colours, strict=False)):
            y = rec.max_fz()
            top = max(top, float(y.max()))
            st = rec.stats
            label = title
            if st["mcf"] > 0:
                label = (
                    f"{title}: Mcf {st['mcf']:.0f} N, {rec.impact_body_name()} at {st['impact_time']:.2f} s"
                )
            ax.plot(rec.times, y, color=col, linewidth=1.3, label=label)
            if st["mcf"] > 0:  # the impact: marker and body name (left of it for the first trace)
                ax.plot([st["impact_time"]], [st["mcf"]], "v", color=col, markersize=6)
                ax.annotate(
                    rec.impact_body_name(),
                    (st["impact_time"], st["mcf"]),
                    xytext=(-6 if k == 0 else 6, 3),
                    textcoords="offset points",
                    fontsize=8,
                    color=col,
                    ha="right" if k == 0 else "left",
                    fontweight="bold",
                )
        t_end = max(r.duration for r in recs)
        ax.set_xlim(0.0, max(t_end, 1e-3))
        ax.set_ylim(0.0, top * 1.3)
        ax.set_xlabel("time [s]", fontsize=8, labelpad=1)
        ax.set_ylabel("max$_b$ |cf$_z$| [N]", fontsize=8)
        ax.tick_params(labelsize=7)
        ax.grid(alpha=0.3)
        # the legend on the side away from the highest peak
        peak = max(recs, key=lambda r: r.stats["mcf"]).stats
        late = peak["mcf"] > 0 and peak["impact_time"] > 0.5 * max(t_end, 1e-3)
        ax.legend(fontsize=7.5, loc="upper left" if late else "upper right", frameon=True, framealpha=0.85)
        self.cursor = ax.axvline(0.0, color="k", linewidth=0.8, alpha=0.7)

    def compose(self, panels: list[np.ndarray], t: float) -> np.ndarray:
        for im, p in zip(self.images, panels, strict=True):
            im.set_data(p)
        self.cursor.set_xdata([t, t])
        speed = "real time" if self.cfg.slow == 1 else f"slowed x{self.cfg.slow:g}"
        self.time_text.set_text(f"t = {t:5.2f} s   ({speed})")
        self.canvas.draw()
        return np.asarray(self.canvas.buffer_rgba())[..., :3].copy()


def render_frames(
    recs: list[Recording], titles: list[str], cfg: VideoConfig, azimuth: float | None = None
) -> Iterator[tuple[float, np.ndarray]]:
    """``(time, frame)`` for every video frame: each recording in its panel, the plot below."""
    scene = FallScene(cfg.panel_w, cfg.panel_h)
    panel = PanelRenderer(scene, cfg)
    if azimuth is None:
        azimuth = fall_azimuth(recs[0]) + cfg.side_deg
    composer = FrameComposer(recs, titles, cfg)
    try:
        for t in frame_times(max(r.duration for r in recs), cfg):
            shots = [panel.render(r, r.index_at(t), azimuth) for r in recs]
            yield float(t), composer.compose(shots, float(t))
    finally:
        panel.close()


def write_video(
    recs: list[Recording],
    titles: list[str],
    mp4: Path,
    cfg: VideoConfig | None = None,
    gif: Path | None = None,
    frames_dir: Path | None = None,
) -> dict:
    """Render and encode the video (and GIF); ``frames_dir`` gets PNGs of the first, impact, last frames.

    Returns ``{"mp4": path, "gif": path | None, "frames": n, "size": (w, h)}``.
    """
    import imageio.v2 as imageio
    from PIL import Image

    cfg = replace(cfg or VideoConfig(), panels=len(recs))
    mp4 = Path(mp4)
    mp4.parent.mkdir(parents=True, exist_ok=True)
    impacts = sorted({round(float(r.stats["impact_time"]), 3) for r in recs if r.stats.get("mcf", 0) > 0})
    keep: dict[str, np.ndarray] = {}
    gif_frames: list[Image.Image] = []
    n = 0
    tmp = mp4.with_name(f".{mp4.stem}.tmp.mp4")
    writer = imageio.get_writer(
        tmp,
        format="FFMPEG",
        mode="I",
        fps=cfg.fps,
        codec="libx264",
        pixelformat="yuv420p",
        quality=None,
        macro_block_size=16,
        output_params=["-crf", str(cfg.crf), "-preset", "slow"],
        ffmpeg_log_level="error",
    )
    last_t = None
    try:
        for t, frame in render_frames(recs, titles, cfg):
            writer.append_data(frame)
            if n == 0:
                keep["first"] = frame
            for k, ti in enumerate(impacts):
                if f"impact{k}" not in keep and t >= ti:
                    keep[f"impact{k}"] = frame
            if gif is not None and n % cfg.gif_every == 0 and t != last_t:
                im = Image.fromarray(frame)
                size = (round(frame.shape[1] * cfg.gif_scale), round(frame.shape[0] * cfg.gif_scale))
                gif_frames.append(im.resize(size, Image.Resampling.LANCZOS))
            last_t = t
            keep["last"] = frame
            n += 1
    finally:
        writer.close()
    tmp.replace(mp4)
    if gif is not None:
        gif = Path(gif)
        pal = gif_frames[len(gif_frames) // 2].quantize(colors=128, method=Image.Quantize.MEDIANCUT)
        q = [f.quantize(palette=pal, dither=Image.Dither.NONE) for f in gif_frames]
        # the held end: one long frame
        ms = int(round(1000.0 * cfg.gif_every / cfg.fps))
        durations = [ms] * len(q)
        durations[-1] = ms + int(1000 * cfg.hold_s)
        q[0].save(gif, save_all=True, append_images=q[1:], duration=durations, loop=0, optimize=True)
    if frames_dir is not None:
        frames_dir = Path(frames_dir)
        frames_dir.mkdir(parents=True, exist_ok=True)
        for k, f in keep.items():
            Image.fromarray(f).save(frames_dir / f"{mp4.stem}_{k}.png")
    return {"mp4": mp4, "gif": gif, "frames": n, "size": cfg.size}
