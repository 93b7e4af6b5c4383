"""Servo models as data: the datasheet figures the simulator and safety use.

Each servo model is one TOML file, ``polaris_cli/data/servos/<model>.toml``: its
``[datasheet]`` table (stall torque and no-load speed per supply voltage, mass, gear
ratio, armature, encoder resolution, PWM limit, factory Position P gain, backlash) next
to its Dynamixel control tables (``[protocol1]``, ``[protocol2]``, read by
backends/serial/control_table.py).  Names resolve through the plugin registry's
``servo`` kind: the core's built-in plugin (backends/builtin.py) registers the shipped
files, and a team's plugin adds a model by shipping a file of its own
(``registry.add_servo("XH430-W350", path)``).  A robot.toml names one model per joint;
an unknown name is a user error that lists the known ones.

The shipped figures: Robotis e-manual (MX series, SPEC.md; X series, docs/en/dxl/x/).
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from polaris_cli.errors import ConfigError, UnknownNameError
from polaris_cli.plugins import kind_files

if TYPE_CHECKING:
    from polaris_cli.robot import RobotSpec

RPM = 2.0 * math.pi / 60.0
#: the servo files that ship with Polaris (the built-in plugin registers them)
DATA = Path(__file__).parent / "data" / "servos"


@dataclass(frozen=True)
class ServoModel:
    """One servo at one supply voltage.  Torque falls linearly with speed to zero at
    ``no_load_speed``: tau <= stall_torque * (1 - |omega| / no_load_speed)."""

    name: str
    stall_torque: float  # N*m
    no_load_speed: float  # rad/s
    mass: float  # kg
    voltage: float  # V
    backlash: float = math.radians(0.33)
    resolution: float = 2.0 * math.pi / 4096  # 12-bit contactless encoder
    gear_ratio: float = 0.0
    armature: float = 0.0  # kg*m^2, reflected rotor inertia
    pwm_max: float = 885.0  # PWM register value at 100 % duty
    p_gain_default: float = 850.0  # factory Position P Gain
    d_gain_default: float = 0.0  # factory Position D Gain
    ticks_per_rev: int = 4096

    def torque_limit(self, omega: float) -> float:
        """The most torque the servo can give at joint speed ``omega`` (rad/s)."""
        return max(0.0, self.stall_torque * (1.0 - abs(omega) / self.no_load_speed))


@dataclass(frozen=True)
class ServoDatasheet:
    """A servo file's ``[datasheet]``: every voltage it is rated at."""

    name: str
    path: Path
    ratings: tuple[tuple[float, float, float], ...]  # (V, stall N*m, no-load rpm)
    mass: float  # kg
    gear_ratio: float
    armature: float  # kg*m^2
    ticks_per_rev: int
    pwm_max: float
    p_gain_default: float
    backlash: float  # rad
    protocols: tuple[float, ...]  # the protocols the file has a control table for
    description: str = ""
    d_gain_default: float = 0.0  # factory Position D Gain

    def at(self, voltage: float) -> ServoModel:
        """The model at the tabulated voltage nearest ``voltage``."""
        v, stall, rpm = min(self.ratings, key=lambda r: abs(r[0] - voltage))
        return ServoModel(self.name, stall, rpm * RPM, self.mass, v,
                          backlash=self.backlash, resolution=2.0 * math.pi / self.ticks_per_rev,
                          gear_ratio=self.gear_ratio, armature=self.armature,
                          pwm_max=self.pwm_max, p_gain_default=self.p_gain_default,
                          d_gain_default=self.d_gain_default, ticks_per_rev=self.ticks_per_rev)


#: armature when a file gives none: MuJoCo Menagerie's OP3 XM430 figure scaled by N^2
REFERENCE_ARMATURE, REFERENCE_GEAR_RATIO = 0.045, 353


def armature_estimate(gear_ratio: float) -> float:
    """Reflected rotor inertia (kg·m²) by the rule every shipped file follows:
    0.045 · (N / 353)², MuJoCo Menagerie's Robotis OP3 XM430 (353:1) figure scaled by
    the gear ratio squared (Robotis publishes no rotor inertias)."""
    return REFERENCE_ARMATURE * (gear_ratio / REFERENCE_GEAR_RATIO) ** 2


def _number(path: Path, tbl: dict[str, Any], key: str, default: float | None = None,
            positive: bool = True, where: str = "datasheet") -> float:
    value = tbl.get(key, default)
    if isinstance(value, bool) or not isinstance(value, int | float) \
            or not math.isfinite(value) or (positive and value <= 0) or value < 0:
        raise ConfigError(path, f"{where}.{key}",
                          "missing value" if value is None else f"{value!r} is not a number "
                          + ("> 0" if positive else ">= 0"),
                          f"set {key} = <number> (see polaris_cli/data/servos/mx28.toml)")
    return value


@lru_cache(maxsize=64)
def _parse(path: str, mtime_ns: int) -> dict[str, Any]:
    try:
        return tomllib.loads(Path(path).read_text())
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(path, None, f"malformed TOML ({exc})", "fix the file's syntax") from None


def read_servo_toml(path: Path | str) -> dict[str, Any]:
    """The parsed servo file (cached until the file changes)."""
    path = Path(path)
    try:
        mtime = path.stat().st_mtime_ns
    except OSError:
        raise ConfigError(path, None, "servo file not found",
                          "register an existing .toml file (registry.add_servo)") from None
    return _parse(str(path), mtime)


def file_model_name(path: Path | str) -> str:
    """The ``model = "..."`` a servo file names itself by."""
    name = read_servo_toml(path).get("model")
    if not isinstance(name, str) or not name:
        raise ConfigError(path, "model", f"{name!r} is not a name", 'set model = "..." at the top')
    return name


def read_datasheet(path: Path | str, name: str | None = None) -> ServoDatasheet:
    """The ``[datasheet]`` of servo file ``path`` (cached until the file changes); errors
    name the file and the key.  ``name``: the name it is registered under, which must be
    the file's own ``model``."""
    path = Path(path)
    read_servo_toml(path)  # file-not-found first
    return _datasheet(str(path), path.stat().st_mtime_ns, name)


@lru_cache(maxsize=64)
def _datasheet(path_str: str, mtime_ns: int, name: str | None) -> ServoDatasheet:
    path = Path(path_str)
    raw = _parse(path_str, mtime_ns)
    model = file_model_name(path)
    if name is not None and name != model:
        raise ConfigError(path, "model", f"the file names itself '{model}' but is registered "
                          f"as '{name}'", f'register it as "{model}" or set model = "{name}"')
    ds = raw.get("datasheet")
    if not isinstance(ds, dict):
        raise ConfigError(path, "datasheet", "missing [datasheet] table",
                          "add one (see polaris_cli/data/servos/mx28.toml)")
    rows = ds.get("ratings")
    if not isinstance(rows, list) or not rows:
        raise ConfigError(path, "datasheet.ratings", "no ratings",
                          "list { voltage_v, stall_torque_nm, no_load_speed_rpm } per voltage")
    ratings = []
    for i, row in enumerate(rows):
        if not isinstance(row, dict):
            raise ConfigError(path, f"datasheet.ratings[{i}]", "not a table",
                              "write { voltage_v = 12.0, stall_torque_nm = ..., "
                              "no_load_speed_rpm = ... }")
        ratings.append(tuple(_number(path, row, k, where=f"datasheet.ratings[{i}]") for k in
                             ("voltage_v", "stall_torque_nm", "no_load_speed_rpm")))
    gear = _number(path, ds, "gear_ratio")
    ticks = ds.get("ticks_per_rev", 4096)
    if isinstance(ticks, bool) or not isinstance(ticks, int) or ticks <= 0:
        raise ConfigError(path, "datasheet.ticks_per_rev", f"{ticks!r} is not a count",
                          "set ticks_per_rev = <integer>, e.g. 4096")
    armature = ds.get("armature_kg_m2")
    return ServoDatasheet(
        name=model, path=path, ratings=tuple(ratings),  # type: ignore[arg-type]
        mass=_number(path, ds, "mass_kg"), gear_ratio=gear,
        armature=armature_estimate(gear) if armature is None
        else _number(path, ds, "armature_kg_m2", positive=False),
        ticks_per_rev=ticks, pwm_max=float(_number(path, ds, "pwm_max", 885)),
        p_gain_default=float(_number(path, ds, "position_p_gain", 850)),
        d_gain_default=float(_number(path, ds, "position_d_gain", 0, positive=False)),
        backlash=math.radians(_number(path, ds, "backlash_deg", 0.0, positive=False)),
        protocols=tuple(p for p in (1.0, 2.0) if f"protocol{int(p)}" in raw),
        description=str(ds.get("description", "")),
    )


def shipped_servos() -> dict[str, Path]:
    """Model name -> file, for the files in ``polaris_cli/data/servos``."""
    return {file_model_name(p): p for p in sorted(DATA.glob("*.toml"))}


def servo_files() -> dict[str, Path]:
    """Every servo model name and its file: the registry's ``servo`` kind (the built-in
    plugin registers the shipped files; a team's plugin adds its own), and the shipped
    files where nothing registered them (a source tree run without entry points)."""

    return kind_files("servo", shipped_servos())


def servo_names() -> list[str]:
    """Every servo model name a robot.toml may use."""
    return sorted(servo_files())


def servo_file(name: str) -> Path:
    """The TOML file of servo model ``name``; an unknown name lists the known ones."""
    files = servo_files()
    if name not in files:
        raise UnknownNameError("servo model", name, files)
    return files[name]


def datasheet(name: str) -> ServoDatasheet:
    """The datasheet of servo model ``name``."""
    return read_datasheet(servo_file(name), name)


def servo_model(name: str, voltage: float = 14.8) -> ServoModel:
    """The datasheet model of servo ``name`` at the nearest tabulated voltage."""
    return datasheet(name).at(voltage)


# --------------------------------------------------------------------------- simulation
# The servo model the physics backends (backends/pybullet.py, backends/mujoco.py) drive
# every joint with; the derivation and its sources are in backends/pybullet.py's docstring.


class _Armature(Mapping[str, float]):
    """servo model name -> armature (kg·m²), read from the servo files."""

    def __getitem__(self, name: str) -> float:
        try:
            return datasheet(name).armature
        except UnknownNameError:
            raise KeyError(name) from None

    def __iter__(self) -> Iterator[str]:
        return iter(servo_names())

    def __len__(self) -> int:
        return len(servo_files())

    def __repr__(self) -> str:
        return repr(dict(self))


#: Reflected rotor inertia (armature, kg·m²) per servo model: N² · I_rotor, each file's
#: ``armature_kg_m2``.  Robotis does not publish rotor inertias; the shipped files scale
#: the 0.045 kg·m² that MuJoCo Menagerie's Robotis OP3 model uses for the XM430 (353:1)
#: by the gear ratio squared (:func:`armature_estimate`): MX-106 225:1, MX-64 200:1,
#: MX-28 193:1.  An estimate (uncertain by a factor of 2-4), and it dominates the leg
#: joints' inertia.  Sensitivity, measured (pybullet): with a quarter of it the walk at
#: step-x 3 cm covers 1.96 m in 20 s instead of 1.57 m, neither falls, and the in-place
#: walk on turf holds as well; the servo law stays stable at 500 Hz.
ARMATURE: Mapping[str, float] = _Armature()

#: The MX(2.0) figures the backends default to (MX-106's file): encoder ticks per
#: radian, the PWM limit (100 % duty) and the factory Position P Gain (addr 84).  Each
#: model's own are in its :class:`ServoModel`.
_MX106 = read_datasheet(DATA / "mx106.toml")
TICKS_PER_RAD = _MX106.ticks_per_rev / (2.0 * math.pi)
PWM_MAX = _MX106.pwm_max
P_GAIN_DEFAULT = _MX106.p_gain_default


def servo_gains(stall_torque: float, p_gain: float, d_gain: float = 0.0, *,
                ticks_per_rad: float = TICKS_PER_RAD,
                pwm_max: float = PWM_MAX) -> tuple[float, float]:
    """(stiffness N·m/rad, D-term N·m·s/rad) of an MX(2.0) or X position loop.

    Robotis e-manual (MX-106(2.0) control table): ``KPP = Position_P_Gain / 128`` and
    ``KPD = Position_D_Gain / 16`` PWM counts per encoder pulse of error (per pulse/ms
    for D, our reading), PWM limit 885 = 100 % duty.  Duty times stall torque gives
    ``stiffness = τ_stall · (P/128) · ticks_per_rad / 885``.  Back-EMF damping
    ``τ_stall/ω₀`` comes on top, in the motor model.
    """
    kp = stall_torque * (p_gain / 128.0) * ticks_per_rad / pwm_max
    kd = stall_torque * (d_gain / 16.0) * ticks_per_rad / pwm_max * 1e-3
    return kp, kd


class ServoBank:
    """The servo model of every joint of one robot, one row per joint (joint order).

    ``u = clip(K/τ_stall · (q* − q), ±1)``; ``τ = τ_stall (u − q̇/ω₀) − K_D q̇``,
    clipped to ``±τ_stall · max(0, 1 − |q̇|/ω₀)`` (:meth:`ServoModel.torque_limit`).
    Both physics backends call :meth:`torque_into` at every physics sub-step, so they
    drive their joints with the same numbers for the same state.
    """

    def __init__(self, robot: RobotSpec, p_gain: float | None = None,
                 d_gain: float | None = None,
                 torque_scale: tuple[float, ...] | None = None) -> None:
        """``p_gain`` / ``d_gain``: one register value for every joint (None: each
        joint's own, robot.toml ``[servo_gains]``)."""
        kp, kd, stall, w0 = [], [], [], []
        self.p_gains, self.d_gains = robot.position_gains(p_gain, d_gain)
        for i, j in enumerate(robot.joints):
            m = robot.servo_models[j.servo_model]
            ts = torque_scale
            tau = m.stall_torque * (ts[i] if ts is not None and i < len(ts) else 1.0)
            a, b = servo_gains(tau, float(self.p_gains[i]), float(self.d_gains[i]),
                               ticks_per_rad=m.ticks_per_rev / (2.0 * math.pi),
                               pwm_max=m.pwm_max)
            kp.append(a)
            kd.append(b)
            stall.append(tau)
            w0.append(m.no_load_speed)
        self.kp, self.kd = np.array(kp), np.array(kd)
        self.has_kd = bool(np.any(self.kd > 0))
        self.stall, self.w0 = np.array(stall), np.array(w0)
        self.duty_gain = self.kp / self.stall  # duty per radian of error
        n = len(kp)
        self._u, self._lim, self._tmp = np.empty(n), np.empty(n), np.empty(n)

    def torque(self, goal: np.ndarray, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        """The torques (N·m) at joint state (q, dq) for goal positions ``goal``."""
        u = np.clip(self.duty_gain * (goal - q), -1.0, 1.0)
        tau = self.stall * (u - dq / self.w0) - self.kd * dq
        lim = self.stall * np.maximum(0.0, 1.0 - np.abs(dq) / self.w0)
        return np.clip(tau, -lim, lim)

    def torque_into(self, goal: np.ndarray, q: np.ndarray, dq: np.ndarray,
                    tau: np.ndarray) -> np.ndarray:
        """:meth:`torque` written into ``tau`` without allocating (the hot loop)."""
        u, lim, tmp = self._u, self._lim, self._tmp
        np.subtract(goal, q, out=u)
        u *= self.duty_gain
        np.minimum(u, 1.0, out=u)  # (np.clip is 5x slower on 20 numbers)
        np.maximum(u, -1.0, out=u)
        np.divide(dq, self.w0, out=tmp)
        np.subtract(u, tmp, out=tau)
        tau *= self.stall
        if self.has_kd:
            tau -= self.kd * dq
        np.abs(tmp, out=lim)
        np.subtract(1.0, lim, out=lim)
        np.maximum(lim, 0.0, out=lim)
        lim *= self.stall
        np.minimum(tau, lim, out=tau)
        np.negative(lim, out=lim)
        np.maximum(tau, lim, out=tau)
        return tau
