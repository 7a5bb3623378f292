"""Settings of the fall simulation: :class:`EnvConfig` and the names its options accept.

Plain data (no Warp, no torch), so that command lines and run records can read them cheaply.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from warpfall import paper, paths
from warpfall.sim.pair_classes import check_exclude_names

EPISODE_STATS = ("r_eb", "r_ej", "mcf", "impact_body", "impact_time", "length")
"""Columns of the per-episode statistics returned when a world finishes (see :class:`FallEnv`)."""

NUM_BASE_OBS = 52
END_RULES = {"rest": 0, "ground": 1, "time": 2}
"""``EnvConfig.end_rule`` names and their codes in :func:`kernels.episode.evaluate_episodes`."""
REWARD_MODES = ("end", "dense")
JOINT_FRICTIONS = ("frictionloss", "damping")
"""``EnvConfig.joint_friction``: the arms' dry friction as MuJoCo friction-loss constraint rows, or an
equivalent viscous damping (:func:`warpfall.sim.usd_import.friction_as_damping`)."""
CONES = ("pyramidal", "elliptic")
JOINT_TORQUES = ("total", "drive")
"""``EnvConfig.joint_torque``: what ``df_i`` of r_ej counts (kernels/damage.py)."""
LEGACY_ENV_DEFAULTS = {
    "end_rule": "rest",
    "reward_mode": "end",
    "bootstrap_time_limit": True,
    "ground_com_height": None,
    "joint_torque": "drive",
}
"""EnvConfig keys added after runs were first saved, with the values that reproduce such runs."""
WORLD_OPTIONS = ("end_rule", "reward_mode", "bootstrap_time_limit")
"""EnvConfig settings that may differ between the worlds of one simulation (FallEnv.set_block_options)."""
MAX_TILT_DEG = 45.0
NOISY_OBS = 38
"""Observation entries that :attr:`EnvConfig.obs_noise_std` perturbs: joints, base orientation and twist
(not the previous action, which the policy knows, nor the cluster one-hot)."""

# knob -> (lowest accepted value, highest accepted value, unit, what the default stands for)
PERTURBATIONS = {
    "mass_scale": (0.1, 10.0, "1", "1.0: the model's masses"),
    "contact_timeconst": (None, 1.0, "s", "None: the model's 0.02 s"),
    "contact_dampratio": (0.05, 10.0, "1", "None: the model's 1.0"),
    "friction": (0.0, 10.0, "1", "None: the model's 1.0"),
    "ball_damping": (0.0, 1e4, "N m s/rad", "None: the model's 0.05"),
    "action_latency": (0, 1, "control steps", "0: none"),
    "push_speed": (0.0, 5.0, "m/s", "0.0: at rest"),
}
"""Per-episode perturbations of :class:`EnvConfig`: a number is fixed, a ``(low, high)`` pair is drawn
uniformly per episode (``action_latency``: an integer in ``[low, high]``). The lowest contact time
constant is ``2 * physics_dt`` (MuJoCo's safe minimum, below which it would clamp silently)."""


@dataclass
class EnvConfig:
    """Settings of :class:`FallEnv`; defaults are the paper's (§III-A, Table I, Table II)."""

    world_count: int = paper.WORLD_COUNT
    physics_dt: float = 1.0 / 200.0  # [s]
    substeps: int = 16  # physics steps per control step: 12.5 Hz control
    episode_length_s: float = 5.0  # [s]
    w_m: float = -0.005  # Table II: mid-episode joint speed
    w_eb: float = -0.005  # Table II: end-episode contact forces
    w_ej: float = -0.05  # Table II: end-episode joint yank
    force_unit: float = 10.0  # [N]: r_eb enters the reward in (force_unit)^2 = daN^2
    action_clip: float = 1.0  # normalised action bound; speed = action * max joint speed
    tilt_deg: tuple[float, float] = (0.5, 2.0)  # initial tilt about the ball centre [deg]
    drop_height: float = 0.0  # initial gap between ball and ground [m] (drop tests)
    # how an episode ends before its time limit (kernels.episode.evaluate_episodes): "rest", the
    # base at rest after a touch-down (the evaluation's rule), or "ground", slow on the ground with no
    # new force peak for quiet_time, the centre of mass low (training: it ends soon after the robot
    # lies on the ground, never before the fall's peak), or
    # "time": every episode runs to the time limit
    end_rule: str = "ground"
    rest_lin_speed: float = 0.05  # [m/s] "rest"
    rest_ang_speed: float = 0.3  # [rad/s] "rest"
    ground_lin_speed: float = 0.3  # [m/s] "ground"
    ground_ang_speed: float = 1.0  # [rad/s] "ground"
    quiet_time: float = 1.25  # [s] "ground": time since the episode's largest force (Mcf)
    # [m] "ground": the centre of mass below this (lying: 0.14-0.21 m, propped on an arm 0.26-0.33 m,
    # standing 0.54 m; docs/LEARNING.md); None: no such condition (runs saved before it)
    ground_com_height: float | None = 0.23
    rest_steps: int = 2  # consecutive control steps that pass the end rule (after a touch-down)
    # "end": the damage terms paid as one lump at the episode's end (the paper); "dense": each control
    # step pays the growth of the running maxima r_eb, r_ej (the same undiscounted episode sum)
    reward_mode: str = "dense"
    # the time-limit step pays the lump, so by default its return is complete and not bootstrapped;
    # True bootstraps it with γV(s_t) as well (the earlier behaviour, which counts the lump twice)
    bootstrap_time_limit: bool = False
    # what df_i of r_ej counts: "total", the torque joint i carries about its axis (drive + end stop +
    # friction loss + passive; the paper's "total force acting on the i-th actuated joint"), or
    # "drive", the drive's torque alone (clamped at the effort limit; runs saved before "total")
    joint_torque: str = "total"
    touch_threshold: float = 1.0  # [N]: |cf_z| above which a body touches the ground
    damage_ball: bool = False  # count the ball's rolling contact as damage (off: see docs)
    num_clusters: int = 0  # > 0 appends a one-hot cluster id of this size to the observation
    seed: int = 0
    auto_reset: bool = True
    use_graph: bool = True  # on CUDA, replay the 16-substep control step as one captured graph
    solver_iterations: int = 100
    solver_ls_iterations: int = 50
    # MuJoCo's Newton-solver stopping tolerance (None: MuJoCo's 1e-8); a looser one stops the
    # solver after fewer iterations (scripts/solver_accuracy.py measures what it costs)
    solver_tolerance: float | None = None
    jacobian: str | None = None  # MuJoCo constraint Jacobian: None (auto: sparse here), "dense", "sparse"
    njmax: int = 256  # constraint rows per world (contacts x 4 pyramid rows + limits + friction)
    nconmax: int | None = None  # contacts per world (None: MuJoCo Warp's estimate)
    # [m] contact detection distance beyond touching (Newton's shape gap; Newton's default is 0.1).
    # MuJoCo only solves contacts at distance < 0 here, so a gap only makes records nobody uses:
    # 0.1 m gave ~76 contact records per world and substep instead of ~3 (docs/SPEED.md).
    contact_gap: float = 0.0
    # --- speed options (docs/SPEED.md, "Removing what the damage does not need"); the defaults
    # keep the physics bit for bit. Pair classes of the contact census filtered out of collision
    # (names: warpfall.sim.pair_classes.EXCLUDE_NAMES, e.g. ("within_hand", "adjacent"))
    exclude_pairs: tuple[str, ...] = ()
    # the arms' dry friction: "frictionloss" (one MuJoCo constraint row per arm DOF and world), or
    # "damping": a viscous damping with the same torque at each joint's maximum speed instead
    joint_friction: str = "frictionloss"
    # [rad/s] "damping": the speed at which the damping's torque equals the friction's (None: each
    # joint's maximum speed, robot.max_joint_speeds)
    friction_ref_speed: float | None = None
    cone: str | None = None  # MuJoCo friction cone: None (Newton's default, pyramidal) or one of CONES
    impratio: float | None = None  # MuJoCo frictional-to-normal impedance ratio (None: MuJoCo's 1)
    # [N m s/rad] damping of the ball's spherical joint: how strongly the back-driven wheels couple
    # ball and body in a fall. None keeps the model's 0.05, a nearly free ball (docs/ROBOT.md).
    # A (low, high) pair draws it per episode and world (see PERTURBATIONS below)
    ball_damping: float | tuple[float, float] | None = None
    # --- perturbations of the model and of the episode (PERTURBATIONS, docs/ROBUSTNESS.md). Each takes a
    # number (fixed) or a (low, high) pair drawn uniformly per episode, from the episode's own seeded
    # stream (seed, rng key, episode index), apart from the pose and tilt stream. Unset, the physics
    # is the model's, bit for bit.
    # [1] factor on each body's mass and inertia (a density change); a pair: each body its own draw
    mass_scale: float | tuple[float, float] = 1.0
    # [s] MuJoCo solref time constant of every contact (ground and self-collisions); None: 0.02 s
    contact_timeconst: float | tuple[float, float] | None = None
    # [1] MuJoCo solref damping ratio of every contact; None: the model's 1.0 (critical)
    contact_dampratio: float | tuple[float, float] | None = None
    # [1] sliding friction coefficient of every shape, the ground included; None: the model's 1.0
    friction: float | tuple[float, float] | None = None
    # [control steps] 1: the action applied in step t is the policy's action of step t-1 (an
    # episode's first step holds the targets); the observed previous action is the applied one
    action_latency: int | tuple[int, int] = 0
    # std of zero-mean Gaussian noise added to observation entries 0..37 each control step, in each
    # entry's unit (rad, rad/s, quaternion, m/s, rad/s); fixed, drawn per world, episode and step
    obs_noise_std: float = 0.0
    # [m/s] initial horizontal speed of the whole robot (a push), towards a uniform random azimuth
    push_speed: float | tuple[float, float] = 0.0
    # [1] factor on every actuated arm joint's drive effort limit, the clamp on its drive torque
    # (MuJoCo's actuator force range): a weaker motor, e.g. 0.5 = arms at half their effort limits.
    # The damage and overload measures keep the robot's ratings (robot.joint_ratings): the gearbox
    # and the joint are the hardware's, only the motor is weaker. One value for every world
    # (the model is built with it); 1.0 keeps the model bit for bit
    effort_scale: float = 1.0
    model_path: Path = field(default_factory=lambda: paths.USD_PATH)

    def __post_init__(self) -> None:
        if self.ground_com_height is not None and not self.ground_com_height > 0.0:
            raise ValueError(
                f"ground_com_height={self.ground_com_height!r} must be a height > 0 [m] (None: no bound)"
            )
        if self.solver_tolerance is not None and not 0.0 < self.solver_tolerance < 1.0:
            raise ValueError(
                f"solver_tolerance={self.solver_tolerance!r} must be in (0, 1) (None: MuJoCo's 1e-8)"
            )
        if not (
            isinstance(self.effort_scale, (int, float))
            and not isinstance(self.effort_scale, bool)
            and 0.0 < self.effort_scale <= 1.0
        ):
            raise ValueError(
                f"effort_scale={self.effort_scale!r} must be a factor in (0, 1] on the arms' drive "
                "effort limits (1.0: the model's; 0.5: half)"
            )
        if self.ball_damping is not None and not isinstance(self.ball_damping, (list, tuple)):
            if not self.ball_damping >= 0.0:
                raise ValueError(
                    f"ball_damping={self.ball_damping!r} must be >= 0 [N m s/rad] (None: the model's)"
                )
        for name in (*PERTURBATIONS, "tilt_deg", "exclude_pairs"):
            value = getattr(self, name)
            if isinstance(value, list):  # a config read back from JSON
                setattr(self, name, tuple(value))
        for name in PERTURBATIONS:
            self.perturbation_range(name)  # validates
        if not (isinstance(self.obs_noise_std, (int, float)) and 0.0 <= self.obs_noise_std < 10.0):
            raise ValueError(f"obs_noise_std={self.obs_noise_std!r} must be a number in [0, 10) (0: none)")
        t = self.tilt_deg
        if not (len(t) == 2 and 0.0 <= t[0] <= t[1] <= MAX_TILT_DEG):
            raise ValueError(
                f"tilt_deg={t!r} must be (low, high) degrees with 0 <= low <= high <= {MAX_TILT_DEG}"
            )
        self.exclude_pairs = check_exclude_names(self.exclude_pairs)
        if self.joint_friction not in JOINT_FRICTIONS:
            raise ValueError(f"joint_friction={self.joint_friction!r} is not one of {JOINT_FRICTIONS}")
        if self.friction_ref_speed is not None and not (
            isinstance(self.friction_ref_speed, (int, float)) and self.friction_ref_speed > 0.0
        ):
            raise ValueError(
                f"friction_ref_speed={self.friction_ref_speed!r} must be a speed > 0 [rad/s] "
                "(None: each joint's maximum speed)"
            )
        if self.cone is not None and self.cone not in CONES:
            raise ValueError(f"cone={self.cone!r} is not one of {CONES} (None: Newton's default)")
        if self.impratio is not None and not (
            isinstance(self.impratio, (int, float)) and 0.0 < self.impratio <= 100.0
        ):
            raise ValueError(f"impratio={self.impratio!r} must be a number in (0, 100] (None: MuJoCo's 1)")
        if self.end_rule not in END_RULES:
            raise ValueError(f"end_rule={self.end_rule!r} is not one of {tuple(END_RULES)}")
        if self.reward_mode not in REWARD_MODES:
            raise ValueError(f"reward_mode={self.reward_mode!r} is not one of {REWARD_MODES}")
        if self.joint_torque not in JOINT_TORQUES:
            raise ValueError(
                f"joint_torque={self.joint_torque!r} is not one of {JOINT_TORQUES} "
                "(total: drive + end stop + friction + passive, the paper's; drive: the legacy measure)"
            )

    def perturbation_range(self, name: str) -> tuple[float, float] | None:
        """``(low, high)`` of perturbation ``name`` (:data:`PERTURBATIONS`; equal for a fixed value), or
        ``None`` where it keeps the model's value; a ValueError names a value out of range."""
        lowest, highest, unit, default = PERTURBATIONS[name]
        if name == "contact_timeconst":
            lowest = 2.0 * self.physics_dt
        value = getattr(self, name)
        if value is None:
            if name not in ("contact_timeconst", "contact_dampratio", "friction", "ball_damping"):
                raise ValueError(f"{name}=None is not accepted; give a number ({default})")
            return None
        pair = tuple(value) if isinstance(value, (list, tuple)) else (value, value)
        ok = len(pair) == 2 and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in pair)
        if ok and name == "action_latency":
            ok = all(float(v).is_integer() for v in pair)
        if not ok or not lowest <= pair[0] <= pair[1] <= highest:
            raise ValueError(
                f"{name}={value!r} must be a number or a (low, high) pair with {lowest:g} <= low <= high "
                f"<= {highest:g} [{unit}] ({default})"
            )
        return float(pair[0]), float(pair[1])

    def perturbed(self) -> list[str]:
        """Names of the perturbations that differ from the model (empty: the default physics)."""
        out = [n for n in PERTURBATIONS if n != "ball_damping" and self._is_set(n)]
        if isinstance(self.ball_damping, tuple):
            out.append("ball_damping")
        if self.obs_noise_std > 0.0:
            out.append("obs_noise_std")
        return out

    def _is_set(self, name: str) -> bool:
        r = self.perturbation_range(name)
        neutral = {"mass_scale": 1.0, "action_latency": 0.0, "push_speed": 0.0}
        return r is not None and (name not in neutral or r != (neutral[name], neutral[name]))

    @property
    def control_dt(self) -> float:
        return self.physics_dt * self.substeps

    @property
    def max_substeps(self) -> int:
        return int(round(self.episode_length_s / self.physics_dt))
