"""Synthetic IMU signals the IMU tests share: a walking torso, a push, a stream of samples."""

from __future__ import annotations

import numpy as np

from polaris_cli.imu import (
    stationary_readings,
)
from polaris_cli.imu_noise import (
    PHIDGET_SPATIAL_PRECISION,
    ImuNoiseModel,
)
from polaris_cli.push import pendulum_force
from polaris_cli.types import (
    G,
    Strength,
    push_unit_vector,
)

ROBOT_MASS = 6.9
STRENGTHS_IDX = {s: i for i, s in enumerate(Strength)}

# --------------------------------------------------------------------------- helpers


def walking(duration: float, rng: np.random.Generator, rate: float = 1000.0, noise: float = 0.3):
    """True (acc, gyro) of a walking torso: sway at stride and step frequency + noise."""
    t = np.arange(int(duration * rate)) / rate
    acc = np.zeros((len(t), 3))
    acc[:, 0] = 0.1 * np.sin(2 * np.pi * 1.54 * t)  # fore-aft bob per step
    acc[:, 1] = 0.2 * np.sin(2 * np.pi * 0.77 * t + 0.3)  # lateral sway per stride
    acc[:, 2] = G
    acc += rng.normal(0.0, noise, acc.shape)
    gyro = np.zeros_like(acc)
    gyro[:, 0] = 0.08 * np.sin(2 * np.pi * 0.77 * t)
    gyro[:, 1] = 0.05 * np.sin(2 * np.pi * 1.54 * t)
    gyro += rng.normal(0.0, 0.01, gyro.shape)
    return t, acc, gyro


def add_push(t, acc, angle_deg, amplitude, t0=0.3, duration=0.1, rebound=0.5, ramp=0.005):
    """A trapezoidal push of ``amplitude`` m/s² along the side-hit direction, then a rebound."""
    u = push_unit_vector(angle_deg)[:2]
    up = np.clip((t - t0) / ramp, 0, 1) * np.clip((t0 + duration - t) / ramp, 0, 1)
    t1 = t0 + duration
    back = np.clip((t - t1) / ramp, 0, 1) * np.clip((t1 + duration - t) / ramp, 0, 1)
    prof = amplitude * (up - rebound * back)
    acc = acc.copy()
    acc[:, :2] += prof[:, None] * u
    return acc


def stream(acc, gyro, rng, model: ImuNoiseModel = PHIDGET_SPATIAL_PRECISION, rate=1000.0):
    m = ImuNoiseModel(**{**model.__dict__, "sample_rate": rate})
    return m.samples(acc, gyro, rng)


def push_trial(angle, strength: Strength, rng, gain=1.0, rate=1000.0, model=None):
    amp = gain * pendulum_force(strength.value) / ROBOT_MASS
    t, acc, gyro = walking(0.9, rng, rate)
    acc = add_push(t, acc, angle, amp)
    return stream(acc, gyro, rng, model or PHIDGET_SPATIAL_PRECISION, rate)



def _stationary_poses(model, orientations, n, rng, g=G):
    return stationary_readings(model, orientations, n, rng, gravity=g)


