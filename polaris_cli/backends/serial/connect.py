"""The serial backend from a user's flags, with robot.toml's ``[serial]`` as defaults.

Every serial command (walk, push, eval, calibrate-imu) opens the robot through
:func:`serial_backend`, so a robot folder can say how its robot is wired (protocol,
baud, IMU) and the flags only say what differs.
"""

from __future__ import annotations

import os
from dataclasses import replace
from typing import Any

from polaris_cli.backends.serial.backend import SafetyConfig, SerialBackend
from polaris_cli.backends.serial.imu import make_imu
from polaris_cli.errors import ConfigError, ParameterError
from polaris_cli.robot import RobotSpec

#: what the serial flags mean when neither the user nor robot.toml's [serial] says
SERIAL_DEFAULTS: dict[str, Any] = {"port": None, "baud": 2_000_000, "protocol": 1.0,
                                   "imu": "none", "imu_port": None}
_SERIAL_TYPES = {"port": str, "baud": int, "protocol": (int, float), "imu": str,
                 "imu_port": str}


def serial_defaults(robot: RobotSpec) -> dict[str, Any]:
    """robot.toml's optional ``[serial]`` table (port, baud, protocol, imu, imu_port),
    checked: a robot folder says how its robot is wired, flags override it."""
    import tomllib

    path = robot.root / "robot.toml"
    try:
        table = tomllib.loads(path.read_text()).get("serial", {})
    except (OSError, tomllib.TOMLDecodeError):
        return {}  # load_robot read this file a moment ago; nothing to add
    out: dict[str, Any] = {}
    for key, value in table.items():
        kind = _SERIAL_TYPES.get(key)
        if kind is None:
            raise ConfigError(path, "serial", f"unknown key '{key}'",
                              f"use {', '.join(_SERIAL_TYPES)}")
        if not isinstance(value, kind) or isinstance(value, bool):
            want = "a number" if key in ("baud", "protocol") else "a string"
            raise ConfigError(path, "serial", f"{key} = {value!r} has the wrong type",
                              f"write {key} as {want}")
        out[key] = value
    if "protocol" in out and float(out["protocol"]) not in (1.0, 2.0):
        raise ConfigError(path, "serial", f"protocol = {out['protocol']}", "use 1 or 2")
    return out


def serial_backend(robot: RobotSpec, serial: dict[str, Any], need_imu: bool = False) -> Any:
    """A SerialBackend from the user's flags (``port``, ``baud``, ``protocol``, ``imu``,
    ``imu_port``; None: not given); robot.toml's ``[serial]`` gives the defaults."""

    given = {**SERIAL_DEFAULTS, **serial_defaults(robot),
             **{k: v for k, v in serial.items() if v is not None}}
    imu = make_imu(str(given["imu"]), given["imu_port"])
    if need_imu and imu is None:
        raise ParameterError("push trials on the serial backend need the IMU: add --imu "
                             "mpu6050 --imu-port PORT (or --imu phidget)")
    safety = SafetyConfig()
    silence = os.environ.get("POLARIS_IMU_SILENCE_MS")
    if silence:  # emulation on a shared or virtual machine (see emulated/operator.py)
        safety = replace(safety, imu_silence_s=float(silence) / 1000.0)
    silence = os.environ.get("POLARIS_SERVO_SILENCE_MS")
    if silence:  # the same for servo replies (the tests' emulated bus, tests/backends/serial)
        safety = replace(safety, max_silence_s=float(silence) / 1000.0)
    return SerialBackend(port=given["port"], baud=int(given["baud"]),
                         protocol=float(given["protocol"]), imu=imu, safety=safety)
