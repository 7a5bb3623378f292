"""Recordings as time-sampled USD stages (``/fall/<body>`` Xforms with the collision shapes) for usdview."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from warpfall.media.recording import Recording
from warpfall.media.render import body_colour
from warpfall.sim import robot


def _shape_prim(stage, path: str, sh: robot.Shape, colour):
    from pxr import Gf

    g = robot.define_shape_prim(stage, path, sh)
    if sh.kind == "sphere":
        r = sh.size[0]
        g.CreateExtentAttr([(-r, -r, -r), (r, r, r)])
    g.CreateDisplayColorAttr([Gf.Vec3f(*colour)])
    return g


def export_usd(rec: Recording, path: str | os.PathLike[str], rate: float | None = None) -> Path:
    """Write the recording as a time-sampled USD stage (``.usda`` text or ``.usdc`` binary).

    ``/fall/<body>`` is an Xform per body with ``xformOp:translate`` (float3) and ``xformOp:orient``
    (quatf) sampled at ``rate`` Hz (default: the recording's, 200 Hz); time code ``k`` is time
    ``k / rate`` s (``timeCodesPerSecond = rate``). Children are the body's collision shapes
    (:data:`warpfall.sim.robot.LINKS`); ``/fall/<body>.warpfall:contactFz`` holds the sampled vertical
    ground force [N]; the stage's ``customLayerData`` holds the episode statistics.
    """
    from pxr import Gf, Sdf, Usd, UsdGeom

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    src_rate = 1.0 / rec.dt if rec.dt > 0 else 200.0
    rate = src_rate if rate is None else float(rate)
    stride = src_rate / rate
    if abs(stride - round(stride)) > 1e-6 or stride < 1:
        raise ValueError(f"USD rate {rate} Hz must divide the recording rate {src_rate:g} Hz")
    idx = np.arange(0, len(rec.times), int(round(stride)))
    if path.exists():
        path.unlink()
    stage = Usd.Stage.CreateNew(str(path))
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.z)
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    stage.SetTimeCodesPerSecond(rate)
    stage.SetFramesPerSecond(rate)
    codes = np.round(rec.times[idx] * rate).astype(np.int64)
    stage.SetStartTimeCode(float(codes[0]))
    stage.SetEndTimeCode(float(codes[-1]))
    root = UsdGeom.Xform.Define(stage, "/fall")
    stage.SetDefaultPrim(root.GetPrim())
    stats = {k: (v if isinstance(v, (bool, str)) else float(v)) for k, v in rec.stats.items()}
    stage.GetRootLayer().customLayerData = {
        "warpfall": {
            **{k: v for k, v in rec.meta.items() if isinstance(v, (str, int, float))},
            **{f"stats_{k}": v for k, v in stats.items()},
            "method_path": rec.meta.get("method") or "",
            "method": rec.label,
        }
    }
    ground = UsdGeom.Mesh.Define(stage, "/ground")
    s = 4.0
    ground.CreatePointsAttr([(-s, -s, 0), (s, -s, 0), (s, s, 0), (-s, s, 0)])
    ground.CreateFaceVertexCountsAttr([4])
    ground.CreateFaceVertexIndicesAttr([0, 1, 2, 3])
    ground.CreateExtentAttr([(-s, -s, 0), (s, s, 0)])
    ground.CreateDisplayColorAttr([Gf.Vec3f(0.7, 0.72, 0.74)])
    links = {lk.name: lk for lk in robot.LINKS}
    for b, name in enumerate(rec.body_names):
        x = UsdGeom.Xform.Define(stage, f"/fall/{name}")
        tr = x.AddTranslateOp(UsdGeom.XformOp.PrecisionFloat)
        ori = x.AddOrientOp(UsdGeom.XformOp.PrecisionFloat)
        fz = x.GetPrim().CreateAttribute("warpfall:contactFz", Sdf.ValueTypeNames.Float)
        for k, i in zip(codes, idx, strict=True):
            q = rec.body_q[i, b]
            tc = Usd.TimeCode(float(k))
            tr.Set(Gf.Vec3f(float(q[0]), float(q[1]), float(q[2])), tc)
            ori.Set(Gf.Quatf(float(q[6]), float(q[3]), float(q[4]), float(q[5])), tc)
            fz.Set(float(rec.contact_fz[i, b]), tc)
        for n, sh in enumerate(links[name].shapes):
            _shape_prim(stage, f"/fall/{name}/shape_{n}", sh, body_colour(name))
    stage.GetRootLayer().Save()
    return path


def read_usd_transforms(path: str | os.PathLike[str]) -> tuple[np.ndarray, list[str], np.ndarray]:
    """Time codes ``(K,)``, body names and ``(K, B, 7)`` transforms (p, q xyzw) read back from a stage."""
    from pxr import Usd

    stage = Usd.Stage.Open(str(path))
    bodies = [p for p in stage.GetPrimAtPath("/fall").GetChildren()]
    codes = bodies[0].GetAttribute("xformOp:translate").GetTimeSamples()
    out = np.zeros((len(codes), len(bodies), 7), np.float32)
    for b, prim in enumerate(bodies):
        tr, ori = prim.GetAttribute("xformOp:translate"), prim.GetAttribute("xformOp:orient")
        for k, c in enumerate(codes):
            p, q = tr.Get(c), ori.Get(c)
            im = q.GetImaginary()
            out[k, b] = (p[0], p[1], p[2], im[0], im[1], im[2], q.GetReal())
    return np.asarray(codes), [p.GetName() for p in bodies], out
