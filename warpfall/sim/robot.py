"""Miroki-like humanoid ballbot: the one description of the robot, and its UsdPhysics writer.

Everything about the simulated robot is declared here, as data: the links (name, parent, joint,
mass, collision shape) and the joints (axis, range, effort and velocity limits, drive gains,
armature, friction, passive springs). :func:`write_usd` turns that data into
``models/miroki.usda``; ``python -m warpfall.sim.robot`` regenerates the file byte for byte, and
``python -m warpfall.sim.robot_docs --table`` prints the documentation table (body index -> name -> mass,
joint -> range -> limits) in the body order Newton gives the imported model.

Frame convention: Z up, X forward, Y to the robot's left. Every body frame is aligned with the
world axes in the rest pose (all joints at 0): the arms hang along the torso, palms inward.

Kinematic tree (28 bodies, 34 DOF)::

    base (free joint: the floating root)
    |- ball           spherical joint (passive, damped): the ball rolls under the base
    |- omniwheel_0..2 revolute (passive): three omniwheels pressing on the ball at 45 deg
    |- torso          fixed (a ballbot cannot bend)
       |- neck_link   revolute z, spring-damper  (neck yaw)
       |  |- head     revolute y, spring-damper  (neck pitch)
       |- r_/l_shoulder_sagittal_link  revolute  (actuated, 1)
          |- ..._shoulder_frontal_link revolute  (actuated, 2)
             |- ..._upper_arm          revolute  (actuated, 3: shoulder transversal)
                |- ..._forearm         revolute  (actuated, 4: elbow)
                   |- ..._wrist_1_link, _wrist_2_link, _hand (actuated, 5-7)
                      |- ..._finger_0..2 revolute, spring-damper (passive)

The omniwheel-ball rolling contact is modelled by the spherical joint between base and ball
(the wheels hold the ball against the base; they are passive during a fall, and the ball may
turn freely under the base, resisted by a viscous damper standing for the wheels' friction).
The three omniwheels are real bodies on passive axles, with mass and collision geometry, so that
they can hit the ground; their contact with the ball itself is filtered (it would jam the joint).

Mirroring: the left arm's joint axes are the mirror images of the right arm's
(``a_left = -M a_right`` with ``M = diag(1, -1, 1)``), so the same 7 joint values give the
mirrored pose. A symmetric pose is therefore one where left and right joint values are equal.
"""

from __future__ import annotations

import argparse
import hashlib
import math
from dataclasses import dataclass, field
from pathlib import Path

from warpfall.paths import USD_PATH

BALL_RADIUS = 0.12  # [m]
STANDING_HEIGHT = 1.15  # [m], ground to top of head
TOTAL_MASS = 30.0  # [kg]


@dataclass(frozen=True)
class Shape:
    """A collision shape in the body frame. ``kind`` is sphere, capsule (along ``axis``) or box."""

    kind: str
    size: tuple[float, ...]  # sphere (r,), capsule (r, half_length), box (hx, hy, hz) [m]
    pos: tuple[float, float, float] = (0.0, 0.0, 0.0)  # [m]
    axis: str = "Z"


@dataclass(frozen=True)
class Joint:
    """The joint that attaches a link to its parent, at ``Link.pos`` (world frame, rest pose).

    ``axis`` is a unit vector in the (world-aligned) parent frame; ``range`` in degrees.
    ``drive`` joints are actuated position servos (the 14 arm joints); the others are passive,
    with an optional spring (``stiffness`` [N m/rad], rest at 0) and ``damping`` [N m s/rad].
    """

    kind: str  # "free", "fixed", "spherical", "revolute"
    axis: tuple[float, float, float] = (0.0, 0.0, 1.0)
    range: tuple[float, float] | None = None  # [deg]; None: a continuous joint (omniwheels)
    drive: bool = False
    stiffness: float = 0.0  # drive ke for actuated joints, passive spring otherwise [N m/rad]
    damping: float = 0.0  # drive kd for actuated joints, passive damper otherwise [N m s/rad]
    effort: float = 0.0  # [N m], actuated joints only
    velocity: float = 0.0  # [rad/s], actuated joints only
    armature: float = 0.0  # reflected rotor inertia [kg m^2]
    friction: float = 0.0  # dry friction (MuJoCo frictionloss) [N m]


@dataclass(frozen=True)
class Link:
    name: str
    parent: str | None
    pos: tuple[float, float, float]  # body origin = joint anchor, world frame, rest pose [m]
    mass: float  # [kg]
    shapes: tuple[Shape, ...]
    joint: Joint
    filter_with: tuple[str, ...] = field(default=())  # non-adjacent links whose contact would jam


ARM_JOINT_NAMES = (
    "shoulder_sagittal",
    "shoulder_frontal",
    "shoulder_transversal",
    "elbow",
    "wrist_1",
    "wrist_2",
    "wrist_3",
)
"""The 7 joints of one arm, in the paper's order; the first 4 span the initial-pose grid."""

# Right-arm joint axes in the world-aligned rest frame; positive angles raise the arm forward (1),
# open it sideways away from the body (2), turn it outward (3) and bend the elbow forward (4).
_RIGHT_AXES = {
    "shoulder_sagittal": (0.0, -1.0, 0.0),
    "shoulder_frontal": (-1.0, 0.0, 0.0),
    "shoulder_transversal": (0.0, 0.0, -1.0),
    "elbow": (0.0, -1.0, 0.0),
    "wrist_1": (0.0, 0.0, -1.0),
    "wrist_2": (0.0, -1.0, 0.0),
    "wrist_3": (-1.0, 0.0, 0.0),
}

# joint -> (range [deg], effort [N m], max speed [rad/s], ke [N m/rad], kd [N m s/rad], armature, friction)
ARM_JOINT_PARAMS = {
    "shoulder_sagittal": ((-60.0, 180.0), 40.0, 3.0, 150.0, 6.0, 0.04, 0.3),
    "shoulder_frontal": ((0.0, 160.0), 40.0, 3.0, 150.0, 6.0, 0.04, 0.3),
    "shoulder_transversal": ((-90.0, 90.0), 25.0, 3.0, 80.0, 3.0, 0.02, 0.2),
    "elbow": ((0.0, 135.0), 25.0, 3.0, 80.0, 3.0, 0.02, 0.2),
    "wrist_1": ((-90.0, 90.0), 6.0, 4.0, 15.0, 0.4, 0.005, 0.05),
    "wrist_2": ((-60.0, 60.0), 6.0, 4.0, 15.0, 0.4, 0.005, 0.05),
    "wrist_3": ((-45.0, 45.0), 6.0, 4.0, 15.0, 0.4, 0.005, 0.05),
}

# arm geometry [m]
_SHOULDER_Y = 0.215
_SHOULDER_Z = 0.86
_UPPER_ARM = 0.24
_FOREARM = 0.20
_HAND = 0.09


def _mirror_axis(a: tuple[float, float, float]) -> tuple[float, float, float]:
    # a_left = -M a_right, M = diag(1, -1, 1): the rotation that mirrors R(a, q) about the xz-plane
    return (-a[0] + 0.0, a[1] + 0.0, -a[2] + 0.0)


def _arm(side: str) -> list[Link]:
    s = 1.0 if side == "l" else -1.0  # +y is the robot's left
    y = s * _SHOULDER_Y
    z_sh, z_el = _SHOULDER_Z, _SHOULDER_Z - _UPPER_ARM
    z_wr = z_el - _FOREARM
    p = f"{side}_"

    def joint(name: str) -> Joint:
        rng, effort, vel, ke, kd, arm, fr = ARM_JOINT_PARAMS[name]
        axis = _RIGHT_AXES[name] if side == "r" else _mirror_axis(_RIGHT_AXES[name])
        return Joint("revolute", axis, rng, True, ke, kd, effort, vel, arm, fr)

    finger_joint = Joint("revolute", (0.0, -s, 0.0), (0.0, 90.0), stiffness=0.8, damping=0.02, armature=2e-4)
    links = [
        Link(
            p + "shoulder_sagittal_link",
            "torso",
            (0.0, y, z_sh),
            0.45,
            (Shape("sphere", (0.055,)),),
            joint("shoulder_sagittal"),
        ),
        Link(
            p + "shoulder_frontal_link",
            p + "shoulder_sagittal_link",
            (0.0, y, z_sh),
            0.35,
            (Shape("capsule", (0.045, 0.02), (0.0, 0.0, -0.045)),),
            joint("shoulder_frontal"),
        ),
        Link(
            p + "upper_arm",
            p + "shoulder_frontal_link",
            (0.0, y, z_sh),
            0.85,
            (Shape("capsule", (0.045, 0.075), (0.0, 0.0, -0.135)),),
            joint("shoulder_transversal"),
            filter_with=(p + "shoulder_sagittal_link",),
        ),
        Link(
            p + "forearm",
            p + "upper_arm",
            (0.0, y, z_el),
            0.60,
            (Shape("capsule", (0.038, 0.07), (0.0, 0.0, -0.10)),),
            joint("elbow"),
        ),
        Link(
            p + "wrist_1_link",
            p + "forearm",
            (0.0, y, z_wr),
            0.12,
            (Shape("sphere", (0.032,)),),
            joint("wrist_1"),
        ),
        Link(
            p + "wrist_2_link",
            p + "wrist_1_link",
            (0.0, y, z_wr),
            0.12,
            (Shape("sphere", (0.030,), (0.0, 0.0, -0.01)),),
            joint("wrist_2"),
            filter_with=(p + "forearm",),
        ),
        Link(
            p + "hand",
            p + "wrist_2_link",
            (0.0, y, z_wr),
            0.30,
            (Shape("box", (0.035, 0.018, _HAND / 2), (0.0, 0.0, -0.055)),),
            joint("wrist_3"),
            filter_with=(p + "wrist_1_link", p + "forearm"),
        ),
    ]
    z_f = z_wr - 0.10
    for i, x in enumerate((0.022, 0.0, -0.022)):
        links.append(
            Link(
                p + f"finger_{i}",
                p + "hand",
                (x, y, z_f),
                0.04,
                (Shape("capsule", (0.009, 0.018), (0.0, 0.0, -0.027)),),
                finger_joint,
                filter_with=(p + "wrist_2_link",) + tuple(p + f"finger_{k}" for k in range(i)),
            )
        )
    return links


def _links() -> list[Link]:
    r = BALL_RADIUS
    links = [
        Link("base", None, (0.0, 0.0, 0.32), 9.0, (Shape("box", (0.13, 0.13, 0.07)),), Joint("free")),
        Link("ball", "base", (0.0, 0.0, r), 3.0, (Shape("sphere", (r,)),), Joint("spherical", damping=0.05)),
    ]
    # three omniwheels on the ball at 45 deg elevation, 120 deg apart
    rw = 0.035
    for i in range(3):
        phi = math.radians(90.0 + 120.0 * i)
        c45 = math.cos(math.radians(45.0))
        n = (c45 * math.cos(phi), c45 * math.sin(phi), c45)  # ball centre -> wheel centre
        t = (-math.sin(phi), math.cos(phi), 0.0)  # rolling direction
        axle = (n[1] * t[2] - n[2] * t[1], n[2] * t[0] - n[0] * t[2], n[0] * t[1] - n[1] * t[0])
        pos = tuple(round(v, 6) for v in (n[0] * (r + rw), n[1] * (r + rw), r + n[2] * (r + rw)))
        links.append(
            Link(
                f"omniwheel_{i}",
                "base",
                pos,
                0.3,
                (Shape("sphere", (rw,)),),
                Joint("revolute", tuple(round(v, 9) for v in axle), damping=0.01, armature=1e-3),
                filter_with=("ball",),
            )
        )
    links += [
        Link(
            "torso",
            "base",
            (0.0, 0.0, 0.66),
            0.0,  # mass: the remainder to TOTAL_MASS, below
            (Shape("capsule", (0.15, 0.16), (0.0, 0.0, 0.0)),),
            Joint("fixed"),
        ),
        Link(
            "neck_link",
            "torso",
            (0.0, 0.0, 0.93),
            0.25,
            (Shape("sphere", (0.04,)),),
            Joint("revolute", (0.0, 0.0, 1.0), (-60.0, 60.0), stiffness=60.0, damping=1.5, armature=0.01),
        ),
        Link(
            "head",
            "neck_link",
            (0.0, 0.0, 0.97),
            2.2,
            (Shape("sphere", (0.11,), (0.0, 0.0, STANDING_HEIGHT - 0.11 - 0.97)),),
            Joint("revolute", (0.0, 1.0, 0.0), (-25.0, 25.0), stiffness=80.0, damping=2.0, armature=0.01),
            filter_with=("torso",),
        ),
    ]
    links += _arm("r") + _arm("l")
    rest = sum(lk.mass for lk in links)
    return [
        Link(lk.name, lk.parent, lk.pos, round(TOTAL_MASS - rest, 6), lk.shapes, lk.joint, lk.filter_with)
        if lk.name == "torso"
        else lk
        for lk in links
    ]


LINKS: tuple[Link, ...] = tuple(_links())
"""All links, parents before children (the USD prim order)."""

ACTUATED_JOINTS: tuple[str, ...] = tuple(f"{s}_{j}" for s in ("r", "l") for j in ARM_JOINT_NAMES)
"""The 14 actuated joints in action/observation order: right arm 1..7, then left arm 1..7."""

# the link each actuated joint moves, in ACTUATED_JOINTS order
_JOINT_CHILD = {
    "shoulder_sagittal": "shoulder_sagittal_link",
    "shoulder_frontal": "shoulder_frontal_link",
    "shoulder_transversal": "upper_arm",
    "elbow": "forearm",
    "wrist_1": "wrist_1_link",
    "wrist_2": "wrist_2_link",
    "wrist_3": "hand",
}


def joint_name(link: Link) -> str:
    """USD joint prim name of the joint that attaches ``link`` (actuated ones carry the joint's name)."""
    for side in ("r", "l"):
        for j, child in _JOINT_CHILD.items():
            if link.name == f"{side}_{child}":
                return f"{side}_{j}"
    return f"{link.name}_joint"


def actuated_limits_rad() -> tuple[list[float], list[float]]:
    """Lower and upper limits [rad] of the 14 actuated joints, in ACTUATED_JOINTS order."""
    lo, hi = [], []
    for name in ACTUATED_JOINTS:
        rng = ARM_JOINT_PARAMS[name[2:]][0]
        lo.append(math.radians(rng[0]))
        hi.append(math.radians(rng[1]))
    return lo, hi


def max_joint_speeds() -> list[float]:
    """Maximum joint speed [rad/s] of the 14 actuated joints: the action scale."""
    return [ARM_JOINT_PARAMS[name[2:]][2] for name in ACTUATED_JOINTS]


FINGER_JOINTS: tuple[str, ...] = tuple(f"{s}_finger_{i}_joint" for s in ("r", "l") for i in range(3))
"""The 6 passive finger joints (right hand 0..2, then left)."""

LOADED_JOINTS: tuple[str, ...] = ACTUATED_JOINTS + FINGER_JOINTS
"""The joints whose torque the damage measure follows (joint overload): actuated, then fingers."""

FINGER_TORQUE_RATING = 1.5  # [N m]
"""Rated torque of a passive finger joint, an assumption of this model (no drive sets one): about
its own spring's torque at the end of its travel (0.8 N m/rad x pi/2 = 1.26 N m), rounded up."""

JOINT_GROUPS: dict[str, tuple[str, ...]] = {
    "shoulder": ("shoulder_sagittal", "shoulder_frontal", "shoulder_transversal"),
    "elbow": ("elbow",),
    "wrist": ("wrist_1", "wrist_2", "wrist_3"),
    "finger": tuple(f"finger_{i}_joint" for i in range(3)),
}
"""The loaded joints by kind, both arms (names without the ``r_``/``l_`` side prefix)."""


def joint_ratings() -> list[float]:
    """Rated torque [N m] of every joint of :data:`LOADED_JOINTS`: an actuated joint's effort limit
    (its drive's clamp), a finger's :data:`FINGER_TORQUE_RATING`."""
    return [
        ARM_JOINT_PARAMS[name[2:]][1] if name in ACTUATED_JOINTS else FINGER_TORQUE_RATING
        for name in LOADED_JOINTS
    ]


def joint_group_slots() -> dict[str, list[int]]:
    """The :data:`LOADED_JOINTS` indices of each :data:`JOINT_GROUPS` group."""
    return {
        g: [i for i, n in enumerate(LOADED_JOINTS) if n[2:] in names] for g, names in JOINT_GROUPS.items()
    }


# ---------------------------------------------------------------------------------------------
# USD writer
# ---------------------------------------------------------------------------------------------


def _quat_x_to(a: tuple[float, float, float]):
    """Quaternion (w, x, y, z) that turns +X onto the unit vector ``a``."""
    ax, ay, az = a
    dot = ax
    if dot > 1.0 - 1e-12:
        return (1.0, 0.0, 0.0, 0.0)
    if dot < -1.0 + 1e-12:
        return (0.0, 0.0, 0.0, 1.0)  # 180 deg about Z
    cx, cy, cz = 0.0, -az, ay  # X cross a
    w = 1.0 + dot
    n = math.sqrt(w * w + cx * cx + cy * cy + cz * cz)
    return (w / n, cx / n, cy / n, cz / n)


def define_shape_prim(stage, path: str, sh: Shape):
    """Define the UsdGeom prim of a collision shape (in its body's frame) on ``stage`` and return it.

    Spheres and capsules carry their radius and height; a box is a 2 m cube scaled to its half
    extents. An offset is a translate op applied after the scale.
    """
    from pxr import Gf, UsdGeom

    if sh.kind == "sphere":
        g = UsdGeom.Sphere.Define(stage, path)
        g.CreateRadiusAttr(sh.size[0])
    elif sh.kind == "capsule":
        g = UsdGeom.Capsule.Define(stage, path)
        g.CreateRadiusAttr(sh.size[0])
        g.CreateHeightAttr(2.0 * sh.size[1])
        g.CreateAxisAttr(sh.axis)
    elif sh.kind == "box":
        g = UsdGeom.Cube.Define(stage, path)
        g.CreateSizeAttr(2.0)
        g.AddScaleOp().Set(Gf.Vec3f(*sh.size))
    else:
        raise ValueError(f"unknown shape kind {sh.kind!r} at {path}")
    if sh.pos != (0.0, 0.0, 0.0):
        g.AddTranslateOp(opSuffix="offset").Set(Gf.Vec3d(*sh.pos))
        # translate before scale: USD applies ops right to left
        if sh.kind == "box":
            g.SetXformOpOrder([g.GetOrderedXformOps()[1], g.GetOrderedXformOps()[0]])
    return g


def write_usd(path: Path = USD_PATH) -> str:
    """Write the UsdPhysics model to ``path`` and return its text.

    Units: metres, kilograms, seconds; angles in degrees as UsdPhysics wants (drive gains are per
    degree in USD and converted back to per radian by Newton's importer).
    """
    from pxr import Gf, Sdf, Usd, UsdGeom, UsdPhysics

    stage = Usd.Stage.CreateInMemory()
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.z)
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    UsdPhysics.SetStageKilogramsPerUnit(stage, 1.0)
    root = UsdGeom.Xform.Define(stage, "/miroki")
    stage.SetDefaultPrim(root.GetPrim())
    UsdPhysics.ArticulationRootAPI.Apply(root.GetPrim())
    # The generator's old module path (now warpfall.sim.robot) stays in the text byte for byte:
    # model_id hashes the file, and every committed clustering, run and table records that id.
    root.GetPrim().SetDocumentation(
        "Miroki-like humanoid ballbot for warpfall; generated by `python -m warpfall.robot`. Do not edit."
    )
    deg = math.pi / 180.0
    by_name = {lk.name: lk for lk in LINKS}

    for lk in LINKS:
        body = UsdGeom.Xform.Define(stage, f"/miroki/{lk.name}")
        body.AddTranslateOp().Set(Gf.Vec3d(*lk.pos))
        prim = body.GetPrim()
        UsdPhysics.RigidBodyAPI.Apply(prim)
        UsdPhysics.MassAPI.Apply(prim).CreateMassAttr(float(lk.mass))
        for i, sh in enumerate(lk.shapes):
            g = define_shape_prim(stage, f"/miroki/{lk.name}/collision_{i}", sh)
            UsdPhysics.CollisionAPI.Apply(g.GetPrim())
        if lk.filter_with:
            rel = UsdPhysics.FilteredPairsAPI.Apply(prim).CreateFilteredPairsRel()
            for other in lk.filter_with:
                rel.AddTarget(Sdf.Path(f"/miroki/{other}"))

    for lk in LINKS:
        jt = lk.joint
        if jt.kind == "free":
            continue
        parent = by_name[lk.parent]
        p = f"/miroki/joints/{joint_name(lk)}"
        if jt.kind == "fixed":
            j = UsdPhysics.FixedJoint.Define(stage, p)
        elif jt.kind == "spherical":
            j = UsdPhysics.SphericalJoint.Define(stage, p)
        elif jt.kind == "revolute":
            j = UsdPhysics.RevoluteJoint.Define(stage, p)
            j.CreateAxisAttr("X")
            if jt.range is not None:
                j.CreateLowerLimitAttr(jt.range[0])
                j.CreateUpperLimitAttr(jt.range[1])
        else:
            raise ValueError(f"unknown joint kind {jt.kind!r} on link {lk.name}")
        j.CreateBody0Rel().SetTargets([Sdf.Path(f"/miroki/{parent.name}")])
        j.CreateBody1Rel().SetTargets([Sdf.Path(f"/miroki/{lk.name}")])
        anchor0 = tuple(lk.pos[i] - parent.pos[i] for i in range(3))
        q = Gf.Quatf(*_quat_x_to(jt.axis))
        j.CreateLocalPos0Attr(Gf.Vec3f(*anchor0))
        j.CreateLocalRot0Attr(q)
        j.CreateLocalPos1Attr(Gf.Vec3f(0.0, 0.0, 0.0))
        j.CreateLocalRot1Attr(q)
        jp = j.GetPrim()
        if jt.kind in ("revolute", "spherical"):
            if jt.drive:
                drive = UsdPhysics.DriveAPI.Apply(jp, "angular")
                drive.CreateTypeAttr("force")
                drive.CreateStiffnessAttr(jt.stiffness * deg)  # per degree in USD
                drive.CreateDampingAttr(jt.damping * deg)
                drive.CreateMaxForceAttr(jt.effort)
                drive.CreateTargetPositionAttr(0.0)
                # Newton reads angular velocity limits in deg/s
                vel = jp.CreateAttribute("newton:velocityLimit", Sdf.ValueTypeNames.Float)
                vel.Set(math.degrees(jt.velocity))
            else:
                if jt.stiffness:
                    jp.CreateAttribute("mjc:stiffness", Sdf.ValueTypeNames.Float).Set(jt.stiffness)
                if jt.damping:
                    jp.CreateAttribute("mjc:damping", Sdf.ValueTypeNames.Float).Set(jt.damping)
            if jt.armature:
                jp.CreateAttribute("mjc:armature", Sdf.ValueTypeNames.Float).Set(jt.armature)
            if jt.friction:
                jp.CreateAttribute("mjc:frictionloss", Sdf.ValueTypeNames.Float).Set(jt.friction)

    text = stage.GetRootLayer().ExportToString()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    from warpfall.io import atomic_write_text

    atomic_write_text(Path(path), text)
    return text


class ModelFileError(ValueError):
    """``models/miroki.usda`` is missing or cannot be read as the warpfall robot."""


MODEL_FIX = (
    "regenerate it with `python -m warpfall.sim.robot`, or restore the committed one with "
    "`git checkout -- models/miroki.usda`"
)


def check_model_file(path: Path = USD_PATH) -> bytes:
    """The model file's bytes, or a :class:`ModelFileError` naming the fix when it is missing, empty or
    cut short (it is written as one USDA layer: ``#usda 1.0`` first, a closing brace last)."""
    path = Path(path)
    if not path.is_file():
        raise ModelFileError(f"robot model {path} not found; {MODEL_FIX}")
    data = path.read_bytes()
    if not data.startswith(b"#usda 1.0") or not data.rstrip().endswith(b"}"):
        raise ModelFileError(f"robot model {path} is empty or truncated ({len(data)} bytes); {MODEL_FIX}")
    return data


def model_id(path: Path = USD_PATH) -> str:
    """A short content hash of the model file (checked first): clustering and checkpoint files record it."""
    return hashlib.sha256(check_model_file(path)).hexdigest()[:16]


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(
        description="Regenerate models/miroki.usda (its table and docs/ROBOT.md: "
        "python -m warpfall.sim.robot_docs)."
    )
    ap.add_argument("--out", type=Path, default=USD_PATH)
    args = ap.parse_args(argv)
    write_usd(args.out)
    print(f"wrote {args.out} ({len(LINKS)} bodies, total mass {sum(lk.mass for lk in LINKS):.3f} kg)")


if __name__ == "__main__":
    main()
