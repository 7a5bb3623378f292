"""The paper's facts, each defined once: Table I's sizes, the evaluation protocol, the training
budgets, the four methods of Table IV with their committed policies, and the numbers it reports.

Buzzetti et al., *A Multi-policy Approach Based on Clustering for Minimizing the Damage on a Falling
Ballbot*. Plain data (nothing of warpfall, no numpy), so that every layer, command line and shell
script can read it without loading the simulator.
"""

from __future__ import annotations

from dataclasses import dataclass
from types import MappingProxyType

# ---------------------------------------------------------------- Table I, the pose grid, the protocol

WORLD_COUNT = 4096
"""Parallel worlds of one training (Table I); also the batch of every simulation at the paper's scale."""

GRID_VALUES = 5
"""Equally spaced values per pose joint of the start-pose grid (§III-B)."""

GRID_POSES = GRID_VALUES**4
"""625 grid poses: the four pose joints of the right arm, mirrored onto the left."""

EPISODES_PER_POSE = 20
"""Episodes per grid pose of the free-fall study and of every evaluation (§III-C, §IV)."""

CLUSTER_SIZES = MappingProxyType({"large": 4, "medium": 12, "small": 52})
"""The chosen cluster counts per cluster-size name (Table III; large clusters = few of them)."""

K = CLUSTER_SIZES["medium"]
"""12: the clusters of the multi-policy, one member each (§III-C)."""

# ---------------------------------------------------------------- training budgets [iterations]

MEMBER_ITERATIONS = 300
"""Per cluster member of the multi-policy (§III-C, §IV-A)."""

BASELINE_ITERATIONS = 5200
"""Per single-policy baseline and the curriculum (§IV-B, C, D)."""

CURRICULUM_MAX_ITERATIONS = 1200
"""The curriculum's most iterations per scenario (§IV-D)."""

MOTIVATING_ITERATIONS = 500
"""§IV-D's motivating experiment: "trained a policy for 500 episodes in two settings"."""

MOTIVATING_JOINTS = (1, 4)
"""§IV-D's two settings: only the first pose joint randomised, and all four."""

TABLE_III_ITERATIONS = 300
"""Per Table III member of the large and small clusterings, as a member of the multi-policy."""

# ---------------------------------------------------------------- the methods of Table IV


@dataclass(frozen=True)
class PaperMethod:
    """One method of Table IV: its row ``name``, the ``train.py --mode`` that trains it, its ``run``
    folder under ``runs/``, its committed ``policy`` under ``policies/`` (a folder for the
    multi-policy) and the short ``label`` of plans and figures."""

    name: str
    mode: str
    run: str
    policy: str
    label: str


METHODS = (
    PaperMethod("Multi-policy with clustering", "cluster", "multi", "multi", "multi-policy"),
    PaperMethod(
        "Single-policy with cluster information",
        "single-cluster-info",
        "single_cluster_info",
        "single_cluster_info.pt",
        "single, cluster information",
    ),
    PaperMethod(
        "Single-policy w/o clustering information",
        "single",
        "single",
        "single.pt",
        "single, no cluster information",
    ),
    PaperMethod("Curriculum learning", "curriculum", "curriculum", "curriculum.pt", "curriculum"),
)
"""Table IV's rows, in its order."""


def method_of_run(run: str) -> PaperMethod:
    """The method whose run folder is ``run`` (``"single"`` -> the single policy without the id)."""
    return next(m for m in METHODS if m.run == run)


# ---------------------------------------------------------------- what the paper reports

TABLE_IV = MappingProxyType(
    {  # TΔM %, TS %, sΔM, std, fΔM, std
        "Multi-policy with clustering": (13.79, 72.00, 0.34, 0.1804, -0.37, 0.4124),
        "Single-policy with cluster information": (11.26, 65.44, 0.39, 0.2193, -0.41, 0.3609),
        "Single-policy w/o clustering information": (5.11, 61.12, 0.38, 0.2133, -0.47, 0.4972),
        "Curriculum learning": (-23.63, 39.36, 0.25, 0.1713, -0.55, 0.5375),
    }
)
TABLE_III = MappingProxyType(
    {  # TΔM %, TS (fraction, as printed), sΔM %, std, fΔM %, std
        "Large": (-2.69, 0.54, 26.02, 0.1675, -35.87, 0.2778),
        "Medium": (33.7, 0.92, 38.82, 0.1569, -26.0, 0.2245),
        "Small": (32.6, 0.94, 35.58, 0.1523, -15.02, float("nan")),
    }
)
TRAINING_DAYS = MappingProxyType(
    {  # GPU days of each method's training
        "Multi-policy with clustering": 3.67,
        "Single-policy with cluster information": 5.48,
        "Single-policy w/o clustering information": 5.4,
        "Curriculum learning": 5.6,
    }
)
MOTIVATING_TDM = MappingProxyType({1: 45.0, 4: 21.0})
"""§IV-D: TΔM % after 500 iterations, with 1 and with all 4 pose joints randomised."""
