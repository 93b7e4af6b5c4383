"""Servo models the toolchain knows: the datasheet figures the simulator and safety use.

Robotis e-manual, MX series (SPEC.md): stall torque and no-load speed at 12 V and
14.8 V, mass.  A robot.toml names one of these per joint; an unknown name is a user
error that lists the known ones.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from polaris_cli.errors import ParameterError

RPM = 2.0 * math.pi / 60.0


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

    def torque_limit(self, omega: float) -> float:
        """The most torque the servo can give at joint speed ``omega`` (rad/s)."""
        return max(0.0, self.stall_torque * (1.0 - abs(omega) / self.no_load_speed))


#: (stall N*m, no-load rpm) by voltage, and mass (kg)
_DATASHEET: dict[str, tuple[dict[float, tuple[float, float]], float]] = {
    "MX-106": ({12.0: (8.4, 45.0), 14.8: (10.0, 55.0)}, 0.153),
    "MX-64": ({12.0: (6.0, 63.0), 14.8: (7.3, 78.0)}, 0.126),
    "MX-28": ({12.0: (2.5, 55.0), 14.8: (3.1, 67.0)}, 0.072),
}

KNOWN_SERVOS = tuple(_DATASHEET)


def servo_model(name: str, voltage: float = 14.8) -> ServoModel:
    """The datasheet model of servo ``name`` at the nearest tabulated voltage."""
    if name not in _DATASHEET:
        raise ParameterError(
            f"unknown servo model '{name}' (choose one of: {', '.join(KNOWN_SERVOS)})"
        )
    by_voltage, mass = _DATASHEET[name]
    v = min(by_voltage, key=lambda k: abs(k - voltage))
    stall, rpm = by_voltage[v]
    return ServoModel(name, stall, rpm * RPM, mass, v)
