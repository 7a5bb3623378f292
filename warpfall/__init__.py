"""warpfall: GPU-parallel arm policies that minimise the damage of a falling humanoid ballbot.

Newton + Warp simulate thousands of Miroki-like ballbots; a hand-written PyTorch PPO trains one
policy per cluster of initial arm poses (Buzzetti et al., "A Multi-policy Approach Based on
Clustering for Minimizing the Damage on a Falling Ballbot"). Layout: ``sim/`` (robot, poses,
environment), ``ppo/``, ``study/`` (free falls, clustering, training, evaluation, report),
``media/`` (recordings, videos); the Warp kernels live in the top-level ``kernels/``.
"""

__version__ = "0.1.0"
