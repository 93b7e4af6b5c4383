"""IMU models as data: one TOML file per IMU, resolved by name through the registry.

A file looks like ``polaris_cli/data/imus/mpu6050.toml``::

    [imu]
    name = "mpu6050"
    description = "..."
    source = "the datasheet the numbers come from"
    sample_rate_hz = 1000.0

    [accel]                          # per axis: a number, or [x, y, z]
    noise_density_ug_rthz = 400      # with bandwidth_hz: σ = density · √bandwidth
    bandwidth_hz = 94.0              # (or noise_ug: σ per sample directly)
    bias_range_mg = [50, 50, 80]     # ± zero-offset spread from unit to unit
    full_scale_g = 2                 # optional: readings saturate here

    [gyro]
    noise_density_deg_s_rthz = 0.005 # (or noise_deg_s)
    bandwidth_hz = 98.0
    bias_range_deg_s = 20.0
    full_scale_deg_s = 250

Names resolve through the plugin registry's ``imu`` kind: the core's built-in plugin
(backends/builtin.py) registers the shipped files, and a team's plugin adds an IMU by
shipping a file (``registry.add_imu("icm42688", path)``).  This module reads the files
into SI numbers; :func:`polaris_cli.imu_noise.noise_preset` makes the
:class:`~polaris_cli.imu_noise.ImuNoiseModel` and the simulators take the full scale from
:func:`full_scale`.  It imports nothing but the registry, so robot.toml's loader can
check ``[imu] model`` at load time.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any

from polaris_cli.errors import ConfigError, UnknownNameError
from polaris_cli.plugins import kind_files
from polaris_cli.types import G0

#: the IMU files that ship with Polaris (the built-in plugin registers them)
DATA = Path(__file__).parent / "data" / "imus"
#: names the simulators accept for a noiseless IMU (no file behind them)
IDEAL_NAMES = ("ideal", "none")
MICRO_G = 1e-6 * G0
DEG = math.pi / 180.0

Vec3 = tuple[float, float, float]


@dataclass(frozen=True)
class ImuFile:
    """One IMU file read into SI units: the :class:`~polaris_cli.imu_noise.ImuNoiseModel`
    fields (``noise``) and the full scale (m/s², rad/s; None: no saturation)."""

    name: str
    path: Path
    noise: dict[str, Any]
    full_scale: tuple[float, float] | None
    description: str = ""


def _fix(path: Path, key: str, problem: str, fix: str) -> ConfigError:
    return ConfigError(path, key, problem, fix)


def _num(path: Path, key: str, value: Any, positive: bool = False) -> float:
    if value is None:
        raise _fix(path, key, "missing value", f"set {key.rsplit('.', 1)[-1]} = <number>")
    if isinstance(value, bool) or not isinstance(value, int | float) \
            or not math.isfinite(value) or value < 0 or (positive and value == 0):
        raise _fix(path, key, f"{value!r} is not a number {'> 0' if positive else '>= 0'}",
                   f"set {key.rsplit('.', 1)[-1]} = <number>")
    return value


def _axes(path: Path, key: str, value: Any) -> tuple[Any, Any, Any]:
    """x, y, z of a scalar (the same on every axis) or a 3-list, as given."""
    if isinstance(value, list):
        if len(value) != 3:
            raise _fix(path, key, f"{value!r} has {len(value)} values",
                       "give one number or [x, y, z]")
        return tuple(_num(path, key, v) for v in value)  # type: ignore[return-value]
    v = _num(path, key, value)
    return (v, v, v)


def _sigma(path: Path, sec: dict[str, Any], sensor: str, unit: str, scale: float,
           density_key: str) -> Vec3:
    """1σ per sample (SI): ``noise_<unit>`` directly, or density · √bandwidth."""
    if f"noise_{unit}" in sec:
        return tuple(v * scale for v in _axes(path, f"{sensor}.noise_{unit}",
                                               sec[f"noise_{unit}"]))  # type: ignore
    if density_key in sec:
        bw = _num(path, f"{sensor}.bandwidth_hz", sec.get("bandwidth_hz"), positive=True)
        d = _axes(path, f"{sensor}.{density_key}", sec[density_key])
        return tuple(x * scale * math.sqrt(bw) for x in d)  # type: ignore[return-value]
    raise _fix(path, sensor, "no noise figure",
               f"set noise_{unit} (σ per sample) or {density_key} with bandwidth_hz")


@lru_cache(maxsize=64)
def _parse(path_str: str, mtime_ns: int) -> ImuFile:
    path = Path(path_str)
    try:
        raw = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(path, None, f"malformed TOML ({exc})", "fix the file's syntax") from None
    head, acc, gyro = raw.get("imu"), raw.get("accel"), raw.get("gyro")
    for key, tbl in (("imu", head), ("accel", acc), ("gyro", gyro)):
        if not isinstance(tbl, dict):
            raise _fix(path, key, f"missing [{key}] table",
                       "see polaris_cli/data/imus/mpu6050.toml")
    assert isinstance(head, dict) and isinstance(acc, dict) and isinstance(gyro, dict)
    name = head.get("name", path.stem)
    if not isinstance(name, str) or not name or name in IDEAL_NAMES:
        raise _fix(path, "imu.name", f"{name!r} is not a usable name", 'set name = "..."')
    rate = _num(path, "imu.sample_rate_hz", head.get("sample_rate_hz"), positive=True)
    noise = {
        "name": name,
        "sample_rate": float(rate),
        "acc_noise": _sigma(path, acc, "accel", "ug", MICRO_G, "noise_density_ug_rthz"),
        "gyro_noise": _sigma(path, gyro, "gyro", "deg_s", DEG, "noise_density_deg_s_rthz"),
        # (mg · 1e3) · MICRO_G: exactly the µg figure's product
        "acc_bias_range": tuple(v * 1e3 * MICRO_G for v in _axes(
            path, "accel.bias_range_mg", acc.get("bias_range_mg", 0))),
        "gyro_bias_range": tuple(v * DEG for v in _axes(
            path, "gyro.bias_range_deg_s", gyro.get("bias_range_deg_s", 0))),
        "source": str(head.get("source", "")),
    }
    fs_a, fs_g = acc.get("full_scale_g"), gyro.get("full_scale_deg_s")
    if (fs_a is None) != (fs_g is None):
        raise _fix(path, "accel.full_scale_g" if fs_a is None else "gyro.full_scale_deg_s",
                   "full scale given for one sensor only", "give both full scales, or neither")
    full_scale = None if fs_a is None else (
        _num(path, "accel.full_scale_g", fs_a, positive=True) * G0,
        math.radians(_num(path, "gyro.full_scale_deg_s", fs_g, positive=True)))
    return ImuFile(name, path, noise, full_scale, str(head.get("description", "")))


def read_imu_file(path: Path | str, name: str | None = None) -> ImuFile:
    """IMU file ``path`` in SI units (cached until the file changes); ``name``, the name
    it is registered under, must be the file's own ``[imu] name``."""
    path = Path(path)
    try:
        mtime = path.stat().st_mtime_ns
    except OSError:
        raise ConfigError(path, None, "IMU file not found",
                          "register an existing .toml file (registry.add_imu)") from None
    f = _parse(str(path), mtime)
    if name is not None and name != f.name:
        raise ConfigError(path, "imu.name", f"the file names itself '{f.name}' but is "
                          f"registered as '{name}'",
                          f'register it as "{f.name}" or set name = "{name}"')
    return f


def shipped_imus() -> dict[str, Path]:
    """IMU name -> file, for the files in ``polaris_cli/data/imus``."""
    return {read_imu_file(p).name: p for p in sorted(DATA.glob("*.toml"))}


def imu_files() -> dict[str, Path]:
    """Every IMU model name and its file: the registry's ``imu`` kind, and the shipped
    files where nothing registered them (a source tree run without entry points)."""

    return kind_files("imu", shipped_imus())


def imu_names() -> list[str]:
    """The IMU models that have a file (noise model)."""
    return sorted(imu_files())


def imu_model_names() -> list[str]:
    """Every name robot.toml ``[imu] model`` and ``--imu-model`` take: the IMU models
    and the noiseless ``ideal`` (alias ``none``)."""
    return sorted({*imu_files(), *IDEAL_NAMES})


def imu_file(name: str) -> ImuFile:
    """The IMU file registered as ``name``; an unknown name lists the known ones."""
    files = imu_files()
    if name not in files:
        raise UnknownNameError("IMU model", name, files)
    return read_imu_file(files[name], name)


def full_scale(name: str) -> tuple[float, float] | None:
    """(accel m/s², gyro rad/s) where IMU ``name``'s readings saturate; None: never."""
    return imu_file(name).full_scale
