"""IMU calibration: the calibration file, the stationary fit, threshold fitting, confusion.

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
(``polaris calibrate-imu`` writes it; calibration.py holds the procedures).  The noise
models the simulators add are in :mod:`polaris_cli.imu_noise`, the detectors that read
a calibration in :mod:`polaris_cli.detectors`.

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
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from polaris_cli.errors import ConfigError, ParameterError
from polaris_cli.imu_noise import ImuNoiseModel
from polaris_cli.output import write_atomic
from polaris_cli.push import pendulum_force, robot_mass, robot_pendulum
from polaris_cli.types import (
    G0,
    Direction,
    ImuSample,
    State,
    Strength,
)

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
