"""Where the next foot goes so that the DCM is captured: the LIPM relations both the
feedback gait and the ``dcm_step`` strategy use.

All positions are horizontal, in the level frame (estimation.py), relative to the sole
the robot stands on while the foot swings.  With the CoP at that sole the DCM diverges
as ``ξ(t) = ξ₀ e^{ωt}`` (Englsberger et al. 2015), and walking in place with step time
``T`` and feet ``2 y`` apart is periodic when the DCM at touchdown sits
``b₀ = 2 y / (1 + e^{ωT})`` inside the new foot (derivation: ξ_T = −y + b₀ e^{ωT} must
equal y − b₀).  The foothold that puts it there is ``u = ξ_T + s b₀`` laterally
(``s`` = +1 for a left foot) and ``u = ξ_T`` fore/aft.

Measured on Polaris (pybullet, concrete, walking in place): with footholds fixed in the
level frame and no such feedback the walk drifted and fell after 18 s (torso tilt 1.4 →
10.6° over the last 5 s); the thesis's open-loop engine does not fall because a foot
placed in the torso frame lands further along whichever way the torso leans.
"""

from __future__ import annotations

import math

import numpy as np


def dcm_at(xi: np.ndarray, omega: float, t: float) -> np.ndarray:
    """The DCM ``t`` s ahead with the CoP at the origin (the stance sole)."""
    return np.asarray(xi, dtype=float) * math.exp(omega * t)


def nominal_offset(y_offset: float, omega: float, step_time: float, side: str) -> np.ndarray:
    """The steady DCM offset ``ξ_T − u`` at touchdown of walking in place: ``b₀`` toward
    the stance foot laterally, none fore/aft."""
    b0 = 2.0 * y_offset / (1.0 + math.exp(omega * step_time))
    return np.array([0.0, (-1.0 if side == "left" else 1.0) * b0])


def capture_foothold(xi_t: np.ndarray, nominal: np.ndarray, b_nom: np.ndarray,
                     w_u: float = 1.0, w_b: float = 50.0) -> np.ndarray:
    """The foothold minimising ``w_u ‖u − nominal‖² + w_b ‖(ξ_T − u) − b_nom‖²`` (closed
    form): ``w_b ≫ w_u`` captures the DCM, ``w_b → 0`` keeps the nominal foothold."""
    return (w_u * np.asarray(nominal) + w_b * (np.asarray(xi_t) - b_nom)) / (w_u + w_b)


def clip_foothold(u: np.ndarray, side: str, x_range: tuple[float, float], y_min: float,
                  y_max: float) -> np.ndarray:
    """``u`` inside the reach: ``x_range`` fore/aft; laterally at least ``y_min`` (the foot
    width: no cross-over) and at most ``y_max`` outward from the stance sole."""
    s = 1.0 if side == "left" else -1.0
    return np.array([min(max(float(u[0]), x_range[0]), x_range[1]),
                     s * min(max(s * float(u[1]), y_min), y_max)])
