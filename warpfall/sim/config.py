"""Settings of the fall simulation: :class:`EnvConfig` and the names its options accept.

Plain data (no Warp, no torch), so that command lines and run records can read them cheaply.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from warpfall import paths

EPISODE_STATS = ("r_eb", "r_ej", "mcf", "impact_body", "impact_time", "length")
"""Columns of the per-episode statistics returned when a world finishes (see :class:`FallEnv`)."""

NUM_BASE_OBS = 52
END_RULES = {"rest": 0, "ground": 1, "time": 2}
"""``EnvConfig.end_rule`` names and their codes in :func:`kernels.episode.evaluate_episodes`."""
REWARD_MODES = ("end", "dense")
LEGACY_ENV_DEFAULTS = {"end_rule": "rest", "reward_mode": "end", "bootstrap_time_limit": True}
"""EnvConfig keys added after runs were first saved, with the values that reproduce such runs."""
WORLD_OPTIONS = ("end_rule", "reward_mode", "bootstrap_time_limit")
"""EnvConfig settings that may differ between the worlds of one simulation (FallEnv.set_block_options)."""


@dataclass
class EnvConfig:
    """Settings of :class:`FallEnv`; defaults are the paper's (§III-A, Table I, Table II)."""

    world_count: int = 4096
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
    # new force peak for quiet_time (training: it ends soon after the fall, never before its peak), or
    # "time": every episode runs to the time limit
    end_rule: str = "ground"
    rest_lin_speed: float = 0.05  # [m/s] "rest"
    rest_ang_speed: float = 0.3  # [rad/s] "rest"
    ground_lin_speed: float = 0.3  # [m/s] "ground"
    ground_ang_speed: float = 1.0  # [rad/s] "ground"
    quiet_time: float = 1.25  # [s] "ground": time since the episode's largest force (Mcf)
    rest_steps: int = 2  # consecutive control steps that pass the end rule (after a touch-down)
    # "end": the damage terms paid as one lump at the episode's end (the paper); "dense": each control
    # step pays the growth of the running maxima r_eb, r_ej (the same undiscounted episode sum)
    reward_mode: str = "dense"
    # the time-limit step pays the lump, so by default its return is complete and not bootstrapped;
    # True bootstraps it with γV(s_t) as well (the earlier behaviour, which counts the lump twice)
    bootstrap_time_limit: bool = False
    touch_threshold: float = 1.0  # [N]: |cf_z| above which a body touches the ground
    damage_ball: bool = False  # count the ball's rolling contact as damage (off: see docs)
    num_clusters: int = 0  # > 0 appends a one-hot cluster id of this size to the observation
    seed: int = 0
    auto_reset: bool = True
    use_graph: bool = True  # on CUDA, replay the 16-substep control step as one captured graph
    solver_iterations: int = 100
    solver_ls_iterations: int = 50
    jacobian: str | None = None  # MuJoCo constraint Jacobian: None (auto: sparse here), "dense", "sparse"
    njmax: int = 256  # constraint rows per world (contacts x 4 pyramid rows + limits + friction)
    nconmax: int | None = None  # contacts per world (None: MuJoCo Warp's estimate)
    # [m] contact detection distance beyond touching (Newton's shape gap; Newton's default is 0.1).
    # MuJoCo only solves contacts at distance < 0 here, so a gap only makes records nobody uses:
    # 0.1 m gave ~76 contact records per world and substep instead of ~3 (docs/SPEED.md).
    contact_gap: float = 0.0
    # [N m s/rad] damping of the ball's spherical joint: how strongly the back-driven wheels couple
    # ball and body in a fall. None keeps the model's 0.05, a nearly free ball (docs/ROBOT.md)
    ball_damping: float | None = None
    model_path: Path = field(default_factory=lambda: paths.USD_PATH)

    def __post_init__(self) -> None:
        if self.ball_damping is not None and not self.ball_damping >= 0.0:
            raise ValueError(
                f"ball_damping={self.ball_damping!r} must be >= 0 [N m s/rad] (None: the model's)"
            )
        if self.end_rule not in END_RULES:
            raise ValueError(f"end_rule={self.end_rule!r} is not one of {tuple(END_RULES)}")
        if self.reward_mode not in REWARD_MODES:
            raise ValueError(f"reward_mode={self.reward_mode!r} is not one of {REWARD_MODES}")

    @property
    def control_dt(self) -> float:
        return self.physics_dt * self.substeps

    @property
    def max_substeps(self) -> int:
        return int(round(self.episode_length_s / self.physics_dt))
