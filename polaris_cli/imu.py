"""IMU sensing: noise models, stationary calibration, push detectors, threshold fitting.

The thesis (§3.2.1.5) calibrates its IMU from 2800+ stationary readings at three holding
angles and checks that gravity reads 9.8 m/s².  It then detects pushes two ways:

* §3.4.2, the first detector (CMP work): gyroscope rate in 50 °/s bins and the torso's
  linear velocity against 0.9 / 1.2 / 1.4 m/s (light / medium / strong), stable below
  0.2 m/s.  Its thresholds depend on the surface, which is why it was replaced:
  :class:`VelocityDetector`.
* §3.4.3.1, the final, surface-agnostic detector: the accelerometer alone, magnitude
  ``sqrt(ax² + ay²)`` (eq. 3.25) and direction from ``atan2`` (eq. 3.26), with strength
  and direction classes calibrated from 150 pushes per state: :class:`AccelDetector`.

What we changed, and why: walking in place, the pybullet Polaris's torso reads ±2 m/s²
of lateral weight shift and 3-4 m/s² jumps at every touchdown, as much as a 30 cm push
adds (about 2 m/s² for 0.1 s); the thesis's Gazebo walk peaked at 0.72 m/s².  With the
default onset the detector fired about 0.56 s before every push, on the first steps.
So a calibration may carry a :class:`WalkTemplate`, the walk's own mean reading from
its start, and both detectors subtract it (within ``template_shift_s`` of timing, so a
footfall a few ms early is not a push; the steady stride follows the walk, stride by
stride) before filtering and thresholding.  The filter settings (low-pass, window,
shift, adaptation) are stored with the thresholds in the calibration file
(``polaris calibrate-imu`` writes it; calibration.py holds the procedures).

Frames and conventions (types.py): IMU frame x forward, y left, z up; the accelerometer
reads specific force, +9.81 on z when level and still.  A hit on side θ (0 = back,
90 = right, 180 = front, 270 = left) pushes the torso along ``(cos θ, sin θ)``, so the
detected angle of a horizontal acceleration ``(ax, ay)`` is ``atan2(ay, ax)`` in degrees:
+x (pushed forward) is a hit on the back, 0°; +y (pushed left) a hit on the right, 90°.
(The thesis prints ``atan2(ax, ay)``: same idea, its own axis labels.)

Everything is SI inside (m/s², rad/s, s); thresholds that people read (tilt, the 50 °/s
bin, sector centres) are stored in degrees and say so in their names.  Calibrations are
JSON written atomically, never pickle.  The detectors use plain floats per sample: they
run at 1 kHz on a weak CPU.
"""

from __future__ import annotations

import copy
import json
import math
from abc import ABC, abstractmethod
from collections import deque
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field, replace
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from polaris_cli import imu_models
from polaris_cli.errors import ConfigError, ParameterError, UnknownNameError
from polaris_cli.output import write_atomic
from polaris_cli.push import pendulum_force, robot_mass, robot_pendulum
from polaris_cli.types import (
    FALL,
    G0,
    STABLE,
    Direction,
    ImuSample,
    PushEvent,
    State,
    Strength,
)

MICRO_G = 1e-6 * G0
DEG = math.pi / 180.0

# --------------------------------------------------------------------------- noise models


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

    def draw_unit(self, rng: np.random.Generator) -> ImuNoiseModel:
        """One physical unit: biases uniform within the datasheet's ± ranges."""
        acc = rng.uniform(-1.0, 1.0, 3) * np.array(self.acc_bias_range)
        gyro = rng.uniform(-1.0, 1.0, 3) * np.array(self.gyro_bias_range)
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


# --------------------------------------------------------------------------- thresholds

DIRECTION_LABELS: tuple[str, ...] = tuple(d.label for d in Direction)
STRENGTHS: tuple[Strength, ...] = tuple(Strength)


def _spec(robot: Any) -> Any:
    """A RobotSpec from a spec, a name or a folder."""
    if isinstance(robot, str | Path):
        from polaris_cli.robot import load_robot

        return load_robot(robot)
    return robot


def _default_strength_cuts(robot_mass: float, pendulum: Any = None) -> tuple[float, float]:
    """Cut points halfway between the pendulum forces over the robot mass (m/s²):
    ``pendulum`` (a :class:`polaris_cli.push.Pendulum`) at its three release distances,
    default the thesis's (2 kg, 1.4 m, 30 / 40 / 50 cm)."""

    if pendulum is None:
        a = [pendulum_force(s.value) / robot_mass for s in Strength]
    else:
        a = [pendulum.force(d) / robot_mass for d in pendulum.distances]
    return (0.5 * (a[0] + a[1]), 0.5 * (a[1] + a[2]))


@dataclass(frozen=True)
class DetectorThresholds:
    """What push calibration fills in; the bare defaults are a first guess for a 6.9 kg
    robot pushed with the thesis's pendulum (Polaris as the thesis gives it).

    The default strength cuts assume the whole robot takes the pendulum's mean force
    (16 / 21 / 27 N over 6.9 kg: 2.3 / 3.1 / 3.9 m/s²) and cut halfway between; a
    torso-mounted IMU reads more than that, so fit them (:func:`fit_thresholds`).
    Built for a robot, use :meth:`for_robot`: its URDF mass, its pendulum (robot.toml
    ``[push]``) and its ``[fall] tilt_deg``.
    """

    onset: float = 1.0  # m/s^2: above the 0.72 m/s^2 seen while walking (§3.4.3.1)
    strength_cuts: dict[str, tuple[float, float]] = field(
        default_factory=lambda: dict.fromkeys(DIRECTION_LABELS, _default_strength_cuts(6.9))
    )  # per side hit, m/s^2: (light|medium, medium|strong)
    direction_centers_deg: dict[str, float] = field(
        default_factory=lambda: {d.label: d.value for d in Direction}
    )  # mean detected angle per side; nearest centre wins
    fall_tilt_deg: float = 50.0  # torso tilt beyond which the robot is falling
    velocity_cuts: tuple[float, float, float] = (0.9, 1.2, 1.4)  # m/s (§3.4.2)
    velocity_stable: float = 0.2  # m/s: below it the robot is stable (§3.4.2)
    angular_bin_deg_s: float = 50.0  # °/s bin width (§3.4.2)
    source: str = "default"
    n_pushes: int = 0
    lowpass_tau_s: float = 0.01  # s: first-order low-pass of the accel detector's feature
    window_s: float = 0.04  # s: how long after onset the peak and direction are taken
    template_shift_s: float = 0.0  # s: walk-template timing tolerance (footfall jitter)
    template_adapt: float = 1.0  # per stride: how far the steady stride follows the walk

    @classmethod
    def for_robot_mass(cls, robot_mass: float, pendulum: Any = None,
                       **kw: Any) -> DetectorThresholds:
        """Defaults with strength cuts scaled to another robot's mass (kg) and, if given,
        its pendulum (:class:`polaris_cli.push.Pendulum`; default the thesis's)."""
        if not (math.isfinite(robot_mass) and robot_mass > 0):
            raise ParameterError(f"robot mass = {robot_mass} kg; it must be > 0")
        cuts = _default_strength_cuts(robot_mass, pendulum)
        return cls(strength_cuts=dict.fromkeys(DIRECTION_LABELS, cuts), **kw)

    @classmethod
    def for_robot(cls, robot: Any, **kw: Any) -> DetectorThresholds:
        """The defaults for one robot (a RobotSpec or what ``load_robot`` takes): strength
        cuts from its URDF mass (Pinocchio; 6.902 kg on Polaris, whose cuts move 0.03 %
        from the bare 6.9 kg defaults) and its pendulum (robot.toml ``[push]``), and the
        fall tilt of its ``[fall] tilt_deg`` (50° on Polaris).  ``kw`` wins."""

        kw.setdefault("fall_tilt_deg", round(math.degrees(_spec(robot).fall_tilt), 9))
        return cls.for_robot_mass(robot_mass(robot), robot_pendulum(robot), **kw)

    def classify_direction(self, angle_deg: float) -> Direction:
        """The side whose calibrated centre is closest (circularly) to ``angle_deg``."""
        best = min(
            self.direction_centers_deg.items(),
            key=lambda kv: abs((angle_deg - kv[1] + 180.0) % 360.0 - 180.0),
        )
        return Direction[best[0].upper()]

    def classify_strength(self, direction: Direction, peak: float) -> Strength:
        """Strength from the peak magnitude with the side's cut points."""
        lo, hi = self.strength_cuts.get(direction.label, next(iter(self.strength_cuts.values())))
        if peak < lo:
            return Strength.LIGHT
        return Strength.MEDIUM if peak < hi else Strength.STRONG

    def to_dict(self) -> dict[str, Any]:
        return {
            "onset": self.onset,
            "strength_cuts": {k: list(v) for k, v in self.strength_cuts.items()},
            "direction_centers_deg": dict(self.direction_centers_deg),
            "fall_tilt_deg": self.fall_tilt_deg,
            "velocity_cuts": list(self.velocity_cuts),
            "velocity_stable": self.velocity_stable,
            "angular_bin_deg_s": self.angular_bin_deg_s,
            "source": self.source,
            "n_pushes": self.n_pushes,
            "lowpass_tau_s": self.lowpass_tau_s,
            "window_s": self.window_s,
            "template_shift_s": self.template_shift_s,
            "template_adapt": self.template_adapt,
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, Any], path: object = "<thresholds>") -> DetectorThresholds:
        r = _Reader(path, "thresholds")
        base = cls()
        cuts_raw = r.mapping(d, "strength_cuts", base.strength_cuts)
        cuts: dict[str, tuple[float, float]] = dict(base.strength_cuts)  # sides not given
        for k, v in cuts_raw.items():
            if k not in DIRECTION_LABELS:
                raise r.err(f"strength_cuts.{k}", "is not a side", f"use {DIRECTION_LABELS}")
            pair = r.floats({"v": v}, "v", 2, key_name=f"strength_cuts.{k}")
            if not pair[0] <= pair[1]:
                raise r.err(f"strength_cuts.{k}", "cuts are not increasing", "sort them")
            if pair[0] < 0:
                raise r.err(f"strength_cuts.{k}", "cuts must be >= 0 m/s^2", "fix the value")
            cuts[k] = (pair[0], pair[1])
        centers_raw = r.mapping(d, "direction_centers_deg", base.direction_centers_deg)
        centers = dict(base.direction_centers_deg)
        for k, v in centers_raw.items():
            if k not in DIRECTION_LABELS:
                raise r.err(
                    f"direction_centers_deg.{k}", "is not a side", f"use {DIRECTION_LABELS}"
                )
            centers[k] = r.number({"v": v}, "v", key_name=f"direction_centers_deg.{k}")
        vc = r.floats(d, "velocity_cuts", 3, base.velocity_cuts)
        return cls(
            onset=r.number(d, "onset", base.onset, positive=True),
            strength_cuts=cuts,
            direction_centers_deg=centers,
            fall_tilt_deg=r.number(d, "fall_tilt_deg", base.fall_tilt_deg, positive=True),
            velocity_cuts=(vc[0], vc[1], vc[2]),
            velocity_stable=r.number(d, "velocity_stable", base.velocity_stable, positive=True),
            angular_bin_deg_s=r.number(
                d, "angular_bin_deg_s", base.angular_bin_deg_s, positive=True
            ),
            source=str(d.get("source", base.source)),
            n_pushes=int(r.number(d, "n_pushes", 0)),
            lowpass_tau_s=_nonneg(r, d, "lowpass_tau_s", base.lowpass_tau_s),
            window_s=_nonneg(r, d, "window_s", base.window_s),
            template_shift_s=_nonneg(r, d, "template_shift_s", base.template_shift_s),
            template_adapt=_nonneg(r, d, "template_adapt", base.template_adapt),
        )


def _nonneg(r: _Reader, d: Mapping[str, Any], key: str, default: float) -> float:
    v = r.number(d, key, default)
    if v < 0:
        raise r.err(key, f"must be >= 0, got {v!r}")
    return v


# --------------------------------------------------------------------------- calibration

CALIBRATION_FORMAT = "polaris-imu-calibration"
CALIBRATION_VERSION = 1
_FIX = "re-run `polaris calibrate-imu` to write a fresh file, or correct the value"


class _Reader:
    """Typed look-ups in parsed JSON that fail with a ConfigError naming file and key."""

    def __init__(self, path: object, prefix: str = "") -> None:
        self.path, self.prefix = path, prefix

    def err(self, key: str, problem: str, fix: str = _FIX) -> ConfigError:
        full = f"{self.prefix}.{key}" if self.prefix else key
        return ConfigError(self.path, full, problem, fix)

    def number(
        self,
        d: Mapping[str, Any],
        key: str,
        default: float | None = None,
        positive: bool = False,
        key_name: str | None = None,
    ) -> float:
        name = key_name or key
        if key not in d:
            if default is None:
                raise self.err(name, "missing")
            return float(default)
        v = d[key]
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
            raise self.err(name, f"expected a finite number, got {v!r}")
        if positive and v <= 0:
            raise self.err(name, f"must be > 0, got {v!r}")
        return float(v)

    def floats(
        self,
        d: Mapping[str, Any],
        key: str,
        n: int,
        default: Sequence[float] | None = None,
        key_name: str | None = None,
    ) -> list[float]:
        name = key_name or key
        if key not in d:
            if default is None:
                raise self.err(name, "missing")
            return [float(x) for x in default]
        v = d[key]
        ok = (
            isinstance(v, list)
            and len(v) == n
            and all(
                isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x)
                for x in v
            )
        )
        if not ok:
            raise self.err(name, f"expected a list of {n} finite numbers, got {v!r}")
        return [float(x) for x in v]

    def mapping(self, d: Mapping[str, Any], key: str, default: Mapping[str, Any]) -> Mapping:
        if key not in d:
            return default
        v = d[key]
        if not isinstance(v, dict):
            raise self.err(key, f"expected a table of sides, got {v!r}")
        return v


@dataclass(frozen=True, eq=False)
class WalkTemplate:
    """The horizontal specific force this robot's walk produces, learned in calibration.

    Why: walking in place, the torso's own horizontal acceleration is as large as a
    push's (on the pybullet Polaris the lateral weight shift swings ±2 m/s² and jumps by
    3-4 m/s² at every touchdown, while a 30 cm pendulum push adds about 2 m/s² for
    0.1 s), so no fixed threshold on ``sqrt(ax² + ay²)`` separates the two; the thesis's
    Gazebo walk peaked at 0.72 m/s².  The detector therefore subtracts what the walk is
    expected to read at this moment of the walk and thresholds the rest.

    ``startup`` is the mean reading (bias removed, x and y, m/s²) from the first sample
    of the walk on, at ``rate`` Hz, over a whole number of strides (the first strides
    from standing differ from the steady gait); after it, ``steady`` (one stride of
    ``period`` s) repeats.  Time is measured from the detector's walk start
    (:meth:`PushDetector.start_walk`, by default its first sample), so the detector
    must be reset when the walk starts, as trial.py does.  The template is learned on
    one surface; the detector adapts its steady part online while no push is under way
    (``adapt`` per stride), the startup part is used as learned.
    """

    rate: float  # Hz
    period: float  # s, one stride (two steps)
    startup: np.ndarray  # (n0, 2) m/s^2
    steady: np.ndarray  # (n1, 2) m/s^2, n1 = period * rate
    source: str = ""

    def __post_init__(self) -> None:
        if not (math.isfinite(self.rate) and self.rate > 0):
            raise ParameterError(f"walk template rate = {self.rate} Hz; it must be > 0")
        if not (math.isfinite(self.period) and self.period > 0):
            raise ParameterError(f"walk template period = {self.period} s; it must be > 0")
        for name in ("startup", "steady"):
            a = np.asarray(getattr(self, name), dtype=float).reshape(-1, 2)
            if not np.all(np.isfinite(a)):
                raise ParameterError(f"walk template {name} holds non-finite values")
            object.__setattr__(self, name, a)
        if len(self.steady) == 0:
            raise ParameterError("walk template has an empty steady stride")

    def expected(self, tau: float) -> tuple[float, float]:
        """Expected (ax, ay) ``tau`` s after the walk started."""
        i = int(round(tau * self.rate))
        if i < 0:
            return 0.0, 0.0
        n0 = len(self.startup)
        row = self.startup[i] if i < n0 else self.steady[(i - n0) % len(self.steady)]
        return float(row[0]), float(row[1])

    def to_dict(self) -> dict[str, Any]:
        return {
            "rate": float(self.rate),
            "period": float(self.period),
            "startup": np.round(self.startup, 5).tolist(),
            "steady": np.round(self.steady, 5).tolist(),
            "source": self.source,
        }

    @classmethod
    def from_dict(cls, d: Any, path: object = "<calibration>") -> WalkTemplate:
        r = _Reader(path, "walk_template")
        if not isinstance(d, dict):
            raise r.err("", f"expected a JSON object, got {d!r}")
        arrays = {}
        for key in ("startup", "steady"):
            v = d.get(key)
            ok = isinstance(v, list) and all(
                isinstance(row, list)
                and len(row) == 2
                and all(
                    isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x)
                    for x in row
                )
                for row in v
            )
            if not ok:
                raise r.err(key, "expected a list of [ax, ay] pairs of finite numbers")
            arrays[key] = np.array(v, dtype=float).reshape(-1, 2)
        if len(arrays["steady"]) == 0:
            raise r.err("steady", "is empty", _FIX)
        return cls(
            rate=r.number(d, "rate", positive=True),
            period=r.number(d, "period", positive=True),
            startup=arrays["startup"],
            steady=arrays["steady"],
            source=str(d.get("source", "")),
        )


@dataclass(frozen=True, eq=False)
class ImuCalibration:
    """A stationary calibration (biases, noise, gravity) plus the push thresholds.

    ``acc_bias_stderr`` is the least-squares standard error of the bias estimate: the
    bias is known to about that, which a user can compare with their needs.
    """

    acc_bias: np.ndarray  # (3,) m/s^2, subtract from readings
    gyro_bias: np.ndarray  # (3,) rad/s
    acc_noise: np.ndarray  # (3,) m/s^2, 1σ per sample
    gyro_noise: np.ndarray  # (3,) rad/s
    gravity: float = G0  # m/s^2, |g| measured
    acc_bias_stderr: np.ndarray = field(default_factory=lambda: np.zeros(3))
    gravity_stderr: float = 0.0
    n_samples: int = 0
    n_poses: int = 0
    sample_rate: float = 0.0  # Hz, median of the recording; 0 = unknown
    device: str = ""
    thresholds: DetectorThresholds = field(default_factory=DetectorThresholds)
    walk_template: WalkTemplate | None = None
    source: str = ""  # the command that wrote it, for provenance

    @classmethod
    def identity(cls, thresholds: DetectorThresholds | None = None) -> ImuCalibration:
        """No correction: what detectors use before anyone calibrated."""
        z = np.zeros(3)
        return cls(z, z.copy(), z.copy(), z.copy(), thresholds=thresholds or DetectorThresholds())

    def with_thresholds(self, thresholds: DetectorThresholds) -> ImuCalibration:
        return replace(self, thresholds=thresholds)

    def with_walk_template(self, template: WalkTemplate | None) -> ImuCalibration:
        return replace(self, walk_template=template)

    def correct(self, sample: ImuSample) -> ImuSample:
        """The sample with biases removed."""
        return ImuSample(sample.t, sample.acc - self.acc_bias, sample.gyro - self.gyro_bias)

    def to_dict(self) -> dict[str, Any]:
        def vec(a: np.ndarray) -> list[float]:
            return [float(x) for x in np.asarray(a, dtype=float)]

        return {
            "format": CALIBRATION_FORMAT,
            "version": CALIBRATION_VERSION,
            "device": self.device,
            "acc_bias": vec(self.acc_bias),
            "gyro_bias": vec(self.gyro_bias),
            "acc_noise": vec(self.acc_noise),
            "gyro_noise": vec(self.gyro_noise),
            "acc_bias_stderr": vec(self.acc_bias_stderr),
            "gravity": float(self.gravity),
            "gravity_stderr": float(self.gravity_stderr),
            "n_samples": int(self.n_samples),
            "n_poses": int(self.n_poses),
            "sample_rate": float(self.sample_rate),
            "source": self.source,
            "thresholds": self.thresholds.to_dict(),
            "walk_template": None if self.walk_template is None else self.walk_template.to_dict(),
        }

    @classmethod
    def from_dict(cls, d: Any, path: object = "<calibration>") -> ImuCalibration:
        r = _Reader(path)
        if not isinstance(d, dict):
            raise r.err("", "is not a JSON object", _FIX)
        if d.get("format") != CALIBRATION_FORMAT:
            raise r.err(
                "format",
                f"expected '{CALIBRATION_FORMAT}', got {d.get('format')!r}",
                "pass a file written by `polaris calibrate-imu`",
            )
        version = d.get("version")
        if version != CALIBRATION_VERSION:
            raise r.err(
                "version",
                f"unsupported version {version!r}",
                f"re-run `polaris calibrate-imu` (this tool reads {CALIBRATION_VERSION})",
            )
        th = d.get("thresholds", {})
        if not isinstance(th, dict):
            raise r.err("thresholds", f"expected a JSON object, got {th!r}")
        for key in ("acc_noise", "gyro_noise"):
            if any(x < 0 for x in r.floats(d, key, 3)):
                raise r.err(key, "noise must be >= 0 on every axis")
        return cls(
            acc_bias=np.array(r.floats(d, "acc_bias", 3)),
            gyro_bias=np.array(r.floats(d, "gyro_bias", 3)),
            acc_noise=np.array(r.floats(d, "acc_noise", 3)),
            gyro_noise=np.array(r.floats(d, "gyro_noise", 3)),
            gravity=r.number(d, "gravity", positive=True),
            acc_bias_stderr=np.array(r.floats(d, "acc_bias_stderr", 3, (0.0, 0.0, 0.0))),
            gravity_stderr=r.number(d, "gravity_stderr", 0.0),
            n_samples=int(r.number(d, "n_samples", 0)),
            n_poses=int(r.number(d, "n_poses", 0)),
            sample_rate=r.number(d, "sample_rate", 0.0),
            device=str(d.get("device", "")),
            thresholds=DetectorThresholds.from_dict(th, path),
            walk_template=(
                None
                if d.get("walk_template") is None
                else WalkTemplate.from_dict(d["walk_template"], path)
            ),
            source=str(d.get("source", "")),
        )

    def save(self, path: Path | str) -> Path:
        """Write JSON atomically (never half a file); the walk template on one line."""
        d = self.to_dict()
        wt = d.pop("walk_template")
        text = json.dumps({**d, "walk_template": "@WALK_TEMPLATE@"}, indent=2)
        text = text.replace('"@WALK_TEMPLATE@"', json.dumps(wt, separators=(",", ":")))
        return write_atomic(path, text + "\n")

    @classmethod
    def load(cls, path: Path | str) -> ImuCalibration:
        """Read a calibration; any problem is a ConfigError naming file, key and fix.

        A file read before and unchanged since (same size and modification time) is
        not parsed again: an evaluation resolves the calibration for every trial, and
        checking a 70 kB walk template took 13 ms each time.  Each caller gets its own
        copy."""
        path = Path(path)
        try:
            st = path.stat()
            key: tuple[str, int, int] | None = (str(path.resolve()), st.st_mtime_ns, st.st_size)
        except OSError:
            key = None  # _parse says what is wrong with it
        cal = _LOADED.get(key) if key is not None else None
        if cal is None:
            cal = cls._parse(path)
            if key is not None:
                if len(_LOADED) >= 16:
                    _LOADED.clear()
                _LOADED[key] = cal
        return copy.deepcopy(cal)

    @classmethod
    def _parse(cls, path: Path) -> ImuCalibration:
        try:
            text = path.read_text(encoding="utf-8")
        except FileNotFoundError:
            raise ConfigError(
                path,
                None,
                "file not found",
                "run `polaris calibrate-imu` first or pass the right path",
            ) from None
        except (OSError, UnicodeDecodeError) as exc:
            raise ConfigError(path, None, f"cannot read it ({exc})", _FIX) from None
        try:
            data = json.loads(text)
        except json.JSONDecodeError as exc:
            raise ConfigError(
                path, None, f"not valid JSON (line {exc.lineno}: {exc.msg})", _FIX
            ) from None
        return cls.from_dict(data, path)


#: ImuCalibration.load's parsed files by (path, mtime, size)
_LOADED: dict[tuple[str, int, int], ImuCalibration] = {}


def gravity_direction(roll: float, pitch: float) -> np.ndarray:
    """Unit vector the accelerometer's gravity reading points along, IMU frame.

    For a pose ``R = Rz(yaw) Ry(pitch) Rx(roll)`` a still accelerometer reads
    ``g Rᵀ e_z = g (−sin p, sin r cos p, cos r cos p)``: tilted forward (pitch > 0)
    it reads negative x.
    """
    sr, cr, sp, cp = math.sin(roll), math.cos(roll), math.sin(pitch), math.cos(pitch)
    return np.array([-sp, sr * cp, cr * cp])


#: the three holding poses (roll, pitch) in degrees: level, on its front, on its side
HOLDING_POSES_DEG: dict[str, tuple[float, float]] = {
    "level": (0.0, 0.0),
    "forward": (0.0, 90.0),
    "side": (90.0, 0.0),
}


def holding_orientations(
    poses_deg: Mapping[str, tuple[float, float]] = HOLDING_POSES_DEG,
) -> list[tuple[float, float]]:
    """(roll, pitch) in rad for each holding pose, in the mapping's order."""
    return [(math.radians(r), math.radians(p)) for r, p in poses_deg.values()]


def stationary_readings(
    model: ImuNoiseModel,
    orientations: Sequence[tuple[float, float]],
    n_per_pose: int,
    rng: np.random.Generator | int,
    gravity: float = G0,
) -> list[list[ImuSample]]:
    """Simulated still readings, one list per (roll, pitch) pose: for demos and tests."""
    if n_per_pose < 2:
        raise ParameterError(f"n_per_pose = {n_per_pose}; record at least 2 readings per pose")
    gen = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
    out, t0 = [], 0.0
    for r, p in orientations:
        acc = np.tile(gravity * gravity_direction(r, p), (n_per_pose, 1))
        out.append(model.samples(acc, np.zeros((n_per_pose, 3)), gen, t0=t0))
        t0 += (n_per_pose + 1) * model.dt
    return out


def _as_arrays(
    group: Sequence[ImuSample] | np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    if isinstance(group, np.ndarray):
        raise ParameterError("pass each pose's readings as a list of ImuSample")
    if len(group) < 2:
        raise ParameterError(f"a holding pose has {len(group)} readings; record at least 2")
    acc = np.array([s.acc for s in group], dtype=float).reshape(-1, 3)
    gyro = np.array([s.gyro for s in group], dtype=float).reshape(-1, 3)
    t = np.array([s.t for s in group], dtype=float)
    return acc, gyro, t


def calibrate_stationary(
    poses: Sequence[Sequence[ImuSample]],
    orientations: Sequence[tuple[float, float]] | None = None,
    gravity: float | None = None,
    device: str = "",
    thresholds: DetectorThresholds | None = None,
) -> ImuCalibration:
    """Biases, noise and |g| from readings taken while the IMU is held still.

    ``poses`` holds one list of readings per holding pose (thesis §3.2.1.5: three
    holding angles, 2800+ readings).  With ``orientations`` — (roll, pitch) in rad per
    pose — the true gravity direction of each pose is known and the model
    ``mean_k = b + g·u_k`` is linear in (b, g): weighted least squares, which also gives
    standard errors.  Pass ``gravity`` to fix |g| (then one level pose is enough).
    Without orientations, at least four poses with gravity in non-coplanar directions
    are fitted as a sphere ``|mean_k − b| = g``.  The gyro bias is the mean rate over
    all poses (the Earth's 7.3e-5 rad/s is below these sensors' resolution).
    """
    if len(poses) == 0:
        raise ParameterError("no holding poses given; record at least one")
    arrays = [_as_arrays(p) for p in poses]
    n_k = np.array([len(a[0]) for a in arrays], dtype=float)
    means = np.array([a[0].mean(axis=0) for a in arrays])
    resid = np.concatenate([a[0] - a[0].mean(axis=0) for a in arrays])
    dof = max(len(resid) - len(arrays), 1)
    acc_noise = np.sqrt((resid**2).sum(axis=0) / dof)
    gyro_all = np.concatenate([a[1] for a in arrays])
    gyro_bias = gyro_all.mean(axis=0)
    gyro_noise = gyro_all.std(axis=0, ddof=1)
    dts = np.concatenate([np.diff(a[2]) for a in arrays])
    dts = dts[dts > 0]
    rate = float(1.0 / np.median(dts)) if dts.size else 0.0
    var = np.maximum(acc_noise**2, 1e-30)

    if orientations is not None:
        if len(orientations) != len(poses):
            raise ParameterError(
                f"{len(orientations)} orientations for {len(poses)} poses; give one per pose"
            )
        u = np.array([gravity_direction(r, p) for r, p in orientations])
        bias, g, cov = _fit_known(means, n_k, var, u, gravity)
    else:
        if gravity is not None and len(poses) == 1:
            u = np.array([[0.0, 0.0, 1.0]])
            bias, g, cov = _fit_known(means, n_k, var, u, gravity)
        else:
            bias, g, cov = _fit_sphere(means, n_k, var, gravity)
    stderr = np.sqrt(np.maximum(np.diag(cov), 0.0))
    return ImuCalibration(
        acc_bias=bias,
        gyro_bias=gyro_bias,
        acc_noise=acc_noise,
        gyro_noise=gyro_noise,
        gravity=g,
        acc_bias_stderr=stderr[:3],
        gravity_stderr=float(stderr[3]) if len(stderr) > 3 else 0.0,
        n_samples=int(n_k.sum()),
        n_poses=len(poses),
        sample_rate=rate,
        device=device,
        thresholds=thresholds or DetectorThresholds(),
    )


def _fit_known(
    means: np.ndarray, n_k: np.ndarray, var: np.ndarray, u: np.ndarray, gravity: float | None
) -> tuple[np.ndarray, float, np.ndarray]:
    """Weighted LS of mean_kj = b_j + g u_kj; returns (b, g, covariance)."""
    rows, y, w = [], [], []
    for k in range(len(means)):
        for j in range(3):
            row = np.zeros(4)
            row[j] = 1.0
            row[3] = u[k, j]
            rows.append(row)
            y.append(means[k, j])
            w.append(n_k[k] / var[j])
    a, yv, wv = np.array(rows), np.array(y), np.array(w)
    if gravity is not None:
        if not (math.isfinite(gravity) and gravity > 0):
            raise ParameterError(f"gravity = {gravity} m/s^2; it must be > 0")
        yv = yv - gravity * a[:, 3]
        a = a[:, :3]
    normal = a.T @ (wv[:, None] * a)
    if np.linalg.cond(normal) > 1e10:
        raise ParameterError(
            "the holding poses do not separate bias from gravity; add a pose tilted by a "
            "different angle (e.g. level, forward 90 deg, side 90 deg) or pass gravity"
        )
    cov = np.linalg.inv(normal)
    theta = cov @ (a.T @ (wv * yv))
    if gravity is not None:
        full = np.zeros((4, 4))
        full[:3, :3] = cov
        return theta, float(gravity), full
    return theta[:3], float(theta[3]), cov


def _fit_sphere(
    means: np.ndarray, n_k: np.ndarray, var: np.ndarray, gravity: float | None
) -> tuple[np.ndarray, float, np.ndarray]:
    """|mean_k − b| = g by linear LS, refined by Gauss-Newton; returns (b, g, covariance)."""
    k = len(means)
    need = 3 if gravity is not None else 4
    if k < need:
        raise ParameterError(
            f"{k} holding poses without known orientations; record at least {need} "
            "poses in different directions, or pass the orientations"
        )
    # linear: |m|^2 = 2 m.b + c, c = g^2 - |b|^2
    a = np.hstack([2.0 * means, np.ones((k, 1))])
    sol, *_ = np.linalg.lstsq(a, (means**2).sum(axis=1), rcond=None)
    b = sol[:3]
    g = float(gravity) if gravity is not None else math.sqrt(max(sol[3] + b @ b, 1e-12))
    sig2 = float(np.mean(var))
    for _ in range(20):
        diff = means - b
        norm = np.linalg.norm(diff, axis=1)
        r = norm - g
        jac = np.hstack([-diff / norm[:, None], -np.ones((k, 1))])
        if gravity is not None:
            jac = jac[:, :3]
        wj = jac * n_k[:, None]
        normal = jac.T @ wj
        if np.linalg.cond(normal) > 1e10:
            raise ParameterError(
                "the holding poses are too alike to separate bias from gravity; "
                "hold the IMU in more different directions or pass the orientations"
            )
        step = np.linalg.solve(normal, -(wj.T @ r))
        b = b + step[:3]
        if gravity is None:
            g += float(step[3])
        if np.linalg.norm(step) < 1e-12:
            break
    cov = np.linalg.inv(normal) * sig2
    if gravity is not None:
        full = np.zeros((4, 4))
        full[:3, :3] = cov
        cov = full
    return b, g, cov


# --------------------------------------------------------------------------- detectors


def angle_of(vx: float, vy: float) -> float:
    """Thesis side-hit angle (deg, [0, 360)) of a horizontal push vector, torso frame."""
    a = math.degrees(math.atan2(vy, vx)) % 360.0
    return 0.0 if a >= 360.0 else a


class PushDetector(ABC):
    """Turns IMU samples into the 14 states and one :class:`PushEvent` per push.

    Shared machinery: biases removed with the calibration; a gravity estimate tracks the
    torso's tilt (gyro propagation plus a slow pull toward the accelerometer, frozen
    while a push is under way so the push does not leak into it); the specific force
    minus that estimate is the torso's own acceleration.  When a subclass's feature
    crosses its onset, the detector watches a short ``window``, classifies the push
    from the peak and the mean direction, emits one event, and stays in that state for
    ``refractory`` s and until the feature is quiet again.  Tilt beyond
    ``fall_tilt_deg`` is the fall state, which wins over any push state.
    """

    name: str = "base"

    def __init__(
        self,
        calibration: ImuCalibration | None = None,
        thresholds: DetectorThresholds | None = None,
        window: float | None = None,
        refractory: float = 0.5,
        gravity_tau: float = 0.5,
        use_gyro: bool = True,
        max_freeze: float = 0.5,
        warmup: float = 0.05,
        use_template: bool = True,
        adapt: float | None = None,
    ) -> None:
        self.calibration = calibration or ImuCalibration.identity()
        self.thresholds = thresholds or self.calibration.thresholds
        if window is None:
            window = self.thresholds.window_s
        if adapt is None:
            adapt = self.thresholds.template_adapt
        if not (math.isfinite(adapt) and 0.0 <= adapt <= 1.0):
            raise ParameterError(f"detector adapt = {adapt}; it must lie in [0, 1]")
        self.template = self.calibration.walk_template if use_template else None
        self.adapt = float(adapt)
        tm = self.template
        shift_s = self.thresholds.template_shift_s
        self.shift = 0 if tm is None else max(0, int(round(shift_s * tm.rate)))
        #: the footfall-jitter search looks at the template at least every 2 ms, what a
        #: 500 Hz stream (the simulators', serve-sim's) has: between samples (linearly)
        #: when they are further apart (a 100 Hz BNO055 would otherwise get 3 candidates
        #: where a 500 Hz IMU gets 11)
        self._sub = 1 if tm is None else max(1, math.ceil(500.0 / tm.rate - 1e-9))
        for nm, v in (
            ("window", window),
            ("refractory", refractory),
            ("gravity_tau", gravity_tau),
            ("max_freeze", max_freeze),
        ):
            if not (math.isfinite(v) and v >= 0):
                raise ParameterError(f"detector {nm} = {v} s; it must be >= 0")
        if gravity_tau <= 0:
            raise ParameterError(f"detector gravity_tau = {gravity_tau} s; it must be > 0")
        self.window, self.refractory = float(window), float(refractory)
        self.gravity_tau, self.use_gyro, self.max_freeze = gravity_tau, use_gyro, max_freeze
        self.warmup = float(warmup)
        b = self.calibration.acc_bias
        gb = self.calibration.gyro_bias
        self._ab = (float(b[0]), float(b[1]), float(b[2]))
        self._gb = (float(gb[0]), float(gb[1]), float(gb[2]))
        self._cos_fall = math.cos(math.radians(self.thresholds.fall_tilt_deg))
        self.reset()

    # -- public -----------------------------------------------------------------
    def reset(self) -> None:
        """Forget everything: the next sample initialises the gravity estimate."""
        self._t: float | None = None
        self._g = (0.0, 0.0, 0.0)  # gravity-reaction (up) estimate, IMU frame
        self._state: State = STABLE
        self._falling = False
        self._hold_until = -math.inf
        self._armed = True
        self._in_window = False
        self._onset_t = 0.0
        self._peak = 0.0
        self._peak_level = 0
        self._sx = self._sy = 0.0
        self._freeze_since: float | None = None
        self._pending: list[PushEvent] = []
        self._quiet = True
        self.last_onset_t: float | None = None  # when the latest classified push began
        self._n_seen = 1
        self._t0 = 0.0
        self.tilt_deg = 0.0
        self.last_features: tuple[float, float, float] = (0.0, 0.0, 0.0)
        self._walk_t0: float | None = None
        self._rate_checked = False
        tm = self.template
        if tm is not None:
            self._tm_rate = tm.rate
            self._tm_start = [(float(a), float(b)) for a, b in tm.startup]
            self._tm_steady = [[float(a), float(b)] for a, b in tm.steady]
            self._tm_pending: deque[tuple[list[float], float, float] | None] = deque()
        self._reset_features()

    def start_walk(self, t: float) -> None:
        """The walk starts at ``t``: the walk template's clock runs from here.

        Without a call the detector takes its first sample's time (trial.py resets the
        detector together with the walk)."""
        self._walk_t0 = float(t)

    @property
    def state(self) -> State:
        """The state after the latest sample: fall > push (while held) > stable."""
        if self._falling:
            return FALL
        if self._t is not None and self._t < self._hold_until:
            return self._state
        return STABLE

    def update(self, sample: ImuSample) -> PushEvent | None:
        """Feed one sample; return an event when the state leaves stable (or falls)."""
        t = float(sample.t)
        ax = float(sample.acc[0]) - self._ab[0]
        ay = float(sample.acc[1]) - self._ab[1]
        az = float(sample.acc[2]) - self._ab[2]
        wx = float(sample.gyro[0]) - self._gb[0]
        wy = float(sample.gyro[1]) - self._gb[1]
        wz = float(sample.gyro[2]) - self._gb[2]
        if self.template is not None:
            ax, ay = self._subtract_walk(t, ax, ay)
        if self._t is None:
            self._t = self._t0 = t
            self._g = (ax, ay, az)
            return None
        dt = t - self._t
        if dt <= 0:
            return None  # repeated or out-of-order sample
        self._t = t
        self._track_gravity(ax, ay, az, wx, wy, wz, dt, t)
        gx, gy, gz = self._g
        dyn_x, dyn_y = ax - gx, ay - gy
        mag, level, vx, vy, quiet = self._features(dyn_x, dyn_y, wx, wy, dt)
        self.last_features = (mag, vx, vy)
        self._quiet = quiet

        # push onset / window / classification
        if self._in_window:
            self._sx += vx
            self._sy += vy
            if mag > self._peak:
                self._peak = mag
            self._peak_level = max(self._peak_level, level)
            if t - self._onset_t >= self.window - 1e-9:
                self._in_window = False
                self._pending.append(self._classify(t))
        elif level > 0 and self._armed and t >= self._hold_until and t - self._t0 >= self.warmup:
            self._in_window = True
            self._armed = False
            self._onset_t = t
            self._peak, self._peak_level = mag, level
            self._sx, self._sy = vx, vy
            if self.window <= 0:
                self._in_window = False
                self._pending.append(self._classify(t))
        if not self._armed and not self._in_window and quiet and t >= self._hold_until:
            self._armed = True

        # fall from tilt
        norm = math.sqrt(gx * gx + gy * gy + gz * gz) or 1.0
        cos_tilt = gz / norm
        self.tilt_deg = math.degrees(math.acos(max(-1.0, min(1.0, cos_tilt))))
        falling = cos_tilt < self._cos_fall
        if falling and not self._falling:
            self._falling = True
            fall_angle = angle_of(-gx, -gy)  # the side the torso tips away from
            self._pending.insert(0, PushEvent(t, FALL, self.tilt_deg, fall_angle))
        elif not falling:
            self._falling = False
        return self._pending.pop(0) if self._pending else None

    def run(self, samples: Iterable[ImuSample]) -> list[PushEvent]:
        """Feed many samples; return every event (handy for tests and calibration)."""
        out = []
        for s in samples:
            ev = self.update(s)
            if ev is not None:
                out.append(ev)
        return out

    # -- internals ---------------------------------------------------------------
    def _subtract_walk(self, t: float, ax: float, ay: float) -> tuple[float, float]:
        """The reading minus what the walk is expected to read now; adapts the steady
        stride toward what it reads while nothing is happening."""
        if self._walk_t0 is None:
            self._walk_t0 = t
        elif self._t is not None and not self._rate_checked and t > self._t:
            self._rate_checked = True
            rate = 1.0 / (t - self._t)
            if abs(rate / self._tm_rate - 1.0) > 0.05:
                import warnings

                warnings.warn(
                    f"IMU samples arrive at {rate:.0f} Hz but the walk template was recorded "
                    f"at {self._tm_rate:.0f} Hz; calibrate with the backend options the "
                    "trials use (`polaris calibrate-imu --imu-rate/--physics-hz`)",
                    stacklevel=3,
                )
        i = int(round((t - self._walk_t0) * self._tm_rate))
        if i < 0:
            return ax, ay
        n0 = len(self._tm_start)
        if i < n0:
            ex, ey = self._tm_start[i]
            if self.shift > 0:
                ex, ey = self._nearest(ax, ay, ex, ey, i)
            return ax - ex, ay - ey
        row = self._tm_steady[(i - n0) % len(self._tm_steady)]
        ex, ey = row
        if self.shift > 0:
            ex, ey = self._nearest(ax, ay, ex, ey, i)
        idle = (
            self.adapt > 0.0
            and self._quiet
            and not self._in_window
            and not self._falling
            and (self._t is None or self._t >= self._hold_until)
        )
        # the update of a row waits until the rows the shift search reads (within
        # ``shift`` samples) are past it, so this stride never sees its own readings
        pend = self._tm_pending
        pend.append((row, ax, ay) if idle else None)
        while len(pend) > self.shift:
            u = pend.popleft()
            if u is not None:
                r, x, y = u
                k = self.adapt
                r[0] += k * (x - r[0])
                r[1] += k * (y - r[1])
        return ax - ex, ay - ey

    def _nearest(self, ax: float, ay: float, ex: float, ey: float, i: int) -> tuple[float, float]:
        """The template value within ``shift`` samples of ``i`` closest to the reading:
        a footfall a few ms early or late is not a push."""
        best = (ax - ex) ** 2 + (ay - ey) ** 2
        n0, st = len(self._tm_start), self._tm_steady
        ns = len(st)
        sub = self._sub
        prev = None
        for j in range(max(0, i - self.shift), i + self.shift + 1):
            r = self._tm_start[j] if j < n0 else st[(j - n0) % ns]
            if prev is not None and sub > 1:  # between two samples, at 1 ms steps
                for k in range(1, sub):
                    f = k / sub
                    cx = prev[0] + f * (r[0] - prev[0])
                    cy = prev[1] + f * (r[1] - prev[1])
                    d = (ax - cx) ** 2 + (ay - cy) ** 2
                    if d < best:
                        best, ex, ey = d, cx, cy
            prev = r
            if j == i:
                continue
            d = (ax - r[0]) ** 2 + (ay - r[1]) ** 2
            if d < best:
                best, ex, ey = d, r[0], r[1]
        return ex, ey

    def _track_gravity(
        self,
        ax: float,
        ay: float,
        az: float,
        wx: float,
        wy: float,
        wz: float,
        dt: float,
        t: float,
    ) -> None:
        gx, gy, gz = self._g
        if self.use_gyro and self.template is None:
            # (with a walk template the walk's own tilt is in the template: turning the
            # estimate with the gyro too would count it twice)
            # the up vector is fixed in the world: in the IMU frame dg/dt = -w x g
            cx, cy, cz = wy * gz - wz * gy, wz * gx - wx * gz, wx * gy - wy * gx
            gx, gy, gz = gx - cx * dt, gy - cy * dt, gz - cz * dt
        busy = self._in_window or not self._quiet
        if busy:
            if self._freeze_since is None:
                self._freeze_since = t
            frozen = t - self._freeze_since < self.max_freeze
        else:
            self._freeze_since = None
            frozen = False
        if not frozen:
            # a running mean for the first samples, so one noisy first reading does not
            # leave a slowly decaying offset that looks like a push
            self._n_seen += 1
            k = max(dt / (self.gravity_tau + dt), 1.0 / self._n_seen)
            gx, gy, gz = gx + k * (ax - gx), gy + k * (ay - gy), gz + k * (az - gz)
        self._g = (gx, gy, gz)

    def _classify(self, t: float) -> PushEvent:
        angle = angle_of(self._sx, self._sy)
        direction = self.thresholds.classify_direction(angle)
        strength = self._strength(direction)
        state = State("push", direction, strength)
        self._state = state
        self._hold_until = t + self.refractory
        self.last_onset_t = self._onset_t
        return PushEvent(t, state, self._peak, angle)

    @abstractmethod
    def _reset_features(self) -> None: ...

    @abstractmethod
    def _features(
        self, dyn_x: float, dyn_y: float, wx: float, wy: float, dt: float
    ) -> tuple[float, int, float, float, bool]:
        """(magnitude, level 0-3, push vector x, y, quiet) for one sample."""

    @abstractmethod
    def _strength(self, direction: Direction) -> Strength: ...


class AccelDetector(PushDetector):
    """Thesis §3.4.3.1: horizontal acceleration magnitude and direction, accelerometer only.

    The torso's own horizontal acceleration is low-pass filtered (first order,
    ``lowpass_tau``) to reject sensor and footfall noise.  A push starts when its
    magnitude ``sqrt(ax² + ay²)`` (eq. 3.25) passes ``thresholds.onset``; the side is
    the nearest calibrated centre to ``atan2(ay, ax)`` of the mean vector over the
    window (eq. 3.26, in this project's frame), the strength is the window's peak
    against that side's cut points.  Quiet again below ``release`` × onset.  With a
    walk template in the calibration the expected walking reading is removed first
    (module docstring); ``lowpass_tau`` defaults to the thresholds' ``lowpass_tau_s``
    and ``window`` to their ``window_s``.
    """

    name = "accel"

    def __init__(
        self,
        calibration: ImuCalibration | None = None,
        thresholds: DetectorThresholds | None = None,
        lowpass_tau: float | None = None,
        release: float = 0.7,
        **kw: Any,
    ) -> None:
        if lowpass_tau is None:
            th = thresholds or (calibration.thresholds if calibration else DetectorThresholds())
            lowpass_tau = th.lowpass_tau_s
        if not (math.isfinite(lowpass_tau) and lowpass_tau >= 0):
            raise ParameterError(f"lowpass_tau = {lowpass_tau} s; it must be >= 0")
        self.lowpass_tau, self.release = float(lowpass_tau), float(release)
        super().__init__(calibration, thresholds, **kw)

    def _reset_features(self) -> None:
        self._fx = self._fy = 0.0

    def _features(
        self, dyn_x: float, dyn_y: float, wx: float, wy: float, dt: float
    ) -> tuple[float, int, float, float, bool]:
        k = dt / (self.lowpass_tau + dt)
        self._fx += k * (dyn_x - self._fx)
        self._fy += k * (dyn_y - self._fy)
        mag = math.hypot(self._fx, self._fy)
        onset = self.thresholds.onset
        return mag, int(mag > onset), self._fx, self._fy, mag < self.release * onset

    def _strength(self, direction: Direction) -> Strength:
        return self.thresholds.classify_strength(direction, self._peak)


class VelocityDetector(PushDetector):
    """Thesis §3.4.2: linear-velocity thresholds and 50 °/s angular-velocity bins.

    Linear velocity is the leaky integral (time constant ``leak_tau``) of the torso's
    horizontal acceleration, so sensor bias and slow drift do not accumulate.  Its
    magnitude against ``velocity_cuts`` (0.9 / 1.2 / 1.4 m/s) gives a level 1-3; the
    horizontal rate in ``angular_bin_deg_s`` bins (bin 1 light, 2 medium, 3+ strong)
    gives another; the push's level is the larger.  Stable below ``velocity_stable``
    (0.2 m/s) and in bin 0.  Direction: velocity vector, or for a rate-only detection
    the way the torso tips (a forward pitch, +ωy, is a hit on the back).
    """

    name = "velocity"

    def __init__(
        self,
        calibration: ImuCalibration | None = None,
        thresholds: DetectorThresholds | None = None,
        leak_tau: float = 1.0,
        **kw: Any,
    ) -> None:
        if not (math.isfinite(leak_tau) and leak_tau > 0):
            raise ParameterError(f"leak_tau = {leak_tau} s; it must be > 0")
        self.leak_tau = float(leak_tau)
        super().__init__(calibration, thresholds, **kw)

    def _reset_features(self) -> None:
        self._vx = self._vy = 0.0
        self.velocity = (0.0, 0.0)

    def _features(
        self, dyn_x: float, dyn_y: float, wx: float, wy: float, dt: float
    ) -> tuple[float, int, float, float, bool]:
        th = self.thresholds
        decay = math.exp(-dt / self.leak_tau)
        self._vx = self._vx * decay + dyn_x * dt
        self._vy = self._vy * decay + dyn_y * dt
        self.velocity = (self._vx, self._vy)
        speed = math.hypot(self._vx, self._vy)
        lin_level = sum(speed >= c for c in th.velocity_cuts)
        rate = math.degrees(math.hypot(wx, wy))
        ang_level = min(int(rate // th.angular_bin_deg_s), 3)
        level = max(lin_level, ang_level)
        if lin_level >= ang_level and speed > 0:
            vx, vy = self._vx, self._vy
        else:  # tip direction: +wy tips the top toward +x, -wx toward +y
            vx, vy = wy, -wx
        quiet = speed < th.velocity_stable and ang_level == 0
        return speed, level, vx, vy, quiet

    def _strength(self, direction: Direction) -> Strength:
        return STRENGTHS[max(1, min(self._peak_level, 3)) - 1]


DETECTORS: dict[str, type[PushDetector]] = {
    AccelDetector.name: AccelDetector,
    VelocityDetector.name: VelocityDetector,
}


def make_detector(name: str, calibration: ImuCalibration | None = None, **kw: Any) -> PushDetector:
    """A detector by name ("accel", "velocity")."""
    try:
        cls = DETECTORS[name]
    except KeyError:
        from polaris_cli.errors import UnknownNameError

        raise UnknownNameError("push detector", name, DETECTORS) from None
    return cls(calibration, **kw)


# --------------------------------------------------------------------------- fitting


def _as_direction(x: Direction | str | float) -> Direction:
    if isinstance(x, Direction):
        return x
    if isinstance(x, str):
        try:
            return Direction[x.strip().upper()]
        except KeyError:
            raise ParameterError(
                f"unknown direction '{x}' (choose one of: {', '.join(DIRECTION_LABELS)})"
            ) from None
    return Direction.nearest(float(x))


def _as_strength(x: Strength | str) -> Strength:
    if isinstance(x, Strength):
        return x
    try:
        return Strength[str(x).strip().upper()]
    except KeyError:
        raise ParameterError(
            f"unknown strength '{x}' (choose one of: light, medium, strong)"
        ) from None


def optimal_cuts(values: Sequence[float], classes: Sequence[int]) -> tuple[float, float, int]:
    """Two cut points c1 ≤ c2 splitting ordered classes 0 < 1 < 2 with the fewest errors.

    Exhaustive over midpoints between sorted values, O(n log n): for each c2 the best
    c1 ≤ c2 is a running maximum.  Returns (c1, c2, number correct).  Ties are broken
    toward the widest margin (the middle of the best run of candidates).
    """
    v = np.asarray(values, dtype=float)
    c = np.asarray(classes, dtype=int)
    if v.size == 0:
        raise ParameterError("no labelled pushes to fit strength thresholds from")
    order = np.argsort(v, kind="stable")
    v, c = v[order], c[order]
    uniq = np.unique(v)
    cand = np.concatenate([[uniq[0] - 1.0], 0.5 * (uniq[:-1] + uniq[1:]), [uniq[-1] + 1.0]])
    # counts of each class strictly below each candidate
    below = np.stack([np.searchsorted(v[c == k], cand, side="left") for k in range(3)])
    n_strong = int((c == 2).sum())
    f1 = below[0] - below[1]  # light below c1 minus medium below c1
    f2 = below[1] - below[2]  # medium below c2 minus strong below c2
    total = np.maximum.accumulate(f1) + f2  # best c1 <= c2, for each c2
    best_val = int(total.max())
    best_j = np.flatnonzero(total == best_val)
    i2 = int(best_j[len(best_j) // 2])  # the middle of the equally good c2
    best_i = np.flatnonzero(f1[: i2 + 1] == f1[: i2 + 1].max())
    i1 = int(best_i[len(best_i) // 2])
    return float(cand[i1]), float(cand[i2]), best_val + n_strong


def circular_mean_deg(angles: Sequence[float]) -> float:
    """Mean direction (deg, [0, 360)) of angles: 350° and 10° average to 0°."""
    a = np.radians(np.asarray(angles, dtype=float))
    m = math.degrees(math.atan2(np.sin(a).mean(), np.cos(a).mean())) % 360.0
    return 0.0 if m >= 360.0 else m


def fit_thresholds(
    features: Sequence[tuple[Direction | str, Strength | str, float, float]],
    base: DetectorThresholds | None = None,
    per_direction: bool = True,
    min_per_direction: int = 9,
) -> DetectorThresholds:
    """Strength cuts and direction centres from labelled pushes.

    ``features`` holds (true side, true strength, peak magnitude, detected angle deg)
    per push, e.g. the thesis's 150 pushes per state.  Direction centres are the
    circular mean of the detected angles per side (nearest centre wins, so the
    sectors' borders fall halfway between neighbours); strength cuts are the
    accuracy-maximising 1-D split (:func:`optimal_cuts`) of the peaks, per side when
    ``per_direction`` and that side has ``min_per_direction`` pushes, else pooled.
    Everything else is kept from ``base``.
    """
    base = base or DetectorThresholds()
    if len(features) == 0:
        raise ParameterError("no labelled pushes to fit thresholds from")
    dirs = [_as_direction(f[0]) for f in features]
    strengths = [STRENGTHS.index(_as_strength(f[1])) for f in features]
    peaks = np.array([float(f[2]) for f in features])
    angles = np.array([float(f[3]) for f in features])
    if not (np.all(np.isfinite(peaks)) and np.all(np.isfinite(angles))):
        raise ParameterError("labelled pushes contain non-finite peaks or angles")
    centers = dict(base.direction_centers_deg)
    for d in Direction:
        sel = [i for i, x in enumerate(dirs) if x is d]
        if sel:
            centers[d.label] = round(circular_mean_deg(angles[sel]), 6)
    pooled = optimal_cuts(peaks, strengths)[:2]
    cuts = dict(base.strength_cuts)
    for d in Direction:
        sel = [i for i, x in enumerate(dirs) if x is d]
        if per_direction and len(sel) >= min_per_direction:
            c1, c2, _ = optimal_cuts(peaks[sel], [strengths[i] for i in sel])
            cuts[d.label] = (c1, c2)
        else:
            cuts[d.label] = pooled
    return replace(
        base,
        strength_cuts=cuts,
        direction_centers_deg=centers,
        source="fit",
        n_pushes=len(features),
    )


# --------------------------------------------------------------------------- confusion

STATE_LABELS: tuple[str, ...] = tuple(s.name for s in State.all())  # the 14 states
CONDITION_LABELS: tuple[str, ...] = STATE_LABELS[2:]  # the 12 push conditions


def _label(x: State | str | None) -> str:
    if x is None:
        return "stable"
    if isinstance(x, State):
        return x.name
    return str(x)


@dataclass(frozen=True, eq=False)
class Confusion:
    """A confusion table: rows are true labels, columns predicted."""

    labels: tuple[str, ...]
    matrix: np.ndarray  # (n, n) int counts

    @property
    def total(self) -> int:
        return int(self.matrix.sum())

    @property
    def accuracy(self) -> float:
        """Fraction on the diagonal (NaN when empty)."""
        return float(np.trace(self.matrix) / self.total) if self.total else math.nan

    def recall(self) -> dict[str, float]:
        """Per true label: the fraction classified right (NaN for labels never seen)."""
        rows = self.matrix.sum(axis=1)
        return {
            lab: (float(self.matrix[i, i] / rows[i]) if rows[i] else math.nan)
            for i, lab in enumerate(self.labels)
        }

    def accuracy_by(self, part: str) -> float:
        """Accuracy of the direction ("direction") or strength ("strength") part alone."""
        if part not in ("direction", "strength"):
            raise ParameterError(f"unknown part '{part}' (choose one of: direction, strength)")
        idx = 0 if part == "direction" else 1
        ok = n = 0
        for i, ti in enumerate(self.labels):
            for j, pj in enumerate(self.labels):
                cnt = int(self.matrix[i, j])
                if not cnt:
                    continue
                n += cnt
                tp, pp = ti.split("-"), pj.split("-")
                if len(tp) == 2 and len(pp) == 2:
                    ok += cnt * (tp[idx] == pp[idx])
                else:
                    ok += cnt * (ti == pj)
        return ok / n if n else math.nan

    def to_dict(self) -> dict[str, Any]:
        return {
            "labels": list(self.labels),
            "matrix": self.matrix.tolist(),
            "total": self.total,
            "accuracy": self.accuracy,
            "direction_accuracy": self.accuracy_by("direction"),
            "strength_accuracy": self.accuracy_by("strength"),
            "recall": self.recall(),
        }


def confusion(
    true: Sequence[State | str],
    predicted: Sequence[State | str | None],
    labels: Sequence[str] | None = None,
) -> Confusion:
    """Count (true, predicted) pairs; ``None`` predictions (missed pushes) count as stable.

    ``labels`` defaults to the 14 states; pass :data:`CONDITION_LABELS` for the 12 push
    conditions (then a missed push needs a "stable" column: it is added if seen).
    """
    if len(true) != len(predicted):
        raise ParameterError(f"{len(true)} true labels but {len(predicted)} predictions")
    t = [_label(x) for x in true]
    p = [_label(x) for x in predicted]
    labs = list(labels) if labels is not None else list(STATE_LABELS)
    for x in t + p:
        if x not in labs:
            if labels is not None and x == "stable":
                labs.append(x)
            else:
                raise ParameterError(
                    f"label '{x}' is not one of the states (choose one of: {', '.join(labs)})"
                )
    index = {lab: i for i, lab in enumerate(labs)}
    m = np.zeros((len(labs), len(labs)), dtype=int)
    for a, b in zip(t, p, strict=True):
        m[index[a], index[b]] += 1
    return Confusion(tuple(labs), m)
