"""The paper's published numbers (Buzzetti et al.), quoted once for the report and its summary."""

PAPER_IV = {  # Table IV: TΔM %, TS %, sΔM, std, fΔM, std
    "Multi-policy with clustering": (13.79, 72.00, 0.34, 0.1804, -0.37, 0.4124),
    "Single-policy with cluster information": (11.26, 65.44, 0.39, 0.2193, -0.41, 0.3609),
    "Single-policy w/o clustering information": (5.11, 61.12, 0.38, 0.2133, -0.47, 0.4972),
    "Curriculum learning": (-23.63, 39.36, 0.25, 0.1713, -0.55, 0.5375),
}
PAPER_III = {  # Table III: TΔM %, TS (fraction, as printed), sΔM %, std, fΔM %, std
    "Large": (-2.69, 0.54, 26.02, 0.1675, -35.87, 0.2778),
    "Medium": (33.7, 0.92, 38.82, 0.1569, -26.0, 0.2245),
    "Small": (32.6, 0.94, 35.58, 0.1523, -15.02, float("nan")),
}
PAPER_DAYS = {  # GPU-days of training per method
    "Multi-policy with clustering": 3.67,
    "Single-policy with cluster information": 5.48,
    "Single-policy w/o clustering information": 5.4,
    "Curriculum learning": 5.6,
}
PAPER_MOTIVATING = {1: 45.0, 4: 21.0}
"""§IV-D: TΔM % after 500 iterations, the first of the 4 pose joints randomised and all four."""
