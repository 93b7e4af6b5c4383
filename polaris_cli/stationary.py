"""The stationary IMU calibration (thesis §3.2.1.5): the robot held still in each of
:data:`~polaris_cli.imu.HOLDING_POSES_DEG` (level, on its front, on its side), its IMU
read there, and :func:`~polaris_cli.imu.calibrate_stationary` fitting per-axis bias,
noise σ and |g| (2800+ readings; gravity must read 9.8 m/s²).

Who holds the robot depends on the backend, chosen once by :func:`make_hold_source`:

- a simulator that can hold its body still (:class:`~polaris_cli.backends.base.HoldsStill`,
  pybullet: the torso made static, so its physics IMU reads exactly ``Rᵀ g`` plus the
  unit's bias and noise): :class:`BackendHold`;
- a simulator whose IMU is a noise model and has no hold (fake, MuJoCo): the unit drawn
  from the seed applied to gravity at the pose, :class:`ModelHold`;
- the real robot: :class:`PromptedHold` asks the user to hold it and waits.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from polaris_cli.backends.base import HoldsStill
from polaris_cli.errors import DeviceError, ParameterError
from polaris_cli.imu import (
    HOLDING_POSES_DEG,
    ImuCalibration,
    calibrate_stationary,
    gravity_direction,
    holding_orientations,
)
from polaris_cli.robot import RobotSpec
from polaris_cli.types import G, ImuSample


class HoldSource(Protocol):
    """Something that holds the IMU still at an orientation and reads it."""

    def hold(self, name: str, roll: float, pitch: float, n: int) -> list[ImuSample]:
        """``n`` readings with the robot held still at (roll, pitch) rad."""
        ...

    def close(self) -> None: ...


class BackendHold:
    """A simulator that holds its own body still (``hold_still``; pybullet).

    The backend is reset first (with ``seed``; the unit is the robot's own unless the
    backend's ``imu_unit`` is "trial", when ``seed`` draws it); a held
    backend must be reset again before it walks (the next reset rebuilds its world)."""

    def __init__(self, backend: HoldsStill, robot: RobotSpec, surface: Any,
                 seed: int) -> None:
        self.be = backend
        self.be.reset(robot, surface, seed)

    def hold(self, name: str, roll: float, pitch: float, n: int) -> list[ImuSample]:
        return self.be.hold_still(roll, pitch, n)

    def true_bias(self) -> tuple[np.ndarray, np.ndarray]:
        return self.be.imu_bias

    def close(self) -> None:
        self.be.close()


class ModelHold:
    """A simulator's IMU unit (its drawn bias and noise, ``backend.noise``) read at each
    pose, for backends with no body to hold still (fake, MuJoCo): the user holding the
    robot, in a model.  The unit is the robot's own (``seed`` draws it where the
    backend's ``imu_unit`` is "trial")."""

    def __init__(self, backend: Any, robot: RobotSpec, surface: Any, seed: int,
                 gravity: float = G) -> None:
        self.be = backend
        self.be.reset(robot, surface, seed)
        if not hasattr(backend, "noise"):
            name = getattr(backend, "name", type(backend).__name__)
            backend.close()
            raise ParameterError(
                f"backend '{name}' cannot hold the robot for the stationary calibration "
                "(no body hold, no IMU noise model); use --backend pybullet or fake")
        self.noise = backend.noise  # None = ideal
        self.rate = float(getattr(backend, "imu_rate", 1.0 / backend.dt))
        self.rng = np.random.default_rng([seed, 0x57A7])
        self.gravity = gravity
        self.t = 0.0

    def hold(self, name: str, roll: float, pitch: float, n: int) -> list[ImuSample]:
        acc = np.tile(self.gravity * gravity_direction(roll, pitch), (n, 1))
        gyro = np.zeros((n, 3))
        dt = 1.0 / self.rate
        if self.noise is None:
            out = [ImuSample(self.t + i * dt, acc[i], gyro[i]) for i in range(n)]
        else:
            out = self.noise.samples(acc, gyro, self.rng, t0=self.t)
        self.t += (n + 1) * dt
        return out

    def true_bias(self) -> tuple[np.ndarray, np.ndarray]:
        if self.noise is None:
            return np.zeros(3), np.zeros(3)
        return np.array(self.noise.acc_bias), np.array(self.noise.gyro_bias)

    def close(self) -> None:
        self.be.close()


class PromptedHold:
    """Hardware: print where to hold the robot, wait for Enter, then read ``n`` samples.

    ``read(n)`` is the IMU's reader (the serial backend's, once it lands); ``ask`` and
    ``say`` default to the console."""

    def __init__(self, read: Callable[[int], list[ImuSample]],
                 ask: Callable[[str], str] | None = None,
                 say: Callable[[str], None] | None = None,
                 close: Callable[[], None] | None = None) -> None:
        self.read = read
        self.ask = ask or input
        self.say = say or (lambda s: None)
        self._close = close

    def hold(self, name: str, roll: float, pitch: float, n: int) -> list[ImuSample]:
        how = {"level": "upright and level", "forward": "lying on its front (face down)",
               "side": "lying on its left side"}.get(name, name)
        self.ask(f"Hold the robot still, {how} (roll {math.degrees(roll):.0f} deg, pitch "
                 f"{math.degrees(pitch):.0f} deg), then press Enter: ")
        self.say(f"reading {n} samples ...")
        return self.read(n)

    def close(self) -> None:
        if self._close is not None:
            self._close()


def imu_reader_samples(reader: Any) -> Callable[[int], list[ImuSample]]:
    """``read(n)`` for :class:`PromptedHold`: the next ``n`` samples of an IMU reader
    (opened on first use; the reader's own clock)."""
    opened = [False]

    def read(n: int) -> list[ImuSample]:
        if not opened[0]:
            reader.open()
            reader.wait_first(2.0)
            opened[0] = True
        reader.drain()  # what came while the robot was being moved is not still
        out: list[ImuSample] = []
        deadline = time.monotonic() + 5.0 + 0.01 * n
        while len(out) < n:
            if time.monotonic() > deadline:
                raise DeviceError(f"{reader.name}: only {len(out)} of {n} samples in time; "
                                  "check the IMU cable")
            time.sleep(0.01)
            out.extend(s for s, _ in reader.drain())
        return out[:n]

    return read


def make_hold_source(backend_name: str, backend: Any, robot: RobotSpec, surface: Any,
                     seed: int, operator: Any = None) -> HoldSource:
    """The hold for ``backend`` (see the module docstring); ``operator`` prompts at a
    real robot."""
    if backend_name == "serial":
        if backend.imu is None:
            raise ParameterError("calibrate-imu on the serial backend needs the IMU: --imu "
                                 "mpu6050 --imu-port PORT (or --imu phidget)")
        op = operator
        return PromptedHold(imu_reader_samples(backend.imu),
                            ask=op.wait if op is not None else input,
                            say=op.say if op is not None else None, close=backend.imu.close)
    if isinstance(backend, HoldsStill):
        return BackendHold(backend, robot, surface, seed)
    return ModelHold(backend, robot, surface, seed)


@dataclass
class StationaryResult:
    calibration: ImuCalibration
    true_acc_bias: np.ndarray | None = None
    true_gyro_bias: np.ndarray | None = None

    def to_dict(self) -> dict[str, Any]:
        c = self.calibration
        d: dict[str, Any] = {
            "acc_bias": c.acc_bias.tolist(), "acc_bias_stderr": c.acc_bias_stderr.tolist(),
            "gyro_bias": c.gyro_bias.tolist(), "acc_noise": c.acc_noise.tolist(),
            "gyro_noise": c.gyro_noise.tolist(), "gravity": c.gravity,
            "gravity_stderr": c.gravity_stderr, "n_samples": c.n_samples,
            "n_poses": c.n_poses, "sample_rate": c.sample_rate,
            "poses_deg": {k: list(v) for k, v in HOLDING_POSES_DEG.items()},
        }
        if self.true_acc_bias is not None:
            err = c.acc_bias - self.true_acc_bias
            n_pose = max(1, c.n_samples // max(c.n_poses, 1))
            tol = 3.0 * c.acc_noise / math.sqrt(n_pose)
            d["simulated_acc_bias"] = self.true_acc_bias.tolist()
            d["acc_bias_error"] = err.tolist()
            d["acc_bias_tolerance_3sigma_rootN"] = tol.tolist()
            d["acc_bias_within_tolerance"] = bool(np.all(np.abs(err) <= tol))
        if self.true_gyro_bias is not None:
            d["simulated_gyro_bias"] = self.true_gyro_bias.tolist()
            d["gyro_bias_error"] = (c.gyro_bias - self.true_gyro_bias).tolist()
        return d


def run_stationary(source: HoldSource, samples: int, device: str = "",
                   poses_deg: dict[str, tuple[float, float]] = HOLDING_POSES_DEG
                   ) -> StationaryResult:
    """``samples`` readings in all, split evenly over the holding poses; the fit."""
    if samples < 3 * len(poses_deg):
        raise ParameterError(f"--samples {samples}: need at least {3 * len(poses_deg)} "
                             f"({len(poses_deg)} poses, a few readings each)")
    per = math.ceil(samples / len(poses_deg))
    orients = holding_orientations(poses_deg)
    groups = [source.hold(name, r, p, per) for name, (r, p) in zip(poses_deg, orients,
                                                                   strict=True)]
    cal = calibrate_stationary(groups, orients, device=device)
    tb = getattr(source, "true_bias", None)
    acc_b, gyro_b = tb() if tb is not None else (None, None)
    return StationaryResult(cal, acc_b, gyro_b)
