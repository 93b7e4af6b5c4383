"""Where the next foot goes so that the DCM is captured: the LIPM relations of the
``dcm_step`` strategy (plugins/dcm_step), kept in the core for any strategy to use.

All positions are horizontal, in the level frame (estimation.py), relative to the sole
the robot stands on while the foot swings.  With the CoP at that sole the DCM diverges
as ``ξ(t) = ξ₀ e^{ωt}`` (Englsberger et al. 2015), and walking in place with step time
``T`` and feet ``2 y`` apart is periodic when the DCM at touchdown sits
``b₀ = 2 y / (1 + e^{ωT})`` inside the new foot (derivation: ξ_T = −y + b₀ e^{ωT} must
equal y − b₀).  The foothold that puts it there is ``u = ξ_T + s b₀`` laterally
(``s`` = +1 for a left foot) and ``u = ξ_T`` fore/aft.
"""

from __future__ import annotations

import math

import numpy as np


def nominal_offset(y_offset: float, omega: float, step_time: float, side: str) -> np.ndarray:
    """The steady DCM offset ``ξ_T − u`` at touchdown of walking in place: ``b₀`` toward
    the stance foot laterally, none fore/aft."""
    return np.array([0.0, nominal_offset_y(y_offset, omega, step_time, side)])


def nominal_offset_y(y_offset: float, omega: float, step_time: float, side: str) -> float:
    """The lateral part of :func:`nominal_offset` as a float (for per-tick planners)."""
    b0 = 2.0 * y_offset / (1.0 + math.exp(omega * step_time))
    return (-1.0 if side == "left" else 1.0) * b0
