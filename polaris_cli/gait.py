"""Walking engines: the single-step engine (Table 3.4) and the stride engine (Table 3.3).

Two modes (``mode``, ``--gait`` on push and eval):

* ``"thesis"``: open loop (thesis §3.4.1): walking parameters become joint targets
  through the analytic leg IK (kinematics.py); no sensor is read; a plan starts at the
  next step boundary.  Kept so the thesis's figures can be reproduced.
* ``"feedback"`` (default): the same walk, but *commanded* steps (a plan's, or queued
  ones) land where they are told and plans act at once:

  - a plan in double support starts its step now; one naming the foot in the air
    re-targets it (blending from where the swing is, over the time left); one naming
    the foot on the ground waits for the swing to land (``set_plan``);
  - a commanded step's swing leg is re-solved every tick from the state estimate
    (estimation.py, ``sense``): the foothold is relative to the *measured* stance sole in
    the level (gravity-aligned) frame and the sole is levelled against the measured
    attitude; a task-space loop on the measured swing sole (``FOOT_KP``, ``FOOT_KD``,
    horizontal) takes out the servos' lag;
  - a plan may give the foothold directly (``StepPlan.foothold``, from the stance sole)
    and the touchdown time (``swing_time``); a swing never gets less time than its leg
    needs (robot.toml ``[reach] swing_speed_m_s``).

  Measured (``benchmarks/step_tracking.py``: 2.5 N·s pushes, 4 sides x 8 phases, steps
  of 5/10/15 cm): landing error median 0.4-1.0 cm (thesis mode 3.3-4.2 cm); push to
  plan-in-effect median 54 ms, the tick after detection (thesis mode 231 ms).  The
  default walk (no plan) keeps the thesis's torso-frame placement and is bit-identical
  to thesis mode: with every foothold fixed in the level frame a walk in place drifted
  and fell after 18 s (torso tilt 1.4 -> 10.6 deg over its last 5 s), because a foot
  placed in the torso frame lands further along whichever way the torso leans, which
  is the open-loop walk's own balance.  So one IMU calibration serves both modes.

Single-step engine (:class:`SingleStepEngine`, the one strategies drive)
-----------------------------------------------------------------------
Every step has its own :class:`WalkParams` (the nine parameters of Table 3.4).  Steps
come from a queue, one per step, alternating feet; :meth:`SingleStepEngine.set_plan`
replaces the queue with a :class:`StepPlan` and says which foot moves first; when the
queue runs dry the engine walks on with its ``default`` parameters (``spec.walk``
unless told otherwise).  Every parameter set is checked against the robot's ranges
(``spec.check_params``): out of range is a :class:`ParameterError`.  Inside the ranges
some combinations ask more than the leg can give (10 % of uniformly random 4-step
plans, measured: e.g. a strong backward tilt with a long backward step needs the
ankle past its 70° limit); those targets are clamped to the leg's reach and joint
limits, as the servos' angle limits would clamp them, and counted in ``ik_clamped``
(a walk never raises halfway).

The engine plans in its own odometry frame (x forward, y left, on the ground):

* Footholds.  A step moves the walk centre ``C`` by ``(step_x, step_y)``; the swing
  foot lands at ``C + (0, ±y_offset)``.  Feet may not interpenetrate: a landing closer
  to the stance foot than the foot width is pushed out to that distance
  (counted in ``clamped_steps``), which is how a sideways walk closes its feet.
* Timing.  A step lasts ``step_pace``: a double-support phase (``double_support``
  fraction, default 0.2) and then single support.
* Centre of mass (LIPM, thesis §2.3.1, lipm.py).  In single support the CoM reference
  follows the pendulum about the stance ankle, ``x(t) = c1 e^{ωt} + c2 e^{−ωt}``,
  ``ω = sqrt(g / z0)`` with ``z0`` the CoM height, between two key frames: at the
  start of single support the CoM is at ``S + ρ (M₀ − S)`` and at its end at
  ``S + ρ (M₁ − S)``, with ``S`` the stance ankle and ``M₀``, ``M₁`` the feet's midpoints
  before and after the step.  ``ρ`` per axis is the steady-state LIPM gait's value
  for which the CoM velocity is continuous through a double support that moves the
  CoM at constant velocity: ``ρ_y = 2 / (2 + ω T_ds tanh(ω T_ss / 2))`` laterally,
  ``ρ_x = 2 / (2 + ω T_ds coth(ω T_ss / 2))`` fore/aft.  In double support the CoM
  is interpolated between key frames (the thesis's key-frame interpolation).
  The double support is a cubic Hermite between the key frames, matching the CoM
  velocity at the end of the last single support and at the start of the next: linear
  in the steady state, continuous when parameters change from step to step.
  ``start_prep`` adds that many step paces of double support to the first step from
  standing (default 0: 0.5-1.5 paces did not reduce the first step's ≈ 6° torso roll
  toward the swing side, measured; that roll comes from the stance hip roll sagging
  before the sway has any speed, and the walk recovers within two steps).
* The torso is placed so that the whole-body CoM (Pinocchio, kinematics.py) lands on
  the reference: two fixed-point iterations of torso position ← torso + (reference −
  CoM) per tick.
* Swing foot: horizontal move with a smooth step ``s − sin(2πs)/(2π)``, height
  ``step_height · (1 − cos 2πs) / 2`` (zero velocity at lift-off and touch-down).
* Posture: ``z_offset`` (torso origin to ankle), ``x_offset`` (the feet ahead of the
  CoM reference, i.e. the body shifted back by ``x_offset``), ``hip_pitch`` (torso
  tilt, + forward: the IK targets are expressed in the tilted torso frame and the
  ankles keep the soles level) and ``ankle_pitch``
  (+ leans the robot forward about the ankles: subtracted from the ankle-pitch joints)
  move linearly from the last step's value to this step's over the step.
* Servo sag feed-forward (:class:`SagCompensation`, on by default): the static torque
  of each leg joint in the planned pose, divided by the servo's position-loop
  stiffness, is added to its target.  Measured with the pybullet backend at the
  factory P gain (850): without it the knees sag 4.8° standing and the torso leans
  back 6.9° (concrete), and walking forward at step-x 3 cm falls backward after 1.5 s
  on concrete and on turf; with it the standing joint errors are < 0.01° and that walk
  covers 1.57 m in 20 s on concrete without a fall.  For comparison, P = 1700 without
  the feed-forward walks 2.30 m in 20 s (concrete) and does not fall either.  We keep
  the factory gain and the model-based feed-forward (it needs no sensor, and the real
  servos have the same compliance; not tried on hardware).  ``sag_compensation``:
  True (default) assumes each joint's own gain (robot.toml ``[servo_gains]``), a
  number one P gain for every joint, None turns it off; keep it equal to the backend's
  (:meth:`SingleStepEngine.for_backend` does).

Stride engine (:class:`StrideEngine`, Table 3.3)
-----------------------------------------------
A thin layer over the single-step engine: torso tilt angle, hip height (hip pitch
axis above the ankle), step length, step height and walking frequency ``f = 1/T``
with ``T`` one full cycle of two steps (the thesis's test used T = 650,000 µs), turned
into one :class:`WalkParams` per step, two per cycle.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Iterable
from dataclasses import dataclass, replace

import numpy as np

from polaris_cli.backends.base import sag_gain
from polaris_cli.errors import KinematicsError, ParameterError, UnknownNameError
from polaris_cli.kinematics import Kinematics, index_slot
from polaris_cli.lipm import lipm_coefficients, omega
from polaris_cli.robot import RobotSpec
from polaris_cli.servos import servo_gains
from polaris_cli.types import G, StepPlan, WalkParams

SIDES = ("left", "right")
_SIGN = {"left": 1.0, "right": -1.0}
FOOT_CLEARANCE = 0.0  # m, least gap between the two soles' inner edges
#: the walking engine's modes: the thesis's open loop, and feedback stepping (default)
GAIT_MODES = ("feedback", "thesis")
#: feedback mode: the least swing time left to a foot that is re-targeted in the air (s)
MIN_SWING_LEFT = 0.04
#: feedback mode: the least single support of a step re-timed before its lift-off (s)
MIN_SWING = 0.08
#: share of each step both feet are on the ground (the thesis's engine)
DOUBLE_SUPPORT = 0.2
#: feedback mode: the swing sole's task-space loop on top of the servos (see _swing_leg):
#: target + KP (want − measured) + KD (want velocity − measured velocity)
FOOT_KP = 1.0
FOOT_KD = 0.1  # s


def _other(side: str) -> str:
    return "right" if side == "left" else "left"


@dataclass
class _Step:
    """One planned step in the odometry frame (x, y arrays of shape (2,))."""

    params: WalkParams
    swing: str
    t0: float
    pace: float
    t_ds: float
    stance: np.ndarray  # stance ankle (x, y)
    start: np.ndarray  # swing foot at lift-off
    land: np.ndarray  # swing foot at touch-down
    com_ds0: np.ndarray  # CoM reference at the start of double support
    com_ss0: np.ndarray  # ... at the start of single support
    com_ss1: np.ndarray  # ... at the end of single support
    w: float
    prev: WalkParams  # posture at the start of the step
    dur: float = 0.0  # whole step: pace, plus the start-up double support if first
    v_ds0: np.ndarray | None = None  # CoM reference velocity entering double support
    v_ss0: np.ndarray | None = None  # ... at the start of single support (LIPM)
    v_ss1: np.ndarray | None = None  # ... at the end of single support (LIPM)
    centre0: np.ndarray | None = None  # walk centre before this step (to re-plan it)
    ss_t0: float = 0.0  # when the single-support CoM segment starts (moves on a re-target)
    # feedback mode: swing phase in [0, 1] and the commanded swing sole relative to the
    # stance sole (horizontal), both advanced tick by tick so a new target blends in
    s: float = 0.0
    cur: np.ndarray | None = None
    held: bool = False  # a commanded step: feedback mode places it closed loop


class SingleStepEngine:
    """Single-step walking engine: one :class:`WalkParams` per step (Table 3.4)."""

    def __init__(self, spec: RobotSpec, default: WalkParams | None = None,
                 double_support: float = DOUBLE_SUPPORT, first_foot: str = "left",
                 kinematics: object | None = None,
                 sag_compensation: float | bool | None = True,
                 start_prep: float = 0.0, mode: str = "feedback") -> None:

        if not 0.0 <= double_support < 0.9:
            raise ParameterError(f"double_support = {double_support}; use a fraction in "
                                 "[0, 0.9)")
        if first_foot not in SIDES:
            raise ParameterError(f"first_foot = '{first_foot}'; use 'left' or 'right'")
        if mode not in GAIT_MODES:
            raise UnknownNameError("gait mode", mode, list(GAIT_MODES))
        #: "feedback" (closed-loop swing, plans act at once) or "thesis" (open loop)
        self.mode = mode
        self.spec = spec
        self.kin = kinematics or Kinematics(spec)
        self._ankle_height = self.kin.geometry.ankle_height  # raises without leg roles
        self.double_support = float(double_support)
        if not 0.0 <= start_prep <= 4.0:
            raise ParameterError(f"start_prep = {start_prep}; use 0..4 step paces")
        #: extra double support, in step paces, of the first step from standing
        self.start_prep = float(start_prep)
        self.default = spec.check_step(default or spec.walk)
        self._first = first_foot
        self.queue: deque[WalkParams] = deque()
        self._step_ok: WalkParams | None = None  # the last step check_step accepted
        self.walking = True
        #: feed-forward for servo sag (None = off): each joint's Position P Gain (True)
        #: or one for all
        self.sag = None if sag_compensation is None or sag_compensation is False else \
            SagCompensation(spec, self.kin, None if sag_compensation is True
                            else float(sag_compensation))
        self.load = {"left": 0.5, "right": 0.5}
        #: the latest plan's centre of pressure (StepPlan.cop), None under the ankles
        self.cop: tuple[float, float] | None = None
        self._ankle_pitch_idx = [spec.index(f"{s}_ankle_pitch") for s in SIDES]
        #: the URDF's sign of each ankle pitch axis (+1: about +y, as the formulas mean)
        self._ankle_pitch_sign = [spec.joints[i].axis_sign for i in self._ankle_pitch_idx]
        self._leg_idx = {s: np.array(spec.leg_indices(s), dtype=np.intp) for s in SIDES}
        self._leg_slot = {s: index_slot(ix) for s, ix in self._leg_idx.items()}
        self.reset()

    # ------------------------------------------------------------------ inputs
    def reset(self) -> None:
        """Stand in the home stance of ``default`` at the origin; no step in progress."""
        p = self.default
        self.t = 0.0
        self.steps_taken = 0
        self.clamped_steps = 0
        self.ik_clamped = 0
        self.posture = p
        self.feet = {"left": np.array([0.0, p.y_offset]), "right": np.array([0.0, -p.y_offset])}
        self.centre = np.zeros(2)
        com_t = self.kin.com_fast(self.spec.home_q)
        self._com_torso = np.array(com_t, dtype=float)
        self.com_ref = np.zeros(2)
        self.com_vel = np.zeros(2)  # CoM reference velocity at the last key frame
        self._from_rest = True
        self.next_swing = self._first
        self._plan_foot: str | None = None  # first foot of a plan not yet begun
        self.step: _Step | None = None
        self.queue.clear()
        self.q = self.spec.home_q.copy()
        self.est = None  # the latest estimation.Estimate (feedback mode reads it)
        self._ref_vel = np.zeros(2)  # CoM reference velocity, last tick
        self._swing_meas_prev: tuple[str, tuple[float, float]] | None = None
        self._swing_want_prev: tuple[float, float] | None = None
        self._tick_dt = 0.01
        #: when the last plan took effect (engine time) and how: "now" (double support,
        #: its step begun at once), "swing" (took over the foot in the air), "boundary"
        self.plan_started_at: float | None = None
        self.plan_start_kind = ""
        self._plan_waiting = False
        # torso origin (x, y) in the odometry frame (updated every tick by _solve)
        cx, cy = self._com_xy(self.q, p.hip_pitch)
        self.torso: tuple[float, float] = (-p.x_offset - cx, -cy)

    def push(self, params: WalkParams) -> None:
        """Queue one step (validated against the robot's ranges)."""
        self.queue.append(self.spec.check_step(params))

    def extend(self, params: Iterable[WalkParams]) -> None:
        for p in params:
            self.push(p)

    def set_plan(self, plan: StepPlan) -> None:
        """Replace the queue with ``plan``: ``first_foot`` takes ``plan.steps[0]`` and the
        feet alternate from there.

        Thesis mode: from the next step boundary; the step in progress finishes first (a
        foot in the air cannot be recalled); if the foot now swinging is ``first_foot``,
        it steps again (two steps in a row).  ``foothold`` and ``swing_time`` are ignored.

        Feedback mode, at once: if ``first_foot`` is the step in progress's swing foot
        (in the air, or about to lift in double support), that step is re-targeted
        (:meth:`_retarget`); in double support with the other foot named, the step in
        progress is dropped and the plan's foot steps now (``plan.interrupt``, the
        default; else as in single support); in single support with the other foot in
        the air, that foot lands first and the plan starts after it.  Why the table
        strategies do not interrupt: on their light pushes near a step boundary the drop
        reversed a weight shift already under way and walking on survived where they fell;
        with ``interrupt=False`` cmp recovers 622 of 720 protocol pushes instead of 607
        (seed 2029, 16 / 1 discordant) and rl 610 instead of 600 (12 / 2), while dcm_step,
        which re-plans every tick, is unchanged (659 / 658).
        A strategy may call this every tick: re-targeting the same step is smooth.
        """
        if plan.first_foot not in SIDES:
            raise ParameterError(f"StepPlan.first_foot = '{plan.first_foot}'; use 'left' or "
                                 "'right'")
        steps = [self._check_step(p) for p in plan.steps]
        self.cop = plan.cop if self.mode == "feedback" else None
        self.queue.clear()
        self.queue.extend(steps)
        # _end_step would hand the next step to the other foot: the plan's foot wins
        self._plan_foot = plan.first_foot
        self._plan_waiting = True
        st = self.step
        if self.mode != "feedback" or st is None or not steps:
            return
        in_ds = self.t - st.t0 < st.t_ds - 1e-9
        if st.swing == plan.first_foot:
            self._retarget(self.queue.popleft(), plan.foothold, plan.swing_time)
            self._plan_foot = None
            self._mark_plan("now" if in_ds else "swing")
        elif in_ds and plan.interrupt:
            # both feet are down: the plan's first foot steps now
            self.centre = st.centre0.copy()
            self.com_vel = self._ref_vel.copy()
            self.step = None
            self._begin_step()
            if plan.foothold is not None or plan.swing_time is not None:
                self._retarget(self.step.params, plan.foothold, plan.swing_time)
            self._mark_plan("now")

    def _check_step(self, p: WalkParams) -> WalkParams:
        """``spec.check_step``, skipped for the very object accepted last: a strategy that
        re-plans every tick hands over the same (frozen) steps, and hashing them costs."""
        if p is not self._step_ok:
            self._step_ok = self.spec.check_step(p)
        return p

    def _mark_plan(self, kind: str) -> None:
        self.plan_started_at, self.plan_start_kind = self.t, kind
        self._plan_waiting = False

    def sense(self, estimate: object) -> None:
        """The tick's state estimate (estimation.Estimate): feedback mode places the swing
        foot relative to the measured stance sole in the level frame with it."""
        self.est = estimate

    def phase(self) -> tuple[str | None, float, bool, tuple[float, float]]:
        """The step in progress as the robot plans it: (swing foot or None when standing,
        seconds to its touchdown, still in double support, the soonest each foot (left,
        right) could touch down if a plan named it now; see :meth:`earliest_touchdown`)."""
        st = self.step
        if st is None:
            new_ds = self.double_support * self.default.step_pace + MIN_SWING
            return None, 0.0, True, (new_ds, new_ds)
        in_ds = self.t - st.t0 < st.t_ds - 1e-9
        # earliest_touchdown of both feet, its state read once
        swing = self._soonest_swing(st, in_ds)
        other = self._soonest_other(st, in_ds)
        soonest = (swing, other) if st.swing == "left" else (other, swing)
        return st.swing, max(0.0, st.t0 + st.dur - self.t), in_ds, soonest

    def earliest_touchdown(self, foot: str) -> float:
        """Seconds from now to the soonest touchdown of ``foot`` that a plan naming it now
        would get in feedback mode (travel time aside): what :meth:`set_plan` and
        :meth:`_retarget` allow, so that strategies time steps as the gait will run them.

        The foot in the air: :data:`MIN_SWING_LEFT`.  The step's foot still in double
        support: the double support left, then :data:`MIN_SWING`.  The other foot: a new
        step's double support (now, or after the foot in the air has landed), then
        :data:`MIN_SWING`."""
        st = self.step
        if st is None:
            return self.double_support * self.default.step_pace + MIN_SWING
        in_ds = self.t - st.t0 < st.t_ds - 1e-9
        if st.swing == foot:
            return self._soonest_swing(st, in_ds)
        return self._soonest_other(st, in_ds)

    def _soonest_swing(self, st: _Step, in_ds: bool) -> float:
        """:meth:`earliest_touchdown` of the step's own foot."""
        return (st.t0 + st.t_ds - self.t + MIN_SWING) if in_ds else MIN_SWING_LEFT

    def _soonest_other(self, st: _Step, in_ds: bool) -> float:
        """:meth:`earliest_touchdown` of the foot the step stands on."""
        new_ds = self.double_support * self.default.step_pace + MIN_SWING
        if in_ds:
            return new_ds
        return max(0.0, st.t0 + st.dur - self.t) + new_ds

    @property
    def stance_foot(self) -> str:
        """The support foot of the step in progress (or of the next one)."""
        if self.step is not None:
            return _other(self.step.swing)
        return _other(self._plan_foot or self.next_swing)

    def _retarget(self, p: WalkParams, foothold: tuple[float, float] | None = None,
                  swing_time: float | None = None) -> None:
        """Feedback mode: the step in progress lands per ``p`` (or at ``foothold``, x y
        from the stance sole) instead, touching down ``swing_time`` s from now if given.

        The foothold moves at once (the swing blends toward it over the time left; a
        landing closer to the stance foot than the foot width is pushed out, as in
        :meth:`_begin_step`); without ``swing_time`` the swing ends ``p.step_pace`` of
        single support after it began; never sooner than :data:`MIN_SWING_LEFT` from
        now, nor before a lift-off still to come has had :data:`MIN_SWING` of single
        support.  The CoM reference's single-support segment is re-planned to the new
        feet midpoint (from where it is now, if it has begun).
        """
        st = self.step
        assert st is not None and st.centre0 is not None
        s = _SIGN[st.swing]
        # plain floats on the (x, y) pairs, the same arithmetic as numpy's (a strategy may
        # re-plan every tick)
        px, py = st.stance.tolist()
        if foothold is not None:
            bx, by = px + float(foothold[0]), py + float(foothold[1])
        else:
            cx, cy = st.centre0.tolist()
            bx, by = cx + p.step_x, cy + (p.step_y + s * p.y_offset)
        min_gap = self.spec.foot.width + FOOT_CLEARANCE
        if s * (by - py) < min_gap:
            by = py + s * min_gap
            self.clamped_steps += 1
        self.centre = np.array([bx, by - s * p.y_offset])
        in_ds = self.t - st.t0 < st.t_ds - 1e-9
        if swing_time is not None:
            end = self.t + float(swing_time)
        else:
            end = st.t0 + st.t_ds + (1.0 - self.double_support) * p.step_pace
        if not st.held and not in_ds:  # an open-loop swing in the air: go on from here
            phase = (self.t - st.t0 - st.t_ds) / max(st.dur - st.t_ds, 1e-6)
            st.s = min(1.0, max(0.0, phase))
            st.cur = st.start - st.stance + (st.land - st.start) * _smooth(st.s)
        # the foot needs the time its leg takes to get there (robot [reach] swing speed)
        hx, hy = (st.start - st.stance if in_ds or st.cur is None else st.cur).tolist()
        # abs(complex): the C library's hypot, as np.hypot
        travel = abs(complex(bx - px - hx, by - py - hy)) / self.spec.swing_speed
        end = max(end, self.t + max(MIN_SWING_LEFT, travel),
                  st.t0 + st.t_ds + MIN_SWING if in_ds else 0.0)
        if st.held and st.t0 + st.dur - self.t < MIN_SWING_LEFT:
            end = st.t0 + st.dur  # about to land: a re-plan every tick must not defer it
        st.params, st.land, st.dur, st.held = p, np.array([bx, by]), end - st.t0, True
        if not in_ds and end - self.t < MIN_SWING_LEFT - 1e-9:
            # landing within MIN_SWING_LEFT: the CoM segment stays as planned.  Re-planned
            # over what is left (0 s on the tick a step ends) the LIPM's boundary velocity
            # divides by sinh(ω·0): measured, 142 m/s handed to the next step's double
            # support, whose reference then swung 1 m and bounced the robot off the ground
            return
        if not in_ds:
            st.com_ss0, st.ss_t0 = self.com_ref.copy(), self.t
        m1x, m1y = 0.5 * (px + bx), 0.5 * (py + by)
        t_ss = end - st.ss_t0
        rho_x, rho_y = self._rho(st.w, self.double_support * p.step_pace, t_ss)
        e1x, e1y = px + rho_x * (m1x - px), py + rho_y * (m1y - py)
        st.com_ss1 = np.array([e1x, e1y])
        e0x, e0y = st.com_ss0.tolist()
        (v0x, v1x), (v0y, v1y) = (_lipm_between_vel(e0x - px, e1x - px, st.w, t_ss),
                                  _lipm_between_vel(e0y - py, e1y - py, st.w, t_ss))
        st.v_ss1 = np.array([v1x, v1y])
        if in_ds:
            st.v_ss0 = np.array([v0x, v0y])

    @classmethod
    def for_backend(cls, spec: RobotSpec, backend: object,
                    default: WalkParams | None = None,
                    mode: str = "feedback", first_foot: str = "left",
                    sag_p_gain: float | None = None) -> SingleStepEngine:
        """The engine for ``backend``: sag feed-forward at the backend's servo P gain
        (or ``sag_p_gain``) where its servos sag (``servo_sag``, true for pybullet and
        hardware), none where they do not (the fake backend)."""
        sag = sag_gain(backend)
        if sag is not None and sag_p_gain is not None:
            sag = float(sag_p_gain)
        return cls(spec, default=default, sag_compensation=sag,
                   mode=mode, first_foot=first_foot)

    def set_default(self, params: WalkParams) -> None:
        """The parameters used whenever the queue is empty."""
        self.default = self.spec.check_step(params)

    # ------------------------------------------------------------------ planning
    def _com_xy(self, q: np.ndarray, pitch: float) -> tuple[float, float]:
        """Whole-body CoM (x, y) relative to the torso origin, torso pitched by ``pitch``."""
        cx, cy, cz = self.kin.com_fast(q).tolist()
        cp, sp = math.cos(pitch), math.sin(pitch)
        return cp * cx + sp * cz, cy

    def _z0(self, p: WalkParams) -> float:
        return p.z_offset + self._ankle_height + float(self._com_torso[2])

    def _begin_step(self) -> None:
        planned = bool(self.queue)
        p = self.queue.popleft() if self.queue else self.default
        swing = self._plan_foot or self.next_swing
        self._plan_foot = None
        stance = _other(swing)
        s = _SIGN[swing]
        S = self.feet[stance].copy()
        A = self.feet[swing].copy()
        centre = self.centre + np.array([p.step_x, p.step_y])
        B = centre + np.array([0.0, s * p.y_offset])
        min_gap = self.spec.foot.width + FOOT_CLEARANCE
        if s * (B[1] - S[1]) < min_gap:
            B[1] = S[1] + s * min_gap
            centre[1] = B[1] - s * p.y_offset
            self.clamped_steps += 1
        pace = p.step_pace
        t_ds = self.double_support * pace
        t_ss = pace - t_ds
        w = omega(self._z0(p), G)
        rho = np.array(self._rho(w, t_ds, t_ss))
        M0, M1 = 0.5 * (S + A), 0.5 * (S + B)
        ss0, ss1 = S + rho * (M0 - S), S + rho * (M1 - S)
        v_ss0, v_ss1 = _lipm_between_vel(ss0 - S, ss1 - S, w, t_ss)
        prep = self.start_prep * pace if self._from_rest else 0.0
        self.step = _Step(p, swing, self.t, pace, t_ds + prep, S, A, B, self.com_ref.copy(),
                          ss0, ss1, w, self.posture, pace + prep, self.com_vel.copy(),
                          v_ss0, v_ss1, centre0=self.centre.copy(),
                          ss_t0=self.t + t_ds + prep, held=planned)
        self._from_rest = False
        self.centre = centre
        if self._plan_waiting and planned:
            self._mark_plan("boundary")

    def _rho(self, w: float, t_ds: float, t_ss: float) -> tuple[float, float]:
        """Steady-state LIPM key-frame ratios (x, y) for this double/single support."""
        t_ss = max(t_ss, 1e-3)
        rho_y = 2.0 / (2.0 + w * t_ds * math.tanh(w * t_ss / 2.0))
        rho_x = 2.0 / (2.0 + w * t_ds / math.tanh(w * t_ss / 2.0))
        return rho_x, rho_y

    def _end_step(self) -> None:
        st = self.step
        assert st is not None
        self.feet[st.swing] = st.land.copy()
        self.com_vel = st.v_ss1.copy()
        self.posture = st.params
        self.steps_taken += 1
        self.next_swing = _other(st.swing)
        self.step = None

    def _ik_clamped(self, q: np.ndarray, ankles: list[tuple[float, float, float]]) -> None:
        """Leg IK for targets the leg cannot reach or that need angles beyond the joint
        limits: the target is pulled onto the leg's reach and the angles are clamped to
        the limits, as the servos' angle limits would stop them (``ik_clamped`` counts
        the ticks; the foot then lands where the clamped leg puts it)."""
        for side, a in zip(SIDES, ankles, strict=True):
            q[self._leg_idx[side]] = self.kin.leg_ik_clamped(side, a)
        self.ik_clamped += 1

    # ------------------------------------------------------------------ output
    def tick(self, dt: float) -> np.ndarray:
        """Advance ``dt`` seconds; joint targets (robot order) for the new time."""
        self.t += dt
        self._tick_dt = dt
        ref0 = self.com_ref  # (com_ref is replaced, never written into)
        if self.step is None and self.walking:
            self._begin_step()
        st = self.step
        if st is not None and self.t >= st.t0 + st.dur - 1e-9:
            # finish this step exactly at its end, then start the next one
            self._end_step()
            if self.walking:
                self._begin_step()
            st = self.step
        feet_z = {"left": 0.0, "right": 0.0}
        feet = dict(self.feet)  # (entries are replaced below, never written into)
        if st is None:  # standing: the CoM reference is at rest
            post = self.posture
            self.com_vel = np.zeros(2)
            self._from_rest = True
        else:
            tau = self.t - st.t0
            a = min(1.0, tau / st.dur)
            post = _lerp_params(st.prev, st.params, a)
            if tau < st.t_ds:
                self.com_ref = _hermite(st.com_ds0, st.v_ds0, st.com_ss0, st.v_ss0, st.t_ds,
                                        tau)
            else:
                closed = self.mode == "feedback" and st.held
                if closed:  # the segment moves when a step is re-targeted
                    t_ss, ts = st.t0 + st.dur - st.ss_t0, self.t - st.ss_t0
                else:
                    t_ss, ts = st.dur - st.t_ds, tau - st.t_ds
                # axis by axis on floats (_lipm_between is elementwise: the same numbers)
                px, py = st.stance.tolist()
                (ax, ay), (bx, by) = st.com_ss0.tolist(), st.com_ss1.tolist()
                self.com_ref = np.array([_lipm_between(ax - px, bx - px, st.w, t_ss, ts) + px,
                                         _lipm_between(ay - py, by - py, st.w, t_ss, ts) + py])
                if closed:
                    sp = self._swing_phase(st, dt)
                    feet[st.swing] = st.stance + st.cur
                else:
                    sp = ts / t_ss
                    smooth = sp - math.sin(2.0 * math.pi * sp) / (2.0 * math.pi)
                    feet[st.swing] = st.start + (st.land - st.start) * smooth
                feet_z[st.swing] = st.params.step_height * 0.5 * (1.0 - math.cos(2 * math.pi * sp))
        # each foot's share of the weight: by the CoM reference between the feet, all
        # of it on the stance foot in single support
        if st is not None and self.t - st.t0 >= st.t_ds:
            self.load = {st.swing: 0.0, _other(st.swing): 1.0}
        else:
            yl, yr = feet["left"][1], feet["right"][1]
            wl = (self.com_ref[1] - yr) / (yl - yr) if abs(yl - yr) > 1e-6 else 0.5
            wl = min(1.0, max(0.0, wl))
            self.load = {"left": wl, "right": 1.0 - wl}
        self._ref_vel = (self.com_ref - ref0) / dt if dt > 0 else self._ref_vel
        swing = None
        if (self.mode == "feedback" and self.est is not None and st is not None
                and st.held and self.t - st.t0 >= st.t_ds):
            swing = (st.swing, st.cur, feet_z[st.swing])
        self.q = self._solve(feet, feet_z, post, swing)
        return self.q

    def _swing_phase(self, st: _Step, dt: float) -> float:
        """Feedback mode: advance the swing phase and the commanded swing sole one tick.

        The phase runs to 1 exactly at the step's (possibly moved) end; the sole moves by
        the same share of the smooth curve ``s − sin(2πs)/2π`` that is left toward the
        current target, so an unchanged target gives the thesis's curve exactly and a new
        one blends in without a jump."""
        if st.cur is None:
            st.cur, st.s = st.start - st.stance, 0.0
        left = st.t0 + st.dur - (self.t - dt)  # swing time left as of the last tick
        s0 = st.s
        s1 = 1.0 if left <= dt + 1e-12 else s0 + (1.0 - s0) * dt / left
        s1 = min(1.0, max(s0, s1))
        f0, f1 = _smooth(s0), _smooth(s1)
        if f0 < 1.0:
            (lx, ly), (px, py), (cx, cy) = st.land.tolist(), st.stance.tolist(), st.cur.tolist()
            tx, ty = lx - px, ly - py  # the target, from the stance sole
            st.cur = np.array([cx + (tx - cx) * (f1 - f0) / (1.0 - f0),
                               cy + (ty - cy) * (f1 - f0) / (1.0 - f0)])
        st.s = s1
        return s1

    def _solve(self, feet: dict[str, np.ndarray], feet_z: dict[str, float],
               post: WalkParams, swing: tuple[str, np.ndarray, float] | None = None
               ) -> np.ndarray:
        """Joint targets putting the whole-body CoM over ``com_ref`` with ``feet``.

        ``swing`` = (side, sole offset from the stance sole, height) re-solves that leg
        closed loop from the estimate (:meth:`_swing_leg`)."""
        pitch = post.hip_pitch
        cp, sp = math.cos(pitch), math.sin(pitch)
        h = post.z_offset  # torso origin above the ankles when the feet are on the ground
        q = self.q.copy()
        tx, ty = self.torso
        # plain floats (a few numpy scalar operations per tick cost more than the IK)
        ref_x, ref_y = self.com_ref.tolist()
        target_x, target_y = ref_x - post.x_offset, ref_y
        soles = [(*feet[side].tolist(), -h + feet_z[side]) for side in SIDES]
        for _ in range(2):
            ankles = []
            for fx, fy, dz in soles:
                # ankle in the level frame at the torso origin, then into the tilted torso
                dx, dy = fx - tx, fy - ty
                ankles.append((cp * dx - sp * dz, dy, sp * dx + cp * dz))
            try:
                self.kin.legs_ik_into(q, ankles[0], ankles[1])
            except KinematicsError:
                self._ik_clamped(q, ankles)
            cx, cy = self._com_xy(q, pitch)
            tx, ty = target_x - cx, target_y - cy
        self.torso = (tx, ty)
        lean = -pitch - post.ankle_pitch
        for i, sg in zip(self._ankle_pitch_idx, self._ankle_pitch_sign, strict=True):
            q[i] += sg * lean
        if swing is not None:
            self._swing_leg(q, *swing)
        else:
            self._swing_meas_prev = self._swing_want_prev = None
        q = self.spec.clamp(q)  # tilt and ankle pitch can push an ankle past its limit
        self.q_ik = q.copy()  # the pose the gait wants the joints at
        if self.sag is not None:
            q = q + self.sag.offsets(q, pitch, self.load, self.cop)
        return q

    def _swing_leg(self, q: np.ndarray, side: str, rel: np.ndarray, height: float) -> None:
        """Feedback mode: the swing leg's joints that put its sole at ``rel`` (x, y) from
        the *measured* stance sole and ``height`` above it, in the level frame, with the
        sole level (the estimate's attitude, not the commanded torso tilt)."""
        est = self.est
        R = est.R  # type: ignore[attr-defined]
        # plain floats, axis by axis: ~15 numpy operations fewer per tick, the same arithmetic
        sx, sy, sz = est.soles[_other(side)].tolist()  # type: ignore[attr-defined]
        fx, fy, _ = est.soles[side].tolist()  # type: ignore[attr-defined]
        wx, wy = rel.tolist()
        mx, my = fx - sx, fy - sy  # the measured swing sole (its height is not fed back)
        dt = max(self._tick_dt, 1e-6)
        prev = self._swing_meas_prev
        vx, vy = ((mx - prev[1][0]) / dt, (my - prev[1][1]) / dt) if (
            prev is not None and prev[0] == side) else (0.0, 0.0)
        self._swing_meas_prev = (side, (mx, my))
        want = self._swing_want_prev
        ux, uy = ((wx - want[0]) / dt, (wy - want[1]) / dt) if want is not None else (0.0, 0.0)
        self._swing_want_prev = (wx, wy)
        # horizontal only: pressing the foot down made it stamp (see FOOT_KP)
        cx = FOOT_KP * (wx - mx) + FOOT_KD * (ux - vx)
        cy = FOOT_KP * (wy - my) + FOOT_KD * (uy - vy)
        # (stance + want + correction) + ankle height, each axis in numpy's order
        target = np.array([sx + wx + cx + 0.0, sy + wy + cy + 0.0,
                           sz + height + 0.0 + self._ankle_height])
        sol, clamped = self.kin.swing_leg_ik(side, R.T.dot(target), R.T)  # sole level (.dot: @)
        self.ik_clamped += clamped
        q[self._leg_slot[side]] = sol


def _smooth(s: float) -> float:
    """The swing's horizontal profile: zero velocity at lift-off and touch-down."""
    return s - math.sin(2.0 * math.pi * s) / (2.0 * math.pi)


class SagCompensation:
    """Feed-forward for servo compliance: the static torque each leg joint must give,
    divided by the servo's position-loop stiffness, added to its target.

    A position servo holds ``τ = K (q* − q)``, so under a load ``τ`` it settles
    ``τ/K`` short of its goal: Polaris's crouched knees (≈ 4 N·m each standing,
    twice that in single support) sag several degrees and the torso tips back (6.9°
    standing on concrete without this, measured).  This is open loop and model based
    (no sensor): Pinocchio's static torque ``g(q) − Jᵀ f`` for the planned pose, with
    each foot's share of the weight as a vertical ground reaction under its ankle
    (all of it under the stance foot in single support, shared by the CoM reference's
    lateral position in double support).  ``K = τ_stall · (P/128) · 4096/(2π) / 885``
    (servos.servo_gains, the backends' servo law); the real robot's servos have the
    same compliance, so the same feed-forward serves hardware.
    """

    def __init__(self, spec: RobotSpec, kin: object, p_gain: float | None = None) -> None:
        """``p_gain``: one Position P Gain for every joint (None: each joint's own)."""
        import pinocchio as pin

        self.pin = pin
        self.kin = kin
        self.model = kin.model  # type: ignore[attr-defined]
        self.data = self.model.createData()
        self.mass = float(sum(i.mass for i in self.model.inertias))
        self.fext = pin.StdVec_Force()
        for _ in range(self.model.njoints):
            self.fext.append(pin.Force.Zero())
        self.ankle_jid = {s: self.model.getJointId(spec.joints[spec.leg_indices(s)[-1]].name)
                          for s in SIDES}
        # the ground reaction is vertical in the torso's axes; pin.Force takes it in the
        # ankle joint's frame (the torso's own axes on Polaris, so no rotation there)
        zero = kin.to_pin(np.zeros(spec.dof))  # type: ignore[attr-defined]
        pin.forwardKinematics(self.model, self.data, zero)
        self.rot: dict[str, np.ndarray | None] = {}  # torso axes -> ankle joint axes
        for s, jid in self.ankle_jid.items():
            R0 = np.array(self.data.oMi[jid].rotation)
            self.rot[s] = None if np.allclose(R0, np.eye(3), atol=1e-12) else R0.T.copy()
        leg = [i for s in SIDES for i in spec.leg_indices(s)]
        self.leg = np.array(leg, dtype=np.intp)
        self.v_cols = np.asarray(kin.v_index, dtype=np.intp)[self.leg]  # type: ignore[attr-defined]
        gains = spec.position_gains(p_gain)[0]
        models = [spec.servo_models[spec.joints[i].servo_model] for i in leg]
        self.inv_k = np.array([
            1.0 / servo_gains(m.stall_torque, float(gains[i]),
                              ticks_per_rad=m.ticks_per_rev / (2.0 * math.pi),
                              pwm_max=m.pwm_max)[0] for i, m in zip(leg, models, strict=True)])
        self.qp = kin._q.copy()  # type: ignore[attr-defined]
        self.qp[:3] = 0.0  # the torso at the origin (only its pitch changes, per tick)
        self.q_index = kin.q_index  # type: ignore[attr-defined]
        #: each ankle's external force as a writable view of its 6 numbers (linear,
        #: angular) inside ``fext``, which is never resized: writing 3 numbers a tick
        #: costs a tenth of building a pin.Force from two new arrays
        self._wrench = {s: self.fext[jid].vector for s, jid in self.ankle_jid.items()}

    def offsets(self, q: np.ndarray, pitch: float, load: dict[str, float],
                cop: tuple[float, float] | None = None) -> np.ndarray:
        """Target offsets (rad, robot order) for pose ``q``, torso pitch, foot loads, and
        where each loaded sole's reaction acts: ``cop`` (x, y) m from its ankle (None:
        under it).  Off the ankle, the reaction's moment ``r × f`` is the ankle torque
        that moves the centre of pressure there (the ankle strategy)."""
        pin = self.pin
        qp = self.qp
        qp[self.q_index] = q
        qp[3:7] = (0.0, math.sin(pitch / 2), 0.0, math.cos(pitch / 2))  # x y z w
        for side in SIDES:
            f = load[side] * self.mass * G
            wrench = self._wrench[side]
            rot = self.rot[side]
            if rot is None:
                wrench[:3] = (0.0, 0.0, f)
                wrench[3:] = (0.0, 0.0, 0.0) if cop is None else (cop[1] * f, -cop[0] * f, 0.0)
            else:
                moment = np.zeros(3) if cop is None else np.array([cop[1] * f, -cop[0] * f, 0.0])
                wrench[:3], wrench[3:] = rot @ np.array([0.0, 0.0, f]), rot @ moment
        tau = pin.computeStaticTorque(self.model, self.data, qp, self.fext)
        out = np.zeros(len(q))
        out[self.leg] = tau[self.v_cols] * self.inv_k
        return out


def standing_targets(spec: RobotSpec, p_gain: float | bool | None = True,
                     params: WalkParams | None = None) -> np.ndarray:
    """The joint targets the single-step engine starts from: the stance of ``params``
    (default ``spec.walk``) through the IK, CoM over the feet, with the sag feed-forward
    for servos at ``p_gain`` (True: each joint's own; None: without it).  Backends
    settle the robot on these."""
    eng = SingleStepEngine(spec, default=params, sag_compensation=p_gain)
    eng.walking = False
    return eng.tick(0.0).copy()


def _lerp_params(a: WalkParams, b: WalkParams, u: float) -> WalkParams:
    """Posture parameters of ``b`` reached linearly from ``a``; step fields from ``b``."""
    # x + (y - x) u per field, by the constructor, not dataclasses.replace: a third of the
    # cost, every tick
    return WalkParams(b.step_x, b.step_y, b.step_height,
                      a.x_offset + (b.x_offset - a.x_offset) * u, b.y_offset,
                      a.z_offset + (b.z_offset - a.z_offset) * u, b.step_pace,
                      a.hip_pitch + (b.hip_pitch - a.hip_pitch) * u,
                      a.ankle_pitch + (b.ankle_pitch - a.ankle_pitch) * u)


def _hermite(p0: np.ndarray, v0: np.ndarray, p1: np.ndarray, v1: np.ndarray, T: float,
             t: float) -> np.ndarray:
    """Cubic Hermite key-frame interpolation: positions and velocities at both ends."""
    if T <= 0:
        return p1.copy()
    u = t / T
    u2, u3 = u * u, u * u * u
    h0, h1, h2, h3 = 2 * u3 - 3 * u2 + 1, (u3 - 2 * u2 + u) * T, -2 * u3 + 3 * u2, (u3 - u2) * T
    # axis by axis on floats: the numbers numpy gave for h0 p0 + h1 v0 + h2 p1 + h3 v1
    (a0, a1), (b0, b1), (c0, c1), (d0, d1) = p0.tolist(), v0.tolist(), p1.tolist(), v1.tolist()
    return np.array([h0 * a0 + h1 * b0 + h2 * c0 + h3 * d0, h0 * a1 + h1 * b1 + h2 * c1 + h3 * d1])


def _lipm_between_vel(x0: np.ndarray | float, x1: np.ndarray | float, w: float,
                      T: float) -> tuple[np.ndarray | float, np.ndarray | float]:
    """Velocities at t = 0 and t = T of the LIPM path of :func:`_lipm_between`
    (elementwise: arrays, or one axis as floats)."""
    sh, ch = math.sinh(w * T), math.cosh(w * T)
    v0 = w * (x1 - x0 * ch) / sh
    v1 = w * (x1 * ch - x0) / sh
    return v0, v1


def _lipm_between(x0: np.ndarray | float, x1: np.ndarray | float, w: float, T: float,
                  t: float) -> np.ndarray | float:
    """LIPM position at ``t`` going from ``x0`` (t=0) to ``x1`` (t=T) about a pivot at 0
    (elementwise: arrays, or one axis as floats).

    Solves ``c1 + c2 = x0``, ``c1 e^{ωT} + c2 e^{−ωT} = x1`` for the closed form
    ``x(t) = c1 e^{ωt} + c2 e^{−ωt}`` and evaluates it; with ``ẋ0`` recovered from the
    boundary values, ``lipm.lipm_coefficients`` gives the same (c1, c2).
    """
    sh = math.sinh(w * T)
    v0 = w * (x1 - x0 * math.cosh(w * T)) / sh
    c1, c2 = lipm_coefficients(x0, v0, w)
    return c1 * math.exp(w * t) + c2 * math.exp(-w * t)


# ---------------------------------------------------------------------------- stride


@dataclass(frozen=True)
class StrideParams:
    """Table 3.3, SI: torso tilt (rad), hip height (m), step length (m), step height (m),
    walking frequency (Hz, cycles of two steps per second)."""

    torso_tilt: float = 0.0
    hip_height: float = 0.325
    step_length: float = 0.0
    step_height: float = 0.03
    frequency: float = 1.0 / 0.65

    @property
    def cycle_time(self) -> float:
        """T = 1/f, one full cycle (two steps), s."""
        return 1.0 / self.frequency


class StrideEngine:
    """Stride engine (Table 3.3): whole cycles of two steps on the single-step engine."""

    def __init__(self, spec: RobotSpec, stride: StrideParams | None = None,
                 double_support: float = DOUBLE_SUPPORT) -> None:
        self.spec = spec
        self.engine = SingleStepEngine(spec, double_support=double_support)
        self.set_stride(stride or StrideParams(hip_height=self._hip_height(spec.walk)))

    def _hip_height(self, p: WalkParams) -> float:
        return p.z_offset - self._hip_drop()

    def _hip_drop(self) -> float:
        """Torso origin to the hip pitch axes, m (down)."""
        d = self.spec.ik
        if d is not None:
            return d.thdz + d.hthfz
        return -self.engine.kin.geometry.hips["left"][2]  # type: ignore[attr-defined]

    def to_walk_params(self, s: StrideParams) -> WalkParams:
        """The per-step parameters one stride means (validated)."""
        if not (math.isfinite(s.frequency) and s.frequency > 0):
            raise ParameterError(f"walking frequency = {s.frequency} Hz; it must be > 0")
        p = replace(self.spec.walk, hip_pitch=s.torso_tilt,
                    z_offset=s.hip_height + self._hip_drop(), step_x=s.step_length,
                    step_height=s.step_height, step_pace=0.5 * s.cycle_time)
        return self.spec.check_step(p)

    def set_stride(self, s: StrideParams) -> None:
        """Walk with ``s`` from the next step on (whole cycles, two steps each)."""
        self.stride = s
        self.engine.set_default(self.to_walk_params(s))

    def tick(self, dt: float) -> np.ndarray:
        return self.engine.tick(dt)
