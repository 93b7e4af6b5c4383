"""One push trial, judged: walk two steps, push, detect, react, recover (or fall).

Protocol (thesis section 4): the robot walks in place with its ``[walk]`` parameters;
after two steps it is hit (or, with ``push_phase``, at that fraction of the next
two-step cycle, for pushes at a random gait phase).  Each control tick the push
detector reads the IMU samples of that tick; the strategy sees the first push event
(and only the observation without sim truth) and may answer with a step plan, which
the walking engine starts at the next step boundary.

Judging uses sim truth only: the robot *fell* if a body other than the feet touched
the ground, or the torso tilted beyond the robot's ``[fall] tilt_deg``, within
``window`` seconds (default 3 s) after the push started.  *Success*, as in the
thesis, means it did not fall and took its recovery action; a strategy that never
acts (``uses_imu = False``, base case 1) succeeds by not falling.  Both ``survived``
and ``acted`` are recorded, so either definition can be tabulated.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from polaris_cli.backends.base import PendulumPushable, Pushable, model_label
from polaris_cli.backends.serial.connect import serial_backend
from polaris_cli.calibration_files import resolve_calibration
from polaris_cli.control import ControlLoop, WalkJudge
from polaris_cli.detectors import make_detector
from polaris_cli.errors import ParameterError
from polaris_cli.estimation import StateEstimator
from polaris_cli.experiment import TrialOptions, TrialResult, TrialSpec
from polaris_cli.gait import SingleStepEngine
from polaris_cli.paths import policy_path
from polaris_cli.plugins import get_registry
from polaris_cli.push import make_push as pendulum_push
from polaris_cli.push import parse_direction
from polaris_cli.robot import load_robot
from polaris_cli.strategy import Strategy
from polaris_cli.surfaces import load_surface
from polaris_cli.types import ImuSample, Observation, Push, PushEvent, StepPlan, Surface

#: seconds after the push in which a fall counts against the strategy
WINDOW = 3.0
#: the thesis's Δt of the pendulum force model
PUSH_DURATION = 0.1


def make_push(spec: TrialSpec, t_start: float, robot: Any = None) -> Push:
    """The spec's push: pendulum force model from the release distance (nominal plus
    the operator's offset), or a given impulse; at the spec's contact height.

    The pendulum is the robot's (``push.robot_pendulum``: robot.toml ``[push]``, the
    thesis's 2 kg / 1.4 m when it declares none, as on Polaris); ``robot`` is the loaded
    spec when the caller has it, else ``spec.robot`` is loaded."""

    angle = parse_direction(spec.direction)
    if spec.impulse_ns is not None:
        if not (math.isfinite(spec.impulse_ns) and spec.impulse_ns >= 0):
            from polaris_cli.errors import ParameterError

            raise ParameterError(f"impulse {spec.impulse_ns} N·s must be >= 0")
        return Push(angle, spec.impulse_ns / PUSH_DURATION, PUSH_DURATION, t_start,
                    height=spec.push_height_m)
    assert spec.distance_m is not None
    return replace(pendulum_push(angle, release_distance(spec), t_start,
                                 robot=spec.robot if robot is None else robot),
                   height=spec.push_height_m)


def release_distance(spec: TrialSpec) -> float:
    """Where the rope was let go, m: the nominal distance plus the operator's offset."""
    assert spec.distance_m is not None
    return spec.distance_m + spec.release_offset_m


def make_strategy(name: str, policy: str | None = None) -> Strategy:
    """A strategy instance from the registry; learned ones take their policy file."""

    cls = get_registry().get("strategy", name)
    if policy is not None:
        return cls(policy)
    return cls()


def backend_class(name: str) -> Any:

    return get_registry().get("backend", name)


def make_backend(name: str, opts: TrialOptions, gui: bool = False, robot: Any = None,
                 **extra: Any) -> Any:
    """A backend instance with the trial's backend options
    (:meth:`TrialOptions.backend_kwargs`: ``torque_scale``, per servo factors on the
    torque envelope for diagnostics such as benchmarks/torque_limit.py; ``p_gain`` /
    ``d_gain``, the servos' position-loop registers for gain experiments; the IMU's
    model and rate; the physics rate).  ``serial`` is the real robot: its flags
    (``opts.serial``) over robot.toml's ``[serial]`` (``robot``, the loaded spec); nothing
    opens until the backend is reset."""
    if name == "serial":
        return serial_backend(robot if robot is not None else load_robot("polaris"),
                              dict(opts.serial or {}))
    kw = opts.backend_kwargs()
    if gui:
        kw["gui"] = True
    return backend_class(name)(**{**kw, **extra})  # a randomised world's draw wins


#: ranges of the randomised world (issue "harder, fairer pushes"): each trial draws
#: its own from its seed, and the values drawn are stored with the result
WORLD_FRICTION = (0.5, 1.25)
WORLD_STIFFNESS = (0.5, 2.0)  # x the surface's contact stiffness (rigid: 5e4-2e5 N/m)
WORLD_MASS = 0.10  # +- fraction, per link
WORLD_TORQUE = 0.20  # +- fraction, per servo


def draw_world(surface: Surface, seed: int, backend_cls: Any) -> tuple[Surface, dict[str, Any],
                                                                        dict[str, float]]:
    """A randomised copy of ``surface``, backend options, and what was drawn."""
    import inspect

    rng = np.random.default_rng([seed, 0x5EED])
    friction = float(rng.uniform(*WORLD_FRICTION))
    if surface.contact_stiffness > 0:
        scale = float(np.exp(rng.uniform(*np.log(WORLD_STIFFNESS))))
        k, c = surface.contact_stiffness * scale, surface.contact_damping * math.sqrt(scale)
    else:  # a rigid floor made soft: stiffer than turf, softer than the engine's default
        k = float(np.exp(rng.uniform(np.log(5e4), np.log(2e5))))
        c = 400.0 * math.sqrt(k / 8e3)
    world = {"friction": friction, "contact_stiffness": k, "contact_damping": c}
    kw: dict[str, Any] = {}
    params = inspect.signature(backend_cls).parameters
    mass = rng.uniform(1 - WORLD_MASS, 1 + WORLD_MASS, 64)
    torque = rng.uniform(1 - WORLD_TORQUE, 1 + WORLD_TORQUE, 64)
    if "mass_scale" in params:
        kw["mass_scale"] = mass
        world["mass_scale_min"], world["mass_scale_max"] = float(mass.min()), float(mass.max())
    if "torque_scale" in params:
        kw["torque_scale"] = torque
        world["torque_scale_min"] = float(torque.min())
        world["torque_scale_max"] = float(torque.max())
    if "imu_unit" in params:  # another IMU unit than the one calibrated, per trial
        kw["imu_unit"] = "trial"
    surf = replace(surface, lateral_friction=friction, contact_stiffness=k, contact_damping=c)
    return surf, kw, world


@dataclass
class _Reactor:
    """The tick hook: detector over the tick's IMU samples, then the strategy."""

    detector: Any
    strategy: Strategy
    t_push: float
    timeline: list[tuple[float, str]] = field(default_factory=list)
    first: PushEvent | None = None
    plan: StepPlan | None = None
    plan_t: float | None = None
    #: training hook (``run_trial(forced_plan=...)``): this plan at ``forced_at``, no detector
    forced: StepPlan | None = None
    forced_at: float = 0.0
    replans: int = 0  # plans from Strategy.replan after the first event
    #: control time of the tick whose samples raised the first event (with sensor
    #: latency, later than the event's sample time)
    first_seen: float | None = None
    last_plan: StepPlan | None = None
    #: control time from which a detector event is taken for the push: the protocol
    #: pushes only after the robot's first steps (:func:`arm_time`), as the live trial
    #: arms its detectors when it asks for the push.  An event before is noted in the
    #: timeline, not answered, and the detector re-armed here (PushDetector.rearm):
    #: in randomised worlds the walk's start-up false-fires, and dcm_step answering it
    #: lost a push walking on survives (session 17, the harder protocol)
    armed_at: float = 0.0
    _ignored: bool = False

    def __call__(self, obs: Observation, samples: Sequence[ImuSample]) -> StepPlan | None:
        if self.forced is not None:
            if self.plan is None and obs.t >= self.forced_at:
                self.plan, self.plan_t = self.forced, obs.t
                self.timeline.append((obs.t, f"forced plan: {self.forced.note or 'steps'}, "
                                             f"first foot {self.forced.first_foot}"))
                return self.forced
            return None
        if not self.strategy.uses_imu:
            return None
        self.strategy.observe(obs, samples)
        if self.first is not None:
            plan = self.strategy.replan(obs)
            if plan is not None:
                self.replans += 1
                if self.plan is None:
                    self.plan, self.plan_t = plan, obs.t
                    self.timeline.append((obs.t, f"plan: {plan.note or 'steps'}, first foot "
                                                 f"{plan.first_foot}"))
                self.last_plan = plan
            return plan
        early = obs.t < self.armed_at
        if self._ignored and not early:
            self.detector.rearm()
            self._ignored = False
        for s in samples:
            ev = self.detector.update(s)
            if ev is None or self.first is not None:
                continue
            if early:
                self._ignored = True
                self.timeline.append((obs.t, f"ignored before the push can come: "
                                            f"{ev.state.name} ({ev.magnitude:.2f}, "
                                            f"{ev.angle_deg:.0f}°)"))
                continue
            self.first, self.first_seen = ev, obs.t
            self.timeline.append((obs.t, f"detected {ev.state.name} "
                                        f"({ev.magnitude:.2f}, {ev.angle_deg:.0f}°)"))
            plan = self.strategy.react(ev, obs)
            if plan is not None:
                self.plan, self.plan_t = plan, obs.t
                self.timeline.append((obs.t, f"plan: {plan.note or 'steps'}, first foot "
                                             f"{plan.first_foot}, {len(plan.steps)} step(s)"))
                return plan
        return None


@dataclass
class TrialRig:
    """A walk set up: the robot on its surface, the walking engine, the fall judge and
    the control loop, and the push scheduled when it is a push trial.  Every command
    that walks the robot drives one (push and eval through ``run_trial``, training, the
    Gym environment, calibration walks, ``polaris walk``); ``close`` releases the
    backend."""

    robot: Any
    backend: Any
    gait: Any
    judge: Any
    loop: Any
    t_push: float
    push: Push | None  # None: a walk with no push scheduled
    pendulum: bool
    world: dict[str, float]

    def close(self) -> None:
        self.backend.close()


def arm_time(robot: Any, spec: TrialSpec) -> float:
    """The earliest the spec's protocol pushes (:func:`push_time` at phase 0): from then
    on a detector event is taken for the push (:class:`_Reactor`)."""
    return push_time(robot, replace(spec, push_phase=0.0))


def push_time(robot: Any, spec: TrialSpec) -> float:
    """When the spec's push starts: after two steps, or at ``push_phase`` of the next
    two-step cycle; option ``push_after_cycles`` (default 1) walks that many two-step
    cycles first (diagnostics: the walk's start-up wobble lasts about 5 s)."""
    phase = 0.0 if spec.push_phase is None else float(spec.push_phase) % 1.0
    cycles = float(spec.opts.push_after_cycles)
    return 2 * robot.walk.step_pace * (cycles + phase)


def build_rig(spec: TrialSpec, robot: Any, hooks: Sequence[Any], gui: bool = False,
              on_tick: Any = None, calibration: Any = None, *, push: bool = True,
              t_push: float | None = None, walk: Any = None) -> TrialRig:
    """Backend (randomised world if asked), reset, engine, the push scheduled at
    :func:`push_time` (force model or pendulum body), judge and loop with ``hooks``.

    ``push=False``: a walk with nothing scheduled, on any backend (the real robot too;
    calibration walks, ``polaris walk``); ``t_push``: the push at this time instead;
    ``walk``: the engine's default :class:`~polaris_cli.robot.WalkParams` instead of
    robot.toml's."""

    surface = load_surface(spec.surface)
    opts = spec.opts
    if push and not issubclass(backend_class(spec.backend), Pushable):
        raise ParameterError(f"backend '{spec.backend}' cannot push the robot: push trials "
                             "need a simulator (--backend pybullet or fake)")
    world: dict[str, float] = {}
    extra: dict[str, Any] = {}
    if opts.world == "random":
        surface, extra, world = draw_world(surface, spec.seed, backend_class(spec.backend))
    be = make_backend(spec.backend, opts, gui, robot, **extra)
    try:
        # the engine and the estimator (Pinocchio models: 0.1-0.2 s) are built before the
        # reset: on a real robot the clock runs from the reset, and a stall after it put
        # that much standing IMU data in the walk's first tick, so the walk template's
        # clock started 0.11-0.18 s early by how long the host took (measured on
        # serve-sim; the template recorded in calibration had another offset)
        gait = SingleStepEngine.for_backend(robot, be, default=walk, mode=opts.gait,
                                            first_foot=opts.first_foot,
                                            sag_p_gain=opts.sag_p_gain)
        estimator = StateEstimator(robot, calibration)
        be.reset(robot, surface, spec.seed)
        when = push_time(robot, spec) if t_push is None else float(t_push)
        the_push = make_push(spec, when, robot) if push else None
        pendulum = push and opts.push_model == "pendulum"
        if the_push is not None and pendulum:
            if spec.distance_m is None or not isinstance(be, PendulumPushable):
                raise ParameterError("--push-model pendulum needs a release distance (--dist) "
                                     "and the pybullet backend")
            be.apply_pendulum(the_push, release_distance(spec))
        elif the_push is not None:
            be.apply_push(the_push)
        judge = WalkJudge(robot.fall_tilt)
        latency = float(opts.latency_ms) / 1000.0
        loop = ControlLoop(be, robot, gait, hooks=list(hooks), judges=[judge], on_tick=on_tick,
                           estimator=estimator, imu_latency=latency)
    except BaseException:
        be.close()
        raise
    return TrialRig(robot, be, gait, judge, loop, when, the_push, pendulum, world)


def run_trial(spec: TrialSpec, gui: bool = False, video: Path | None = None,
              window: float = WINDOW, forced_plan: StepPlan | None = None,
              forced_delay: float = 0.05, strategy: Strategy | None = None) -> TrialResult:
    """Run one push trial and judge it from sim truth.

    ``forced_plan`` (optional, for training only; default None changes nothing): the
    detector and ``strategy.react`` are bypassed and this plan is handed to the gait
    ``forced_delay`` s after the push starts (0.05 s is the accel detector's latency on
    the fake backend); it starts at the next step boundary as a reacted plan would.
    ``polaris train`` uses it so that what is learned does not depend on a detector
    being calibrated; evaluation never passes it.

    ``strategy`` (optional): this instance plays instead of a fresh one of
    ``spec.strategy`` (training's residual learner sets its action on it first).
    """

    robot = load_robot(spec.robot)
    opts = spec.opts
    if strategy is None:
        strategy = make_strategy(spec.strategy, spec.policy)
    strategy.set_surface(load_surface(spec.surface).name)
    strategy.reset(robot, spec.seed)
    # explicit file, else what calibrate-imu wrote (for this surface first), else the
    # robot's shipped one(s)
    cal, cal_path = resolve_calibration(robot, opts.calibration, backend=spec.backend,
                                        surface=load_surface(spec.surface).name)
    detector = make_detector(opts.detector, cal, trigger=opts.trigger_for(strategy))
    t_push = push_time(robot, spec)
    reactor = _Reactor(detector, strategy, t_push, forced=forced_plan,
                       forced_at=t_push + forced_delay, armed_at=arm_time(robot, spec))
    rec = None
    if video is not None:
        from polaris_cli.video import VideoRecorder

        rec = VideoRecorder(video)
    rig = build_rig(spec, robot, [reactor], gui,
                    on_tick=(lambda _o: rec.capture(rig.backend)) if rec else None,
                    calibration=cal)
    gait, judge, push, pendulum = rig.gait, rig.judge, rig.push, rig.pendulum
    assert push is not None
    try:
        steps_at_plan: int | None = None
        n = round((t_push + window) / rig.backend.dt)
        for _ in range(n):
            rig.loop.tick()
            if reactor.plan is not None and steps_at_plan is None:
                steps_at_plan = gait.steps_taken
            if judge.fell:
                break
        written = rec.close() if rec is not None else None
        delivered = rig.backend.pendulum_impulse if pendulum else None
    finally:
        rig.close()
    fell_at = None if judge.fell_at is None else judge.fell_at - t_push
    survived = not judge.fell
    # acted: a plan came and the engine started at least one of its steps
    acted = reactor.plan is not None and steps_at_plan is not None and (
        gait.steps_taken > steps_at_plan or gait.step is not None)
    success = judge_success(survived, acted, reacts=strategy.uses_imu or forced_plan is not None)
    if pendulum:
        from polaris_cli.push import robot_pendulum

        pend = robot_pendulum(robot)  # the thesis's on Polaris: "2 kg, 1.4 m rope"
        timeline = [(t_push, f"pendulum ({pend.mass:.3g} kg, {pend.rope:g} m rope) released "
                             f"{release_distance(spec):.3f} m away hits the {spec.direction} "
                             f"({push.angle_deg:.0f}°)")]
    else:
        timeline = [(t_push, f"push {push.force:.1f} N for {push.duration:.2f} s on the "
                             f"{spec.direction} ({push.angle_deg:.0f}°)")]
    timeline += reactor.timeline
    if reactor.replans and reactor.last_plan is not None:
        timeline.append((reactor.plan_t or t_push, f"re-planned {reactor.replans} ticks; last: "
                                                    f"{reactor.last_plan.note or 'steps'}"))
    timeline.append((judge.fell_at, "fell") if judge.fell else
                    (t_push + window, "survived"))
    if pendulum:
        timeline.append((t_push, f"pendulum body delivered {delivered or 0.0:.2f} N·s "
                                 f"(force model {push.impulse:.2f} N·s)"))
    if written:
        timeline.append((t_push + window, f"video {written}"))
    ev = reactor.first
    plan = reactor.plan
    return TrialResult(
        spec=spec, success=success, survived=survived, acted=acted, fell_at=fell_at,
        detected=ev.state.name if ev else None,
        detect_latency=(reactor.first_seen - t_push) if reactor.first_seen is not None else None,
        impulse_ns=push.impulse, force_n=push.force, angle_deg=push.angle_deg,
        model_label=model_label(rig.backend, spec.backend),
        plan=_plan_record(reactor.last_plan or plan) if plan else (),
        timeline=tuple(sorted(timeline, key=lambda e: e[0])),
        world=tuple(sorted(rig.world.items())),
        delivered_impulse_ns=delivered,
        calibration=None if cal_path is None else str(cal_path),
    )




def judge_success(survived: bool, acted: bool, reacts: bool) -> bool:
    """The thesis's success: did not fall and took its recovery action; a strategy that
    never reacts (base case 1, walking on) succeeds by not falling."""
    return survived and (acted or not reacts)


def _plan_record(plan: StepPlan) -> tuple[dict[str, float], ...]:
    """The plan's steps as dicts; a foothold / touchdown time rides on the first step."""
    steps = [{k: getattr(p, k) for k in p.names()} for p in plan.steps]
    if steps and plan.foothold is not None:
        steps[0]["foothold_x"], steps[0]["foothold_y"] = plan.foothold
    if steps and plan.swing_time is not None:
        steps[0]["swing_time"] = plan.swing_time
    return tuple(steps)


def default_policy(strategy: str, robot: str) -> str | None:
    """The last policy ``polaris train`` (or ``polaris tune-cmp``) wrote for this strategy
    and robot, if any."""

    path = policy_path(load_robot(robot).name, strategy)
    for p in (path, path.with_suffix(".toml")):  # .toml: what `polaris tune-cmp` writes
        if p.exists():
            return str(p)
    return None
