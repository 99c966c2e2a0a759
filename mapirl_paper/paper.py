"""The paper's reported numbers (Tables 2–4), for printing beside ours."""

from __future__ import annotations

__all__ = ["TABLE2_COLUMNS", "TABLE2", "TABLE3", "TABLE4"]

#: Table 2's columns as (grid side N, block side M, features d).
TABLE2_COLUMNS = ((24, 4, 36), (24, 2, 144), (24, 1, 576), (32, 4, 64), (32, 2, 256), (32, 1, 1024))

_NA = None
#: Table 2: metric → method → one value per column of `TABLE2_COLUMNS` (None = "n.a.").
TABLE2 = {
    "reward_error": {
        "NatPM": (3.04, 6.84, 16.83, 3.50, 8.88, 21.25),
        "PlainPM": (3.77, 6.63, 16.60, 5.21, 9.05, 17.36),
        "MaxEnt": (6.05, 11.98, 22.11, 7.91, 15.48, 25.52),
        "MMP": (0.85, 1.26, 2.38, 0.83, 1.61, 3.17),
        "BIRL-U": (3.27, 5.67, _NA, 3.78, 7.89, _NA),
        "BIRL-G": (0.86, 1.36, _NA, 0.98, 1.71, _NA),
        "MAP-B-U": (4.45, 8.46, 13.87, 5.68, 10.50, 18.21),
        "MAP-B-G": (0.83, 1.30, 2.40, 0.94, 1.62, 3.17),
        "MAP-E-G": (0.83, 1.22, 2.33, 0.76, 1.53, 3.13),
        "MAP-J-G": (0.48, 1.10, 2.30, 0.65, 1.51, 3.11),
    },
    "value_loss": {
        "NatPM": (2.49, 8.97, 8.74, 1.08, 12.84, 10.97),
        "PlainPM": (0.15, 0.67, 0.51, 0.41, 1.28, 1.91),
        "MaxEnt": (0.33, 0.60, 0.60, 0.95, 2.22, 2.91),
        "MMP": (10.74, 16.32, 13.72, 13.58, 10.59, 8.87),
        "BIRL-U": (1.38, 0.80, _NA, 0.35, 2.24, _NA),
        "BIRL-G": (2.21, 0.54, _NA, 0.50, 0.90, _NA),
        "MAP-B-U": (0.13, 0.57, 1.06, 1.63, 1.34, 2.17),
        "MAP-B-G": (0.16, 0.45, 0.40, 0.41, 0.77, 0.87),
        "MAP-E-G": (0.19, 0.44, 0.42, 0.43, 1.29, 1.88),
        "MAP-J-G": (0.17, 0.42, 0.37, 0.38, 0.90, 1.21),
    },
}

#: Table 3 (racetrack, fast expert): method → (mean, std) per weight, order goal, off-track, zero, low, high.
TABLE3 = {
    "expert": ((1.00, 0.0), (0.00, 0.0), (0.00, 0.0), (0.00, 0.0), (0.10, 0.0)),
    "BIRL": ((0.96, 0.02), (-0.20, 0.03), (-0.04, 0.01), (-0.12, 0.02), (0.32, 0.02)),
    "MAP-B": ((1.00, 0.00), (-0.19, 0.02), (-0.03, 0.01), (-0.13, 0.01), (0.29, 0.01)),
}

#: Table 4 (racetrack, fast expert): method → (mean, std) of steps to goal, off-track, on-track,
#: zero, low and high velocity (the expert's std is not reported).
TABLE4 = {
    "expert": ((20.41, None), (1.56, None), (17.85, None), (2.01, None), (3.40, None), (12.44, None)),
    "BIRL": ((32.98, 6.42), (2.13, 0.60), (29.85, 6.03), (3.33, 0.52), (4.34, 0.79), (22.18, 4.84)),
    "MAP-B": ((24.77, 1.92), (1.68, 0.26), (22.09, 1.71), (2.70, 0.16), (3.38, 0.18), (16.01, 1.48)),
}
