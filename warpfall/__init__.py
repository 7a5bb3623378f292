"""warpfall: GPU-parallel arm policies that minimise the damage of a falling humanoid ballbot.

Newton + Warp simulate thousands of Miroki-like ballbots; a hand-written PyTorch PPO trains one
policy per cluster of initial arm poses (Buzzetti et al., "A Multi-policy Approach Based on
Clustering for Minimizing the Damage on a Falling Ballbot").
"""

import os

import warp as wp

# Warp prints a line per compiled module; keep the CLI output readable unless asked otherwise.
if os.environ.get("WARPFALL_VERBOSE", "0") == "0":
    wp.config.quiet = True
    wp.config.log_level = wp.LOG_WARNING

__version__ = "0.1.0"
