"""What the physics backends share: the simulated IMU and the standing targets.

backends/pybullet.py and backends/mujoco.py read the same IMU model (specific force
from the finite difference of the IMU link's world velocity, bias and white noise of
one unit drawn from the seed, saturation at the sensor's full scale) and settle the
robot holding the same pose; the servo model they share is :class:`polaris_cli.servos.
ServoBank`.  The IMU model is described in backends/pybullet.py's docstring.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from polaris_cli.errors import ParameterError
from polaris_cli.types import G, ImuSample

if TYPE_CHECKING:
    from polaris_cli.robot import RobotSpec

#: IMU full-scale ranges (m/s², rad/s) the readings saturate at: PhidgetSpatial
#: Precision ±8 g, ±2000 °/s (SPEC.md, §3.2.1.5); MPU-6050 at its power-on default
#: ±2 g, ±250 °/s (PS-MPU-6000A-00; the thesis does not say how it was configured).
FULL_SCALE = {"phidget_spatial_precision": (8 * 9.80665, math.radians(2000)),
              "mpu6050": (2 * 9.80665, math.radians(250))}


def noise_model(name: str, rng: np.random.Generator) -> Any:
    """The IMU noise model ``name`` with one unit's bias drawn from ``rng``; None = ideal."""
    if name in ("ideal", "none"):
        return None
    from polaris_cli.imu import noise_preset

    return noise_preset(name).draw_unit(rng)


_STANDING: dict[tuple[str, str, float], np.ndarray] = {}


def standing(robot: RobotSpec, p_gain: float) -> np.ndarray:
    """gait.standing_targets for this robot and P gain, computed once per process."""
    key = (robot.name, str(robot.urdf_path), float(p_gain))
    if key not in _STANDING:
        from polaris_cli.gait import standing_targets

        _STANDING[key] = standing_targets(robot, p_gain) if robot.ik else robot.home_q.copy()
    return _STANDING[key]


@dataclass
class ImuUnit:
    """One episode's simulated IMU: its noise model (None = ideal), the physics steps
    between two samples (``every``) and the sample period ``dt``."""

    noise: Any
    every: int
    dt: float
    acc_sigma: np.ndarray | None = None
    gyro_sigma: np.ndarray | None = None
    acc_bias: np.ndarray | None = None
    gyro_bias: np.ndarray | None = None
    full_scale: tuple[float, float] | None = None

    @classmethod
    def ideal(cls, h: float) -> ImuUnit:
        """The IMU while the world settles: every sub-step, no noise, no random numbers."""
        return cls(None, 1, h)

    @classmethod
    def draw(cls, model: str, rng: np.random.Generator, rate: float | None,
             physics_hz: float, h: float) -> ImuUnit:
        """The unit ``model`` with its bias drawn from ``rng``, sampled at ``rate`` Hz
        (default: the model's rate, 1000 Hz for "ideal"), at most once per sub-step."""
        noise = noise_model(model, rng)
        rate = float(rate or (noise.sample_rate if noise else 1000.0))
        if rate <= 0 or not math.isfinite(rate):
            raise ParameterError(f"imu_rate = {rate} Hz; it must be > 0")
        every = max(1, round(physics_hz / rate))
        dt = every * h
        if noise is None:
            return cls(None, every, dt)
        # the finite difference averages over the sample period, so the bandwidth
        # follows the rate: σ scales with sqrt(rate) at the sensor's noise density
        noise = noise.at_rate(1.0 / dt)
        return cls(noise, every, dt, np.array(noise.acc_noise), np.array(noise.gyro_noise),
                   np.array(noise.acc_bias), np.array(noise.gyro_bias),
                   FULL_SCALE.get(noise.name))

    def readings(self, rng: np.random.Generator | None, R: np.ndarray, v: np.ndarray,
                 w: np.ndarray, v_prev: np.ndarray,
                 started: bool) -> tuple[np.ndarray, np.ndarray]:
        """(specific force, rate) in the IMU frame, (n, 3) each, from n raw states of
        the IMU link: ``R`` (n, 3, 3) link to world, world velocity ``v`` and angular
        velocity ``w``; ``v_prev`` the velocity one sample before the first.

        a_k = (v_k − v_{k−1}) / Δt_imu,  f_k = R_kᵀ (a_k − g),  ω_k = R_kᵀ ω_world,k
        """
        a = np.empty_like(v)
        if started:
            a[0] = v[0] - v_prev
            a[1:] = v[1:] - v[:-1]
            a *= 1.0 / self.dt
        else:
            a[:] = 0.0
        a[:, 2] += G
        acc = (a[:, None, :] @ R)[:, 0, :]  # Rᵀ a, row-wise
        gyro = (w[:, None, :] @ R)[:, 0, :]
        if self.noise is not None:
            assert rng is not None
            n = len(v)
            noise = rng.standard_normal((2, n, 3))
            acc += self.acc_bias + noise[0] * self.acc_sigma
            gyro += self.gyro_bias + noise[1] * self.gyro_sigma
            if self.full_scale is not None:  # the sensor saturates at its range
                np.clip(acc, -self.full_scale[0], self.full_scale[0], out=acc)
                np.clip(gyro, -self.full_scale[1], self.full_scale[1], out=gyro)
        return acc, gyro


def imu_batch(t: list[float], acc: np.ndarray, gyro: np.ndarray) -> tuple[ImuSample, ...]:
    """ImuSamples from the rows of :meth:`ImuUnit.readings`."""
    return tuple(ImuSample(ti, acc[i], gyro[i]) for i, ti in enumerate(t))
