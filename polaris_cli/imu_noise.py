"""IMU noise models for the simulators: what a real IMU adds to the true reading.

Each model is read from its data file (``polaris_cli/data/imus/*.toml``, resolved by name
through the registry's ``imu`` kind, :mod:`polaris_cli.imu_models`): white noise, a
per-unit bias drawn from the datasheet's range (one unit per robot, :data:`IMU_UNITS`),
and the full scale where readings saturate.  The physics and fake backends corrupt their
true specific force and rate with :func:`corrupt`; ``eval --imu-unit`` checks its value
with :func:`check_imu_unit`.
"""

from __future__ import annotations

import math
import zlib
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, replace
from functools import lru_cache
from pathlib import Path

import numpy as np

from polaris_cli import imu_models
from polaris_cli.errors import ParameterError, UnknownNameError
from polaris_cli.types import (
    ImuSample,
)


def _vec3(value: float | Sequence[float] | np.ndarray, name: str) -> tuple[float, float, float]:
    a = np.broadcast_to(np.asarray(value, dtype=float), (3,))
    if not np.all(np.isfinite(a)):
        raise ParameterError(f"{name} must be finite, got {a.tolist()}")
    return (float(a[0]), float(a[1]), float(a[2]))


@dataclass(frozen=True)
class ImuNoiseModel:
    """Per-axis bias and white noise of one IMU, per sample, SI units.

    ``*_noise`` is the standard deviation of one sample at ``sample_rate``;
    ``*_bias_range`` is the datasheet spread of the zero offset from unit to unit
    (:meth:`draw_unit` picks one unit's bias within it).  White noise only: no bias
    drift, scale or cross-axis error, no quantisation; enough for detectors and
    calibration tests, not for navigation.
    """

    name: str
    sample_rate: float  # Hz
    acc_noise: tuple[float, float, float]  # m/s^2, 1σ per sample
    gyro_noise: tuple[float, float, float]  # rad/s, 1σ per sample
    acc_bias: tuple[float, float, float] = (0.0, 0.0, 0.0)  # m/s^2
    gyro_bias: tuple[float, float, float] = (0.0, 0.0, 0.0)  # rad/s
    acc_bias_range: tuple[float, float, float] = (0.0, 0.0, 0.0)  # ±m/s^2
    gyro_bias_range: tuple[float, float, float] = (0.0, 0.0, 0.0)  # ±rad/s
    source: str = ""

    def __post_init__(self) -> None:
        if not (math.isfinite(self.sample_rate) and self.sample_rate > 0):
            raise ParameterError(f"IMU sample_rate = {self.sample_rate} Hz; it must be > 0")
        for name in ("acc_noise", "gyro_noise", "acc_bias_range", "gyro_bias_range"):
            v = _vec3(getattr(self, name), name)
            if min(v) < 0:
                raise ParameterError(f"IMU {name} = {list(v)}; every axis must be >= 0")
            object.__setattr__(self, name, v)
        for name in ("acc_bias", "gyro_bias"):
            object.__setattr__(self, name, _vec3(getattr(self, name), name))

    @property
    def dt(self) -> float:
        return 1.0 / self.sample_rate

    def with_bias(
        self, acc_bias: Sequence[float] | np.ndarray, gyro_bias: Sequence[float] | np.ndarray
    ) -> ImuNoiseModel:
        """The same sensor with a given zero offset (m/s², rad/s)."""
        return replace(
            self, acc_bias=_vec3(acc_bias, "acc_bias"), gyro_bias=_vec3(gyro_bias, "gyro_bias")
        )

    def at_rate(self, sample_rate: float) -> ImuNoiseModel:
        """The same sensor read at another rate: σ scales with sqrt(rate) (fixed density).

        Right for white noise whose bandwidth follows the sample rate; a sensor with a
        fixed analogue low-pass keeps its σ instead.
        """
        if not (math.isfinite(sample_rate) and sample_rate > 0):
            raise ParameterError(f"IMU sample_rate = {sample_rate} Hz; it must be > 0")
        s = math.sqrt(float(sample_rate) / self.sample_rate)
        return replace(
            self,
            sample_rate=float(sample_rate),
            acc_noise=tuple(x * s for x in self.acc_noise),
            gyro_noise=tuple(x * s for x in self.gyro_noise),
        )

    def draw_unit(self, rng: np.random.Generator, unit: int | None = None) -> ImuNoiseModel:
        """One physical unit: biases uniform within the datasheet's ± ranges, drawn from
        ``rng``, or, given ``unit`` (:func:`unit_seed`), the biases of that one unit
        (``rng`` still advances the same, so the noise a trial draws next is the same
        whichever unit it carries)."""
        draw = rng.uniform(-1.0, 1.0, 6)
        if unit is not None:
            draw = np.random.default_rng([unit, 0x1A0]).uniform(-1.0, 1.0, 6)
        acc = draw[:3] * np.array(self.acc_bias_range)
        gyro = draw[3:] * np.array(self.gyro_bias_range)
        return self.with_bias(acc, gyro)

    def corrupt(
        self, acc_true: np.ndarray, gyro_true: np.ndarray, rng: np.random.Generator
    ) -> tuple[np.ndarray, np.ndarray]:
        """Measured (acc, gyro) for true values of shape (..., 3): bias + white noise."""
        acc_true = np.asarray(acc_true, dtype=float)
        gyro_true = np.asarray(gyro_true, dtype=float)
        acc = (
            acc_true
            + np.array(self.acc_bias)
            + rng.standard_normal(acc_true.shape) * np.array(self.acc_noise)
        )
        gyro = gyro_true + np.array(self.gyro_bias)
        gyro = gyro + rng.standard_normal(gyro_true.shape) * np.array(self.gyro_noise)
        return acc, gyro

    def samples(
        self,
        acc_true: np.ndarray,
        gyro_true: np.ndarray,
        rng: np.random.Generator,
        t0: float = 0.0,
    ) -> list[ImuSample]:
        """A stream of :class:`ImuSample` at ``sample_rate`` from (n, 3) true arrays."""
        acc, gyro = self.corrupt(np.atleast_2d(acc_true), np.atleast_2d(gyro_true), rng)
        return [ImuSample(t0 + i * self.dt, acc[i], gyro[i]) for i in range(len(acc))]


def corrupt(
    model: ImuNoiseModel,
    acc_true: np.ndarray,
    gyro_true: np.ndarray,
    rng: np.random.Generator | int,
) -> tuple[np.ndarray, np.ndarray]:
    """Seeded corruption: ``rng`` may be a Generator or an integer seed."""
    gen = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
    return model.corrupt(acc_true, gyro_true, gen)


# The presets are data: one TOML file per IMU in polaris_cli/data/imus (noise per axis,
# bias ranges, sample rate, full scale, source), resolved by name through the plugin
# registry's ``imu`` kind (polaris_cli/imu_models.py reads the files; a team's plugin
# adds an IMU with ``registry.add_imu(name, path)``).  Shipped: the thesis's two IMUs
# (the constants below) and the Bosch BNO055.


@lru_cache(maxsize=64)
def _preset(path: str, mtime_ns: int) -> ImuNoiseModel:
    return ImuNoiseModel(**imu_models.read_imu_file(path).noise)


def read_noise_model(path: Path | str) -> ImuNoiseModel:
    """The noise model of IMU file ``path`` (cached until the file changes)."""
    f = imu_models.read_imu_file(path)
    return _preset(str(f.path), f.path.stat().st_mtime_ns)


#: PhidgetSpatial Precision 3/3/3 High Resolution (1044_0), the thesis's final IMU:
#: σ 280 µg and 0.095 °/s per sample at 1000 Hz (data/imus/phidget_spatial_precision.toml).
PHIDGET_SPATIAL_PRECISION = read_noise_model(imu_models.DATA / "phidget_spatial_precision.toml")

#: InvenSense MPU-6050 (the thesis's first IMU, on an Arduino Nano): 400 µg/√Hz and
#: 0.005 °/s/√Hz through the DLPF's 94 / 98 Hz, at 1000 Hz (data/imus/mpu6050.toml).
MPU6050 = read_noise_model(imu_models.DATA / "mpu6050.toml")


class _Presets(Mapping[str, ImuNoiseModel]):
    """IMU name -> noise model, for every registered IMU file."""

    def __getitem__(self, name: str) -> ImuNoiseModel:
        try:
            return noise_preset(name)
        except UnknownNameError:
            raise KeyError(name) from None

    def __iter__(self) -> Iterator[str]:
        return iter(imu_models.imu_names())

    def __len__(self) -> int:
        return len(imu_models.imu_files())


NOISE_PRESETS: Mapping[str, ImuNoiseModel] = _Presets()


def noise_preset(name: str) -> ImuNoiseModel:
    """A preset by name (robot.toml ``[imu] model``); an unknown name lists the IMUs."""
    f = imu_models.imu_file(name)
    return _preset(str(f.path), f.path.stat().st_mtime_ns)


#: which IMU unit a simulated trial carries: "robot", the robot's one unit (its biases
#: fixed by the robot and the IMU model, :func:`unit_seed`), so that ``calibrate-imu``
#: measures the unit the later trials read, as on a real robot; "trial", a unit drawn
#: from each trial's seed (until session 16 the only kind: every push met a unit other
#: than the calibrated one, up to twice the datasheet's offset off; a randomised world
#: still draws one per trial)
IMU_UNITS = ("robot", "trial")


def unit_seed(robot: str, model: str) -> int:
    """The seed of robot ``robot``'s one ``model`` unit: the same in every process."""
    return zlib.crc32(f"{robot}|{model}".encode())


def check_imu_unit(imu_unit: str) -> str:
    """``imu_unit`` if it is one of :data:`IMU_UNITS`, else a ParameterError naming them."""
    if imu_unit not in IMU_UNITS:
        raise ParameterError(f"imu_unit = {imu_unit!r}; give one of {', '.join(IMU_UNITS)}")
    return imu_unit


def trial_unit(imu_unit: str, robot: str, model: str) -> int | None:
    """The ``unit`` argument of :meth:`ImuNoiseModel.draw_unit` for a trial of robot
    ``robot`` (None: the trial's own draw)."""
    return unit_seed(robot, model) if imu_unit == "robot" else None
