"""The fake backend: deterministic, no physics engine, for tests and demos.

Joints move toward their targets no faster than each servo's no-load speed; the IMU
reads gravity in a level torso.  Every result it produces is labelled "fake".
"""

from __future__ import annotations

from typing import TYPE_CHECKING, ClassVar

import numpy as np

from polaris_cli.backends.base import Backend
from polaris_cli.errors import DeviceError
from polaris_cli.types import ImuSample, JointTargets, Observation, SimTruth, Surface

if TYPE_CHECKING:
    from polaris_cli.robot import RobotSpec

G = 9.81


class FakeBackend(Backend):
    """Joints that echo their targets at the servo speed limit."""

    name: ClassVar[str] = "fake"
    description: ClassVar[str] = "deterministic, no physics engine; for tests and demos"

    def __init__(self, dt: float | None = None) -> None:
        self._dt_override = dt
        self.robot: RobotSpec | None = None

    def reset(self, robot: RobotSpec, surface: Surface, seed: int) -> Observation:
        self.robot, self.surface, self.seed = robot, surface, seed
        self.dt = self._dt_override or 1.0 / robot.control_hz
        self.t = 0.0
        self.q = robot.home_q.copy()
        self.dq = np.zeros_like(self.q)
        self.goal = self.q.copy()
        self.vmax = np.array([robot.servo_models[j.servo_model].no_load_speed
                              for j in robot.joints])
        return self.read()

    def _require(self) -> RobotSpec:
        if self.robot is None:
            raise DeviceError("fake backend used before reset(); call reset(robot, surface, seed)")
        return self.robot

    def read(self) -> Observation:
        robot = self._require()
        h = robot.walk.z_offset + (robot.ik.ankle_height if robot.ik else 0.0)
        truth = SimTruth(
            base_pos=np.array([0.0, 0.0, h]), base_quat=np.array([0.0, 0.0, 0.0, 1.0]),
            base_lin_vel=np.zeros(3), base_ang_vel=np.zeros(3),
            com=np.array([0.0, 0.0, h]), com_vel=np.zeros(3), foot_contacts=(True, True),
        )
        imu = ImuSample(self.t, np.array([0.0, 0.0, G]), np.zeros(3))
        return Observation(self.t, self.q.copy(), self.dq.copy(), imu, truth)

    def write(self, targets: JointTargets) -> None:
        self.goal = self._require().clamp(np.asarray(targets.q, dtype=float))

    def step(self) -> None:
        self._require()
        move = np.clip(self.goal - self.q, -self.vmax * self.dt, self.vmax * self.dt)
        self.q = self.q + move
        self.dq = move / self.dt
        self.t += self.dt
