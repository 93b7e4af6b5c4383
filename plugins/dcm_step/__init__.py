"""DCM stepping: choose the next foothold and its touchdown time every tick.

The strategy reads the state estimate (``obs.estimate``, polaris_cli/estimation.py: the
DCM ξ = x + ẋ/ω relative to the stance sole in the level frame, from IMU + leg FK, never
sim truth) and needs the feedback gait, which re-targets the foot in the air with every
plan (``--gait feedback``, the default).  After the push detector's first event it
re-plans every control tick until the robot is captured, then lets the walk go on.
That event is the detector's onset (``trigger = "onset"``: the class is not read, so
the 40 ms window that names it is not waited for): on the thesis protocol (seed 2027,
n = 360 per surface) the push is seen 15 / 20 ms after it starts instead of 55 / 60
(median / p95), 95.0 / 97.8 -> 95.3 / 98.6%; with the pendulum body 92.5 / 89.2 ->
93.9 / 96.4% (turf paired 31 / 5).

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
double support the feet alternate, unless the DCM has left the support sideways (past a
sole by ``lateral_margin``): then both feet are planned and the one whose step costs less
goes (step out, or first close in with the inner foot).  A swing foot that would have
to cross the stance foot to reach ξ is held at the narrowest stance (the gait's
foot-width rule) and, since the clipped offset then grows with ``T``, touches down as
soon as it can, so that the other foot takes the next step: cross-over is never
commanded.

Timing is the gait's: the estimate carries each foot's soonest touchdown
(``gait.earliest_touchdown``: a foot on the ground first finishes a double support,
then swings at least ``gait.MIN_SWING``), the grid of ``T`` starts there, and the foot
travels ``swing_speed`` only while in the air.  Assuming instead that a foot on the
ground could land 0.06 s from now (as this strategy did to session 5) made it plan steps
the gait stretched to >= 0.145 s, and stutter: a left-side hit while standing on the
right foot got 2-3 cm steps out, each too short to catch the DCM.  Measured on the
thesis protocol (seed 2027, random phase, n = 360 per surface): 90.3 -> 93.1% concrete,
86.4 -> 92.8% turf (README).

The ankle strategy (``ankle`` s after detection, 0.15 by default; ``ankle=0`` turns
it off): the stance foot pushes through the point of its sole nearest the DCM, at
most ``ankle_margin`` inside the edge (``StepPlan.cop``; the gait's sag feed-forward
turns it into the stance leg's joint torques), and the step is planned with the CoP
there (``ξ_T = c + (ξ − c) e^{ωT}``).  Measured with sim truth on a back push of 2.7
N·s: without it the stance sole's CoP stays within 4 cm of the ankle while the push
lasts; with it the CoP reaches the toe 40 ms after detection (a test asserts it).
``python benchmarks/dcm_ablation.py --surface turf
--sides front,left,right --impulses 2.7,3.2,3.7`` (n = 108): 74 with against 62
without (concrete 85 / 78); the thesis protocol (seed 2027, n = 360 per surface):
concrete 93.1 -> 93.9%, turf 92.8 -> 96.1% (paired 9 / 6 and 16 / 4, p = 0.012).
Windows of 0.1-0.3 s and margins of 0.02-0.05 m gave 73-85 of 108 on those sets.

The foothold goes 85% of the way from the nominal one to the DCM target
(``overstep``, :data:`OVERSTEP`): what the residual learner (plugins/stepout_drl)
learned to play on every push, twice; on the held-out thesis protocol it recovers 694
of 720 against 684 aiming at the target (12 / 2 paired, p = 0.013).  Why the target
overshoots is not traced (the LIPM's point foot and constant height are suspects).

A step out by the foot in the air (the DCM past the stance sole on that foot's side)
counts on a swing 1.2 x the robot's ``[reach]`` speed (``outer_swing``,
:data:`OUTER_SWING`): the candidates can then reach farther out in the same time.
Chosen on the thesis protocol's seed 2027 among 1.0 / 1.2 / 1.33 / 1.6 (paired against
1.0: +5 / -0, +6 / -1, +0 / -16), then held out: seed 2029 +3 / -0, seed 2031 +4 / -0
(session 17; 2027 is 96.9 / 99.4% with it).  The same belief for every step lost 84
pushes (plugins/stepout_drl's docstring): it pays only for the step that goes out.

Strong side pushes with the inner foot in the air (a left hit while the left foot
swings) are what it still loses: that foot must land first (no cross-over), and the
stance sole's CoP is at its outer edge within 50 ms of the push (sim truth) while
the DCM passes it; ``polaris bounds`` puts such a push's limit at 2.33 N·s from a
standing start (3.12 from the walk's DCM offset) against 6.01 for the favourable
side.  Holding the stance foot down in double support while the DCM is on it
(measured, session 13) saved none of them (41 against 43 of the 60 concrete left 40
and 50 cm pushes), nor did a smaller ankle margin or a longer window.  Traced in
session 15 (the 20 failures of the thesis protocol at seed 2027, all left hits at
phase 0.9-0.25: the left foot just lifted): the left foot is hurried down (0.06 s
left) while still rising and is 1-2 cm up when its step ends; the right foot's step
out then cannot lift, the CoM being over it, and lands 2 cm out of the 5 commanded.
None of these saved more than 2 of the 20 (experiment patches, not shipped): no climb
after a hurried re-target, the swing held until the estimate (or, as an oracle, sim
truth) says the foot is down, with or without reaching below the stance sole; the
ankle strategy on every candidate's own stance sole for the whole recovery (8 of 20,
but turf 355 -> 337 of 360); a 1 s window at a 1.5 cm margin (347 / 356 against 345 /
355).

Reach (robot.toml ``[reach]``): fore/aft ``step_x_m``, outward ``step_y_m`` beyond the
walk's stance width, and ``swing_speed_m_s`` for the shortest swing over a distance.
Captured: at ``CAPTURE_STEPS`` step starts in a row, the planned foothold within
``capture_tol`` of the nominal one and the torso within ``capture_tilt`` rad of upright.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, ClassVar

import numpy as np

from polaris_cli.gait import MIN_SWING
from polaris_cli.plugins import Registry, hookimpl
from polaris_cli.robot import RobotSpec
from polaris_cli.stepping import nominal_offset_y
from polaris_cli.strategy import Strategy
from polaris_cli.types import Observation, PushEvent, StepPlan

#: calm step starts in a row before the robot counts as captured
CAPTURE_STEPS = 3
#: the foothold 15% short of the DCM target: the one correction the residual learner
#: found, twice (sessions 9 and 13, seed-0 training pushes), checked on the held-out
#: thesis protocol (seed 2027, random phase, 720 pushes): 694 recovered against 684
#: aiming at the target (12 / 2 paired, p = 0.013).  Why it pays is not traced.
OVERSTEP = 0.85
#: the swing speed a step-out by the foot in the air counts on (the DCM heading to that
#: foot's side of the stance sole by more than ``lateral_margin``), x robot.toml's
#: ``[reach] swing_speed_m_s``: 1.2 of 1.0 / 1.2 / 1.33 / 1.6 on the thesis protocol's
#: seed 2027 (720 pushes: +0, +5 / -0, +6 / -1, +0 / -16 paired against 1.0), then
#: held out: seeds 2029 +3 / -0 and 2031 +4 / -0 (session 17).  Counting on it for
#: every step lost 84 pushes (plugins/stepout_drl): a faster belief pays only for the
#: step that goes out.
OUTER_SWING = 1.2


class DcmStep(Strategy):
    """Step-location and step-timing adaptation on the estimated DCM, every tick."""

    name: ClassVar[str] = "dcm_step"
    description: ClassVar[str] = ("re-plans foothold and touchdown time every tick from the "
                                  "estimated DCM (needs --gait feedback)")
    #: it reads the DCM, not the event's class: it acts on the detector's onset
    trigger: ClassVar[str] = "onset"

    def __init__(self, w_u: float = 1.0, w_b: float = 50.0, w_t: float = 2.0,
                 grid: int = 16, lateral_margin: float = 0.02, capture_tol: float = 0.01,
                 capture_tilt: float = 0.05, min_swing: float = 0.06,
                 overstep: float = OVERSTEP, hurry: float = 1.0, swing: float = 1.0,
                 outer_swing: float = OUTER_SWING,
                 adapt_timing: bool = True, predict: bool = True, ankle: float = 0.15,
                 ankle_margin: float = 0.03) -> None:
        self.w_u, self.w_b, self.w_t = w_u, w_b, w_t
        #: the ankle strategy: for ``ankle`` s after the push is detected (0: never) the
        #: stance foot pushes through the point of its sole nearest the DCM, at most
        #: ``ankle_margin`` inside the sole's edge (StepPlan.cop)
        self.ankle, self.ankle_margin = float(ankle), float(ankle_margin)
        self._t_react = -np.inf
        #: False: every step touches down when the walk would (its foothold adapts, its
        #: timing does not): the capture-point stepping baseline (plugins/capture_point)
        self.adapt_timing = adapt_timing
        #: False: aim at the DCM as it is now (the instantaneous capture point), not as
        #: the LIPM predicts it at touchdown; re-planned every tick, the two meet there
        self.predict = predict
        # residual knobs a learner may scale per push: the foothold's distance from the
        # nominal one x overstep (1.0: onto the DCM target; OVERSTEP by default), the
        # touchdown grid cut to the first hurry of its window (soonest .. nominal), and
        # the swing speed the plan counts on x swing (the gait still gives a swing the
        # time its leg needs)
        self.overstep, self.hurry, self.swing = overstep, hurry, swing
        #: x the swing speed for a step out by the foot in the air (:data:`OUTER_SWING`;
        #: 1.0: the speed of every other step, as before session 17)
        self.outer_swing = float(outer_swing)
        self.grid, self.lateral_margin = int(grid), lateral_margin
        self.capture_tol, self.capture_tilt = capture_tol, capture_tilt
        self.min_swing = min_swing
        self.robot: RobotSpec | None = None

    def reset(self, robot: RobotSpec, seed: int = 0) -> None:
        self.robot = robot
        walk = robot.walk
        self.y_off = walk.y_offset
        self.x_range = robot.step_range("step_x")
        lo, hi = robot.step_range("step_y")
        self.y_out = max(abs(lo), abs(hi))  # outward reach beyond the stance width
        self.w_min = robot.foot.width
        self.speed = robot.swing_speed
        self.done = False
        self._last_swing: str | None = None
        self._calm = 0
        self._t_react = -np.inf
        self._cop: tuple[float, float] | None = None
        foot_box = robot.foot
        m = self.ankle_margin
        self._cop_box = ((-foot_box.heel + m, foot_box.toe - m),
                         (-foot_box.width / 2 + m, foot_box.width / 2 - m))

    # ------------------------------------------------------------------ strategy
    def react(self, event: PushEvent, obs: Observation) -> StepPlan | None:
        self.done = False
        if self._t_react == -np.inf:
            self._t_react = float(obs.t)
        return self._plan(obs)

    def replan(self, obs: Observation) -> StepPlan | None:
        return None if self.done else self._plan(obs)

    # ------------------------------------------------------------------ the step
    def _best_step(self, est: Any, foot: str) -> tuple[float, tuple[float, float], float]:
        """(cost, foothold (x, y) from the other sole, touchdown in s) of the best step by
        ``foot``: the grid over T, the closed-form foothold, reach and travel clipped.

        Plain floats, candidate by candidate: on 16 candidates x 2 axes that is ~3x faster
        than the ~40 numpy calls it replaced (and the same arithmetic, bit for bit)."""
        robot = self.robot
        assert robot is not None
        walk = robot.walk
        stance_side = "right" if foot == "left" else "left"
        soles = est.soles
        px, py = _xy(soles[stance_side])  # the frame: the sole the robot stands on meanwhile
        sx, sy = _xy(soles[est.stance])
        dx, dy = _xy(est.dcm)
        xix, xiy = dx + sx - px, dy + sy - py
        w = est.omega
        in_air = est.swing == foot and not est.double_support
        t_nom = est.step_left if est.swing == foot else walk.step_pace
        # the gait's own soonest touchdown (a foot on the ground first finishes a double
        # support); never defer a touchdown that is due sooner than min_swing
        soonest = est.soonest[0 if foot == "left" else 1]
        t_lo = max(soonest, min(self.min_swing, t_nom))
        t_nom = max(t_nom, t_lo)
        # the stepping foot covers at most swing_speed x its time in the air
        lift = 0.0 if in_air else max(0.0, soonest - MIN_SWING)
        fx, fy = _xy(soles[foot])
        hx, hy = fx - px, fy - py
        s = 1.0 if foot == "left" else -1.0
        # the nominal foothold and the DCM offset are lateral: (0, uny) and (0, by), so
        # their fore/aft terms below are left out (x - 0.0 is x: the same numbers)
        uny = s * 2.0 * self.y_off
        by = nominal_offset_y(self.y_off, w, walk.step_pace, foot)
        # every candidate touchdown
        T = (_linspace(t_lo, t_lo + self.hurry * (t_nom - t_lo), self.grid)
             if self.adapt_timing else [t_nom])
        # the CoP meanwhile: under the stance ankle, or where the ankle strategy puts it
        cop = self._cop if self._cop is not None and stance_side == est.stance else None
        cx, cy = cop if cop is not None else (0.0, 0.0)
        predict, w_u, w_b, w_t, over = self.predict, self.w_u, self.w_b, self.w_t, self.overstep
        w_sum, wu_x, wu_y = w_u + w_b, w_u * 0.0, w_u * uny
        x_lo, x_hi = self.x_range
        y_lo, y_hi = self.w_min, 2.0 * self.y_off + self.y_out
        speed = self.speed * self.swing
        if in_air and s * xiy > self.lateral_margin:  # the foot in the air steps out
            speed *= self.outer_swing
        exp = math.exp
        # (the clips are written as comparisons, the same as min / max and faster)
        best_cost, best_u, best_t = math.inf, (0.0, 0.0), 0.0
        for k, t in enumerate(T):
            grow = exp(w * t) if predict else 1.0
            if cop is not None:
                xtx, xty = cx + grow * (xix - cx), cy + grow * (xiy - cy)
            else:
                xtx, xty = grow * xix, grow * xiy
            ux = (wu_x + w_b * xtx) / w_sum
            uy = (wu_y + w_b * (xty - by)) / w_sum
            if over != 1.0:
                ux, uy = 0.0 + over * ux, uny + over * (uy - uny)
            ux = x_lo if ux < x_lo else (x_hi if ux > x_hi else ux)
            out = s * uy  # outward from the stance sole
            uy = s * (y_lo if out < y_lo else (y_hi if out > y_hi else out))
            ddx, ddy = ux - hx, uy - hy
            d = abs(complex(ddx, ddy))  # the C library's hypot, as np.hypot (math.hypot is not)
            air = t - lift
            scale = speed * (0.0 if air < 0.0 else air) / (1e-9 if d < 1e-9 else d)
            if not scale < 1.0:
                scale = 1.0
            ux, uy = hx + ddx * scale, hy + ddy * scale
            ey, gx, gy, et = uy - uny, xtx - ux, xty - uy - by, t - t_nom
            cost = w_u * (ux * ux + ey * ey) + w_b * (gx * gx + gy * gy) + w_t * (et * et)
            if k == 0 or cost < best_cost:  # the first of equal costs, as np.argmin
                best_cost, best_u, best_t = cost, (ux, uy), t
        return float(best_cost), best_u, float(best_t)

    def _outside(self, est: Any) -> bool:
        """The DCM is laterally outside both soles by more than ``lateral_margin``."""
        y = float(est.dcm[1]) + est.soles[est.stance][1]
        return (y - est.soles["left"][1] > self.lateral_margin
                or est.soles["right"][1] - y > self.lateral_margin)

    def _plan(self, obs: Observation) -> StepPlan | None:
        robot, est = self.robot, obs.estimate
        if robot is None or est is None:
            return None
        self._cop = None
        if obs.t - self._t_react < self.ankle:  # the push lasts: CoP toward the DCM
            (x0, x1), (y0, y1) = self._cop_box
            dx, dy = _xy(est.dcm)
            self._cop = (min(max(dx, x0), x1), min(max(dy, y0), y1))
        if est.swing is not None and not est.double_support:
            foot = est.swing  # only the foot in the air can step this instant
            _, u, T = self._best_step(est, foot)
        elif self._outside(est):  # both feet down, the DCM out of the support sideways:
            # the foot whose step captures better (step out, or close in first)
            foot, (_, u, T) = min(((f, self._best_step(est, f)) for f in ("left", "right")),
                                  key=lambda c: c[1][0])
        else:  # walking: feet alternate
            foot = est.swing or ("left" if est.stance == "right" else "right")
            _, u, T = self._best_step(est, foot)
        u_nom_y = (1.0 if foot == "left" else -1.0) * 2.0 * self.y_off
        # captured: at CAPTURE_STEPS step starts in a row the best foothold is the nominal
        # one and the torso is upright (one was not enough: measured, a robot pushed right
        # at 3 N·s was let go at a nominal-looking step while still tipping, and fell)
        if est.swing != self._last_swing and self._last_swing is not None:
            # abs(complex): np.hypot's C library hypot, on floats
            calm = (abs(complex(u[0], u[1] - u_nom_y)) < self.capture_tol
                    and max(abs(est.roll), abs(est.pitch)) < self.capture_tilt)
            self._calm = self._calm + 1 if calm else 0
            self.done = self._calm >= CAPTURE_STEPS
        self._last_swing = est.swing
        walk = robot.walk
        return StepPlan((walk, walk), foot, note=f"dcm step {foot} to ({u[0]:+.3f}, "
                                                 f"{u[1]:+.3f}) m in {T:.2f} s",
                        foothold=u, swing_time=T, cop=self._cop)


def _xy(v: Any) -> tuple[float, float]:
    """The first two entries of a vector as Python floats (``tolist``: one call)."""
    x, y = v.tolist()[:2] if isinstance(v, np.ndarray) else (v[0], v[1])
    return float(x), float(y)


def _linspace(start: float, stop: float, num: int) -> Sequence[float]:
    """``np.linspace(start, stop, num)`` as floats, with numpy's arithmetic (i * step +
    start, the end point exact)."""
    div = num - 1
    if div <= 0:
        return [0.0 * (stop - start) + start][:num]
    delta = stop - start
    step = delta / div
    if step == 0:  # numpy's denormal branch
        ys = [i / div * delta + start for i in range(num)]
    else:
        ys = [i * step + start for i in range(num)]
    ys[-1] = stop
    return ys


@hookimpl
def polaris_register(registry: Registry) -> None:
    registry.add_strategy(DcmStep)
