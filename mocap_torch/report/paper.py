"""The paper's published numbers (``shared/method.md``) and the layout of its tables: the rows,
columns and joints that the report's tables and plots follow."""

from __future__ import annotations

__all__ = ["PAPER", "SCORE_ROWS", "ALL_SCORES", "DIFFUSIONS", "TABLE3_JOINTS"]

# The paper's published numbers (shared/method.md), the "paper" reference columns.
PAPER = {
    # Table I: torso (Pelvis) position error in pixels, (mean, max)
    "table1": {
        ("PCO", "adaptive"): (8.2, 15.5), ("PCO", "static"): (12.9, 26.0),
        ("PC", "adaptive"): (12.8, 23.9), ("PC", "static"): (13.2, 25.3),
        ("PO", "adaptive"): (13.2, 26.5), ("PO", "static"): (13.3, 24.32),
    },
    # Table II: left ankle position error in pixels, (mean, max)
    "table2": {
        ("PCO", "adaptive"): (11.9, 41.1), ("PCO", "static"): (14.7, 59.4),
        ("PC", "adaptive"): (16.8, 63.2), ("PC", "static"): (16.8, 61.5),
        ("PO", "adaptive"): (12.6, 45.3), ("PO", "static"): (14.4, 62.2),
    },
    # Table III: PCO with adaptive diffusion, 3D error in cm, (mean, max)
    "table3": {"Pelvis": (8.0, 14.8), "LKnee": (9.0, 19.5), "LAnkle": (11.1, 39.9)},
    # recovery after occlusion, seconds (virtual occlusion scene, all three scores)
    "recovery_s": {"adaptive": 0.52, "static": 2.08},
    # particle counts of the paper's runs
    "particles": {"adaptive": 50, "static": 200},
    # "adding the distance map to the silhouette improves tracking at about 15 % more computation"
    "c_cost": 0.15,
}  # fmt: skip

SCORE_ROWS = ("PCO", "PC", "PO")
# every score combination the tracker offers, in the order the cost and recovery tables and the plots list them
ALL_SCORES = ("PCO", "PC", "PO", "P", "CO", "C")
DIFFUSIONS = (("adaptive", "Ad"), ("static", "Sd"))
TABLE3_JOINTS = ("Pelvis", "LKnee", "LAnkle")
