"""Capture-point stepping: put the recovery step where the LIPM says the robot stops.

The instantaneous capture point ξ = x + ẋ/ω (Pratt et al. 2006), ω = √(g/z0), is
estimated from the robot's own sensors, never from simulator truth:

* x: the whole-body CoM relative to the feet, from the joint angles (Pinocchio FK).
* ẋ: the velocity the push gave the torso, from the IMU.  The accelerometer's
  horizontal specific force is high-passed (a slow low-pass, time constant
  ``tau_slow``, removes bias and the gravity leak of a tilted torso) and integrated
  with a leak (time constant ``tau_leak``) so the walking sway averages out while a
  push's velocity change survives for the few hundred ms that matter.

On a push event the first step lands the swing foot on ξ, predicted forward to the
moment the foot can land (the LIPM diverges as ξ(t) = p + (ξ₀ − p)·e^{ωt} about the
stance point p), clipped to the robot's Table 3.4 ranges; the second step brings the
other foot alongside.  The foot: for side pushes the one on the side the robot is
pushed toward, otherwise the thesis's right foot.  Timing: the shortest step_pace
the robot allows for the first step.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import ClassVar

import numpy as np

from polaris_cli.plugins import Registry, hookimpl
from polaris_cli.robot import RobotSpec
from polaris_cli.stepout import first_foot
from polaris_cli.strategy import Strategy
from polaris_cli.types import G, ImuSample, Observation, PushEvent, StepPlan, WalkParams


class CapturePoint(Strategy):
    """Step to the estimated capture point (IMU + kinematics)."""

    name: ClassVar[str] = "capture_point"
    description: ClassVar[str] = "steps onto the LIPM capture point estimated from IMU+FK"

    def __init__(self, tau_slow: float = 1.0, tau_leak: float = 0.6) -> None:
        self.tau_slow, self.tau_leak = tau_slow, tau_leak
        self.robot: RobotSpec | None = None

    def reset(self, robot: RobotSpec, seed: int = 0) -> None:
        from polaris_cli.kinematics import Kinematics

        self.robot = robot
        self.kin = Kinematics(robot)
        self.omega = math.sqrt(G / self.kin.home_com_height())
        self.slow = np.zeros(2)
        self.vel = np.zeros(2)
        self.t_last: float | None = None
        self.started = False

    def observe(self, obs: Observation, samples: Sequence[ImuSample]) -> None:
        for s in samples:
            a = np.asarray(s.acc[:2], dtype=float)
            if not self.started:
                self.slow, self.started, self.t_last = a.copy(), True, s.t
                continue
            dt = max(0.0, s.t - (self.t_last or s.t))
            self.t_last = s.t
            self.slow += (a - self.slow) * min(1.0, dt / self.tau_slow)
            self.vel += (a - self.slow) * dt - self.vel * min(1.0, dt / self.tau_leak)

    def capture_point(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(ξ, CoM, midpoint of the feet), horizontal, torso frame."""
        com = np.array(self.kin.fk_com_fast(q))[:2]
        left, right = (np.array(p)[:2] for p in self.kin.sole_positions_fast())
        return com + self.vel / self.omega, com, 0.5 * (left + right)

    def react(self, event: PushEvent, obs: Observation) -> StepPlan | None:
        robot = self.robot
        if robot is None or event.state.kind != "push":
            return None
        xi, com, mid = self.capture_point(np.asarray(obs.q))
        walk = robot.walk
        pace = robot.ranges["step_pace"][0]
        # the foot lands after the step in progress (on average half a step) and the
        # recovery step itself; the LIPM diverges about the stance point meanwhile
        wait = 0.5 * walk.step_pace + pace
        xi_land = com + (xi - com) * math.exp(self.omega * wait)
        lateral = event.state.direction is not None and event.state.direction.label in (
            "left", "right")
        foot = first_foot(event.state, "lateral" if lateral else "thesis")
        side = 1.0 if foot == "left" else -1.0
        target = xi_land - mid
        step1 = robot.clip_params(WalkParams(
            step_x=float(target[0]), step_y=float(target[1] - side * walk.y_offset),
            step_height=walk.step_height, x_offset=walk.x_offset, y_offset=walk.y_offset,
            z_offset=walk.z_offset, step_pace=pace, hip_pitch=walk.hip_pitch,
            ankle_pitch=walk.ankle_pitch))
        step2 = robot.clip_params(WalkParams(**{**{n: getattr(walk, n) for n in walk.names()},
                                                "step_pace": max(pace, walk.step_pace * 0.8)}))
        return StepPlan((step1, step2), foot,
                        note=f"capture point ({xi[0]:+.3f}, {xi[1]:+.3f}) m")


@hookimpl
def polaris_register(registry: Registry) -> None:
    registry.add_strategy(CapturePoint)
