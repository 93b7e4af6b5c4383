"""A robot's N-step capturability bounds: the largest push it survives with 0, 1, 2, ∞ steps.

The LIPM bounds (lipm.py) evaluated for one robot: its mass and CoM height from the
kinematic model, its support polygon and step ranges.  Its own module because it needs
the kinematics (Pinocchio) and lipm.py is the pure-numpy model the kinematics and the
fake backend's per-tick judge use; ``polaris bounds``, push and eval read it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

from polaris_cli.gait import DOUBLE_SUPPORT, FOOT_CLEARANCE, MIN_SWING, MIN_SWING_LEFT
from polaris_cli.kinematics import Kinematics
from polaris_cli.lipm import (
    max_push_inner_foot_in_air,
    max_recoverable_impulse,
    max_recoverable_push,
    omega,
)
from polaris_cli.polygon import ray_to_polygon
from polaris_cli.push import robot_pendulum
from polaris_cli.robot import RobotSpec
from polaris_cli.stepping import nominal_offset
from polaris_cli.types import Direction, push_unit_vector


@dataclass(frozen=True)
class RobotBounds:
    """The N-step capturability limits of one robot, with the values they came from."""

    robot: str
    mass: float  # kg
    z0: float  # m, CoM height above the soles in the walking stance
    omega: float  # 1/s
    dt_step: float  # s, the shortest step_pace in robot.toml
    #: side hit -> r_max, l_max, J0, J1, J2, J_inf (instantaneous), finite_r_max,
    #: finite_l_max, F0, F1, F2, F_inf (a force held push_duration); side pushes also
    #: F_inner: the best with the inner foot in the air (it must land first; standing on
    #: the stance sole's edge, or stepping out with the stance foot after it), from a
    #: standing start, and F_inner_walking with the DCM ``b₀`` inside the stance ankle
    by_direction: dict[str, dict[str, float]]
    push_duration: float = 0.1  # s
    #: the protocol's pushes on this robot: "30cm" -> m·v (N·s) of the robot's pendulum
    #: (robot.toml [push], else the thesis's 2 kg on 1.4 m) at each release distance
    pushes: dict[str, float] = field(default_factory=dict)

    def impulse(self, direction: str, n_steps: int | float) -> float:
        key = "J_inf" if n_steps == math.inf else f"J{int(n_steps)}"
        return self.by_direction[direction][key]

    def beyond(self, impulse: float, n_steps: int | float = 1,
               finite: bool = True) -> list[str]:
        """The sides on which a push of ``impulse`` N·s exceeds the ``n_steps`` bound
        (``finite``: the push we deliver, ``F*``; else the instantaneous ``J*``)."""
        tag = "F" if finite else "J"
        key = f"{tag}_inf" if n_steps == math.inf else f"{tag}{int(n_steps)}"
        return [d for d, row in self.by_direction.items() if impulse > row[key]]

    def beyond_inner(self, impulse: float) -> list[str]:
        """The sides on which ``impulse`` N·s (as we deliver it) exceeds what the walking
        robot can do when the foot in the air is the inner one (``F_inner_walking``)."""
        return [d for d, row in self.by_direction.items()
                if "F_inner_walking" in row and impulse > row["F_inner_walking"]]


def robot_bounds(spec: RobotSpec, steps: Sequence[int] = (0, 1, 2),
                 push_duration: float = 0.1) -> RobotBounds:
    """Largest impulse (N·s) Polaris-like ``spec`` survives with 0, 1, 2, ∞ steps, per side hit.

    ``J*`` (instantaneous impulse): mass and the CoM from Pinocchio at the home pose;
    ``r_max`` = distance from the CoM's ground point to the edge of the home support
    polygon (both feet) along the push; ``l_max`` = how far the Table 3.4 step ranges
    (step_x, step_y) reach along the push; ``dt_step`` = the shortest step_pace.
    ``F*`` (the push we deliver: a force held ``push_duration`` s, CoP at the best edge
    while it lasts, :func:`max_recoverable_push`): the step reach is the robot's
    ``[reach]``; for side pushes the robot stands on one foot (walking), so ``r_max`` is
    half the foot's width and the free foot steps out from the stance foot
    (``2 y_offset`` + the lateral reach): the favourable case, the free foot on the
    pushed side.  ``F_inner`` (side pushes): the unfavourable case, the stance foot on
    the pushed side and the other one in the air: it lands as soon as the gait can land
    it, at the narrowest stance, the feet share the weight for the gait's double
    support, then the stance foot steps out, or the robot stays on the stance sole's
    edge, whichever survives more (:func:`max_push_inner_foot_in_air`);
    ``F_inner_walking`` the same with the DCM where walking in place has it as the
    stance begins (``b₀`` inside the ankle, its most outward point).  Standing start
    unless said, point-mass LIPM at constant height: upper bounds.
    """
    kin = Kinematics(spec)
    q = spec.home_q
    com = kin.com(q)
    z0 = kin.home_com_height()
    mass = kin.total_mass()
    poly = kin.support_polygon(q)
    w = omega(z0)
    dt_step = spec.ranges["step_pace"][0]
    sx = max(abs(v) for v in spec.ranges["step_x"])
    sy = max(abs(v) for v in spec.ranges["step_y"])
    # the finite push: the robot's reach, and one foot under it for side pushes (walking)
    rx = max(abs(v) for v in spec.step_range("step_x"))
    ry = 2.0 * spec.walk.y_offset + max(abs(v) for v in spec.step_range("step_y"))
    half_width = 0.5 * spec.foot.width
    out: dict[str, dict[str, float]] = {}
    for d in Direction:
        u = push_unit_vector(d.value)[:2]
        r_max = ray_to_polygon(com[:2], u, poly)
        l_max = min(sx / abs(u[0]) if abs(u[0]) > 1e-9 else math.inf,
                    sy / abs(u[1]) if abs(u[1]) > 1e-9 else math.inf)
        row = {"r_max_m": r_max, "l_max_m": l_max}
        for n in (*steps, math.inf):
            key = "J_inf" if n == math.inf else f"J{n}"
            row[key] = max_recoverable_impulse(n, mass, z0, r_max, l_max, dt_step)
        lateral = abs(u[1]) > abs(u[0])
        fr = half_width if lateral else r_max
        fl = ry if lateral else rx
        row.update({"finite_r_max_m": fr, "finite_l_max_m": fl})
        for n in (*steps, math.inf):
            key = "F_inf" if n == math.inf else f"F{n}"
            row[key] = max_recoverable_push(n, mass, z0, fr, fl, dt_step, push_duration)
        if lateral:
            b0 = abs(float(nominal_offset(spec.walk.y_offset, w, spec.walk.step_pace,
                                          "left")[1]))
            for key, xi0 in (("F_inner", 0.0), ("F_inner_walking", -b0)):
                row[key] = max(max_push_inner_foot_in_air(
                    mass, z0, half_width, spec.foot.width + FOOT_CLEARANCE, ry,
                    spec.swing_speed, MIN_SWING_LEFT, DOUBLE_SUPPORT * spec.walk.step_pace,
                    MIN_SWING, push_duration, xi0))
        out[d.label] = row

    pend = robot_pendulum(spec)
    pushes = {f"{round(d * 100):d}cm": pend.impulse(d) for d in pend.distances}
    return RobotBounds(spec.name, mass, z0, w, dt_step, out, push_duration, pushes)
