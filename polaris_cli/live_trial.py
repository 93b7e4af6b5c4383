"""A push trial on a real robot (the serial backend): walk, wait for a person's push,
detect, react, judge from the robot's own IMU.

The simulated trial (trial.py) schedules the push and judges from sim truth; here
nobody knows when the pendulum is let go, and there is no truth.  So:

1. the robot walks in place its ``[walk]`` parameters for two steps (the detector
   is not armed yet: the walk's start-up is not a push);
2. the operator is told which side to push and from where (``say``), and the loop
   waits up to ``timeout_s`` for the detector's first event;
3. the strategy reacts exactly as in simulation (the same :class:`_Reactor` hook);
4. for ``window`` seconds after the detection the state estimate's torso tilt is
   watched: past the robot's ``[fall] tilt_deg`` the trial is a fall and torque is
   switched off at once, before the robot lands on its servos;
5. optionally the operator's answer (``ask``) overrides the IMU's verdict, and both
   are recorded.

The result is the same :class:`~polaris_cli.experiment.TrialResult` as in simulation;
its push figures (impulse, force, side) are the nominal ones asked for, and its
detection latency is unknown (None): the push start is not observed.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace
from typing import Any

from polaris_cli.backends.serial.connect import serial_backend
from polaris_cli.calibration_files import resolve_calibration
from polaris_cli.control import ControlLoop
from polaris_cli.detectors import make_detector
from polaris_cli.errors import DeviceError, ParameterError, SafetyStop
from polaris_cli.experiment import TrialResult, TrialSpec
from polaris_cli.output import Operator
from polaris_cli.robot import load_robot
from polaris_cli.surfaces import load_surface
from polaris_cli.trial import (
    WINDOW,
    TrialRig,
    _plan_record,
    _Reactor,
    build_rig,
    judge_success,
    make_push,
    make_strategy,
    push_time,
)
from polaris_cli.types import ImuSample, Observation, StepPlan


@dataclass
class _TiltWatch:
    """A tick hook that judges a fall from the estimated torso tilt (no truth)."""

    fall_tilt: float
    fell_at: float | None = None
    max_tilt: float = 0.0

    def __call__(self, obs: Observation, burst: tuple[ImuSample, ...]) -> StepPlan | None:
        est = obs.estimate
        if est is not None:
            tilt = math.acos(max(-1.0, min(1.0, float(est.R[2, 2]))))
            self.max_tilt = max(self.max_tilt, tilt)
            if self.fell_at is None and tilt > self.fall_tilt:
                self.fell_at = obs.t
        return None


@dataclass
class _Armed:
    """Runs the reactor only once armed (the walk's start-up is not a push).

    Before that the detectors and the strategy still read every sample, unanswered:
    the walk template's clock starts with the walk (as in simulation, where the
    detector sees the walk from its first tick), not at the moment of arming."""

    reactor: _Reactor
    witness: Any  # a detector that times the push when the strategy reads no IMU
    armed: bool = False
    seen_at: float | None = None
    seen: Any = None

    def arm(self) -> None:
        """From now on a detection is the push: whatever the detectors saw in the
        start-up must not hold them through it (:meth:`PushDetector.rearm`)."""
        self.reactor.detector.rearm()
        self.witness.rearm()
        self.armed = True

    def __call__(self, obs: Observation, burst: tuple[ImuSample, ...]) -> StepPlan | None:
        if not self.armed:
            if self.reactor.strategy.uses_imu:
                self.reactor.strategy.observe(obs, burst)
            for s in burst:
                self.reactor.detector.update(s)
                self.witness.update(s)
            return None
        if self.reactor.strategy.uses_imu:
            plan = self.reactor(obs, burst)
            if self.seen is None and self.reactor.first is not None:
                self.seen, self.seen_at = self.reactor.first, obs.t
            return plan
        for s in burst:
            ev = self.witness.update(s)
            if ev is not None and self.seen is None:
                self.seen, self.seen_at = ev, obs.t
                self.reactor.timeline.append((obs.t, f"detected {ev.state.name} "
                                                     f"({ev.magnitude:.2f}, "
                                                     f"{ev.angle_deg:.0f}°)"))
        return None


def run_live_trial(spec: TrialSpec, serial: dict[str, Any], timeout_s: float = 30.0,
                   window: float = WINDOW, operator: Operator | None = None,
                   ask: bool = False) -> TrialResult:
    """One push trial on the robot on ``serial``; see the module docstring.

    ``operator``: told to stand the robot up and where to push; with ``ask`` asked
    whether it fell (the answer wins over the IMU's verdict, both are recorded).  No
    push within ``timeout_s`` is a DeviceError (exit 2)."""
    if not (math.isfinite(timeout_s) and timeout_s > 0):
        raise ParameterError(f"--timeout {timeout_s}: must be > 0 s")
    operator = operator or Operator(yes=True)
    robot = load_robot(spec.robot)
    serial_backend(robot, serial, need_imu=True)  # a missing IMU is refused before anything opens
    spec_on = replace(spec, options=(*[kv for kv in spec.options if kv[0] != "serial"],
                                     ("serial", dict(serial))))
    opts = spec.opts
    surface = load_surface(spec.surface).name
    strategy = make_strategy(spec.strategy, spec.policy)
    strategy.set_surface(surface)
    strategy.reset(robot, spec.seed)
    cal, cal_path = resolve_calibration(robot, opts.calibration, backend="serial",
                                        surface=surface)
    detector = make_detector(opts.detector, cal, trigger=opts.trigger_for(strategy))
    reactor = _Reactor(detector, strategy, math.nan)
    armed = _Armed(reactor, make_detector(opts.detector, cal))
    watch = _TiltWatch(robot.fall_tilt)
    timeline: list[tuple[float, str]] = []
    stopped: str | None = None
    t_detect: float | None = None
    end = 0.0
    steps_at_plan: int | None = None
    gait = None
    loop: ControlLoop | None = None
    rig: TrialRig | None = None
    stopped_at = 0.0
    try:
        operator.wait("stand the robot up on its feet and hold it; press Enter to switch "
                      "its servos on")
        rig = build_rig(spec_on, robot, [armed, watch], calibration=cal, push=False)
        be, gait, loop = rig.backend, rig.gait, rig.loop
        loop.run(push_time(robot, spec))
        armed.arm()
        nominal = make_push(spec, 0.0)
        where = (f"released at {100 * spec.distance_m:.0f} cm" if spec.distance_m is not None
                 else f"{nominal.impulse:.2f} N·s")
        t_armed = loop.obs.t if loop.obs is not None else 0.0
        timeline.append((t_armed, f"waiting for a push on the {spec.direction} ({where})"))
        operator.say(f"push the robot on its {spec.direction}, {where} (waiting "
                     f"{timeout_s:.0f} s)")
        deadline = time.monotonic() + timeout_s
        while armed.seen is None:
            loop.tick()
            if watch.fell_at is not None:
                break
            if time.monotonic() > deadline:
                raise DeviceError(f"no push detected in {timeout_s:.0f} s; push harder, or "
                                  "give more --timeout (is the IMU calibrated on this robot? "
                                  "`polaris calibrate-imu --backend serial`)")
        t_detect = armed.seen_at
        end = (t_detect if t_detect is not None else 0.0) + window
        while watch.fell_at is None and loop.obs is not None and loop.obs.t < end:
            loop.tick()
            if reactor.plan is not None and steps_at_plan is None:
                steps_at_plan = gait.steps_taken
        if watch.fell_at is not None:
            be.torque_off()  # before the robot lands on its servos
    except SafetyStop as exc:
        stopped = str(exc)
        stopped_at = loop.obs.t if loop is not None and loop.obs is not None else 0.0
    finally:
        if rig is not None:
            rig.close()
    imu_fell = watch.fell_at is not None or stopped is not None
    fell = imu_fell
    if ask:
        answer = operator.confirm("did the robot fall? [y/n]")
        if answer is not None and answer != imu_fell:
            timeline.append((end,
                             f"operator: {'fell' if answer else 'did not fall'} (the IMU said "
                             f"{'fell' if imu_fell else 'stood'})"))
            fell = answer
    acted = reactor.plan is not None and steps_at_plan is not None and gait is not None and (
        gait.steps_taken > steps_at_plan or gait.step is not None)
    success = judge_success(not fell, acted, reacts=strategy.uses_imu)
    timeline += reactor.timeline
    if stopped is not None:
        timeline.append((stopped_at, f"safety stop: {stopped}"))
    if watch.fell_at is not None:
        timeline.append((watch.fell_at, f"fell (IMU tilt past {math.degrees(robot.fall_tilt):.0f}°)"
                                        "; torque off"))
    elif t_detect is not None:
        timeline.append((t_detect + window, f"survived (max tilt "
                                            f"{math.degrees(watch.max_tilt):.1f}°)"))
    nominal = make_push(spec, t_detect or 0.0)
    ev, plan = armed.seen, reactor.last_plan or reactor.plan
    return TrialResult(
        spec=spec, success=success, survived=not fell, acted=acted,
        fell_at=None if watch.fell_at is None or t_detect is None
        else watch.fell_at - t_detect,
        detected=ev.state.name if ev else None, detect_latency=None,
        impulse_ns=nominal.impulse, force_n=nominal.force, angle_deg=nominal.angle_deg,
        model_label=("serial" if rig is None else
                     f"serial (Dynamixel protocol {rig.backend.protocol:g}, "
                     f"{rig.backend.baud} bit/s)"),
        plan=_plan_record(plan) if plan else (),
        timeline=tuple(sorted(timeline, key=lambda e: e[0])),
        calibration=None if cal_path is None else str(cal_path))
