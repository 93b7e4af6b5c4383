"""DCM stepping: choose the next foothold and its touchdown time every tick.

The strategy reads the state estimate (``obs.estimate``, polaris_cli/estimation.py: the
DCM ξ = x + ẋ/ω relative to the stance sole in the level frame, from IMU + leg FK, never
sim truth) and needs the feedback gait, which re-targets the foot in the air with every
plan (``--gait feedback``, the default).  After the push detector's first event it
re-plans every control tick until the robot is captured, then lets the walk go on.

One step (Khadiv et al. 2016, 2020: step location and timing adaptation).  With the CoP
at the stance sole p, the DCM at touchdown, ``T`` s from now, is
``ξ_T = p + (ξ − p) e^{ωT}``.  For each candidate ``T`` on a grid between the shortest
swing the leg can still make and the gait's nominal touchdown, the foothold ``u``
minimises ``w_u ‖u − u_nom‖² + w_b ‖(ξ_T − u) − b_nom‖²`` in closed form, is clipped to
the robot's reach, and the pair (u, T) with the least cost, timing term
``w_T (T − T_nom)²`` included, is the plan.  ``u_nom`` is the walk's nominal foothold
and ``b_nom`` the steady DCM offset of walking in place: laterally
``2 y_offset / (1 + e^{ω T_step})`` inside the new foot, zero fore/aft.  ``w_b ≫ w_u``:
capture first, stay near the nominal stance second.

Which foot: the foot in the air steps (it is the only one that can this instant); in
double support, the foot past whose sole the DCM has left the support laterally (by more
than ``lateral_margin``), else the gait's next foot (walking alternates).  A swing foot that would have to
cross the stance foot to reach ξ is held at the narrowest stance (the gait's foot-width
rule) and, since then the clipped offset grows with ``T``, touches down as soon as it
can, so that the other foot takes the next step: cross-over is never commanded.

Reach (robot.toml ``[reach]``): fore/aft ``step_x_m``, outward ``step_y_m`` beyond the
walk's stance width, and ``swing_speed_m_s`` for the shortest swing over a distance.
Captured: at a touchdown, the planned foothold within ``capture_tol`` of the nominal one.
"""

from __future__ import annotations

import math
from typing import ClassVar

import numpy as np

from polaris_cli.plugins import Registry, hookimpl
from polaris_cli.robot import RobotSpec
from polaris_cli.strategy import Strategy
from polaris_cli.types import Observation, PushEvent, StepPlan

#: least and default swing speed (m/s) when the robot's [reach] does not say
SWING_SPEED = 0.6


class DcmStep(Strategy):
    """Step-location and step-timing adaptation on the estimated DCM, every tick."""

    name: ClassVar[str] = "dcm_step"
    description: ClassVar[str] = ("re-plans foothold and touchdown time every tick from the "
                                  "estimated DCM (needs --gait feedback)")

    def __init__(self, w_u: float = 1.0, w_b: float = 50.0, w_t: float = 2.0,
                 grid: int = 16, lateral_margin: float = 0.02,
                 capture_tol: float = 0.01, min_swing: float = 0.06) -> None:
        self.w_u, self.w_b, self.w_t = w_u, w_b, w_t
        self.grid, self.lateral_margin = int(grid), lateral_margin
        self.capture_tol, self.min_swing = capture_tol, min_swing
        self.robot: RobotSpec | None = None

    def reset(self, robot: RobotSpec, seed: int = 0) -> None:
        self.robot = robot
        walk = robot.walk
        self.y_off = walk.y_offset
        self.x_range = robot.step_range("step_x")
        lo, hi = robot.step_range("step_y")
        self.y_out = max(abs(lo), abs(hi))  # outward reach beyond the stance width
        self.w_min = robot.foot.width
        self.speed = float(getattr(robot, "swing_speed", 0.0) or SWING_SPEED)
        self.done = False
        self._last_swing: str | None = None
        self.last: tuple[np.ndarray, float] | None = None

    # ------------------------------------------------------------------ strategy
    def react(self, event: PushEvent, obs: Observation) -> StepPlan | None:
        self.done = False
        return self._plan(obs)

    def replan(self, obs: Observation) -> StepPlan | None:
        return None if self.done else self._plan(obs)

    # ------------------------------------------------------------------ the step
    def _foot(self, est: object) -> str:
        swing = est.swing  # type: ignore[attr-defined]
        if swing is not None and not est.double_support:  # type: ignore[attr-defined]
            return swing
        soles = est.soles  # type: ignore[attr-defined]
        xi_y = float(est.dcm[1]) + soles[est.stance][1]  # type: ignore[attr-defined]
        if xi_y - soles["left"][1] > self.lateral_margin:
            return "left"  # the DCM left the support past the left foot: it steps out
        if soles["right"][1] - xi_y > self.lateral_margin:
            return "right"
        return swing or ("left" if est.stance == "right" else "right")  # type: ignore[attr-defined]

    def _plan(self, obs: Observation) -> StepPlan | None:
        robot, est = self.robot, obs.estimate
        if robot is None or est is None:
            return None
        foot = self._foot(est)
        s = 1.0 if foot == "left" else -1.0
        stance_side = "right" if foot == "left" else "left"
        soles = est.soles
        # the frame: the sole the robot stands on while this foot swings
        p = soles[stance_side][:2]
        xi = np.asarray(est.dcm, dtype=float) + soles[est.stance][:2] - p
        w = est.omega
        walk = robot.walk
        in_air = est.swing == foot and not est.double_support
        t_nom = est.step_left if est.swing == foot else walk.step_pace
        t_lo = min(self.min_swing, t_nom)  # never defer a touchdown that is due sooner
        here = (soles[foot][:2] - p) if in_air else None
        u_nom = np.array([0.0, s * 2.0 * self.y_off])
        b0 = 2.0 * self.y_off / (1.0 + math.exp(w * walk.step_pace))
        b_nom = np.array([0.0, -s * b0])
        lo_y, hi_y = (self.w_min, 2.0 * self.y_off + self.y_out)
        best: tuple[float, np.ndarray, float] | None = None  # (cost, u, T)
        for k in range(self.grid):
            T = t_lo + (t_nom - t_lo) * k / max(1, self.grid - 1)
            xi_t = xi * math.exp(w * T)  # p is the origin of this frame
            u = (self.w_u * u_nom + self.w_b * (xi_t - b_nom)) / (self.w_u + self.w_b)
            u[0] = min(max(u[0], self.x_range[0]), self.x_range[1])
            u[1] = s * min(max(s * u[1], lo_y), hi_y)
            if here is not None:  # the foot in the air gets only so far in T
                d = float(np.hypot(*(u - here)))
                if d > self.speed * T:
                    u = here + (u - here) * (self.speed * T / d)
            cost = (self.w_u * float(np.sum((u - u_nom) ** 2))
                    + self.w_b * float(np.sum((xi_t - u - b_nom) ** 2))
                    + self.w_t * (T - t_nom) ** 2)
            if best is None or cost < best[0]:
                best = (cost, u, T)
        assert best is not None
        _, u, T = best
        # captured: a new step begins and its best foothold is the nominal one
        if est.swing != self._last_swing and self._last_swing is not None and \
                float(np.hypot(*(u - u_nom))) < self.capture_tol:
            self.done = True
        self._last_swing = est.swing
        self.last = (u, T)
        return StepPlan((walk, walk), foot, note=f"dcm step {foot} to ({u[0]:+.3f}, "
                                                 f"{u[1]:+.3f}) m in {T:.2f} s",
                        foothold=(float(u[0]), float(u[1])), swing_time=float(T))


@hookimpl
def polaris_register(registry: Registry) -> None:
    registry.add_strategy(DcmStep)
