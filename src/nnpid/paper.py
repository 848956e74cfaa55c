"""The paper's published numbers, in one place (abstract, §4-5, Tables 2-3, Figures 11-12).

Only the paper comparison of a report reads them (report/comparison.py): `reproduce`, or a path
equal to Table 2's. Everything else in nnpid measures its own run.
"""

from __future__ import annotations

import numpy as np

from nnpid.trajectory.points import PAPER_POINTS

N_POINTS = 892  # §5: reference points of one lap
DT_S = 0.1  # §5: control period Δt
V_MAX_MPS = 0.3  # §4: V_dmax of eq. (13)
MAX_POSITION_ERROR_M = 0.0217  # abstract, §5.2: max δ
MAX_HEADING_ERROR_RAD = 0.021  # §5.2: max |e_θ|
MAX_LINEAR_VELOCITY_ERROR_MPS = 0.004  # Figure 11: δV
MAX_ANGULAR_VELOCITY_ERROR_RADPS = 0.0007  # Figure 11: δΩ
WHEEL_SPEED_ERROR_RADPS = 0.07  # Figure 12: wheel-speed error

# The block "paper" of metrics.json: key -> the published value.
NUMBERS = {
    "n_points": N_POINTS,
    "max_position_error_m": MAX_POSITION_ERROR_M,
    "max_heading_error_rad": MAX_HEADING_ERROR_RAD,
    "max_linear_velocity_error_mps": MAX_LINEAR_VELOCITY_ERROR_MPS,
    "max_angular_velocity_error_radps": MAX_ANGULAR_VELOCITY_ERROR_RADPS,
    "wheel_speed_error_radps": WHEEL_SPEED_ERROR_RADPS,
}
# Table 3: point, e_x, e_y, δ in millimetres (point 4's δ disagrees with its e_x, e_y: sic).
TABLE3 = np.array(
    [
        [1, 0.000, 0.000, 0.000],
        [2, 12.737, 1.657, 12.844],
        [3, 8.318, 20.048, 21.705],
        [4, 1.330, 4.247, 13.963],
        [5, 1.855, 16.706, 16.809],
        [6, 11.184, 4.347, 11.999],
        [7, 6.616, 17.117, 18.351],
        [8, 11.337, 7.216, 13.439],
        [9, 0.203, 19.624, 19.626],
    ]
)
POINTS = PAPER_POINTS  # Table 2: A1..A14 (A14 = A1)
SAME_POINT_M = 1e-9  # way-points this close to Table 2's are Table 2's


def is_paper_path(points: np.ndarray) -> bool:
    """Whether the way-points `points` (N, 2) are Table 2's."""
    xy = np.asarray(points, dtype=float)
    if xy.ndim != 2 or xy.shape[0] != len(POINTS) or xy.shape[1] < 2:
        return False
    return bool(np.all(np.abs(xy[:, :2] - POINTS) <= SAME_POINT_M))
