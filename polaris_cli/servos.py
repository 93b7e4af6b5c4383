"""Servo models the toolchain knows: the datasheet figures the simulator and safety use.

Robotis e-manual, MX series (SPEC.md): stall torque and no-load speed at 12 V and
14.8 V, mass.  A robot.toml names one of these per joint; an unknown name is a user
error that lists the known ones.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from polaris_cli.errors import ParameterError

if TYPE_CHECKING:
    from polaris_cli.robot import RobotSpec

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


# --------------------------------------------------------------------------- simulation
# The servo model the physics backends (backends/pybullet.py, backends/mujoco.py) drive
# every joint with; the derivation and its sources are in backends/pybullet.py's docstring.

#: Reflected rotor inertia (armature, kg·m²) per servo model: N² · I_rotor.  Robotis
#: does not publish rotor inertias; these scale the 0.045 kg·m² that MuJoCo Menagerie's
#: Robotis OP3 model uses for the XM430 (353:1) by the gear ratio squared: MX-106 225:1,
#: MX-64 200:1, MX-28 193:1.  An estimate (uncertain by a factor of 2-4), and it
#: dominates the leg joints' inertia.  Sensitivity, measured (pybullet): with a quarter
#: of it the walk at step-x 3 cm covers 1.96 m in 20 s instead of 1.57 m, neither falls,
#: and the in-place walk on turf holds as well; the servo law stays stable at 500 Hz.
ARMATURE = {"MX-106": 0.045 * (225 / 353) ** 2, "MX-64": 0.045 * (200 / 353) ** 2,
            "MX-28": 0.045 * (193 / 353) ** 2}
TICKS_PER_RAD = 4096.0 / (2.0 * math.pi)
PWM_MAX = 885.0  # MX(2.0) PWM limit (100 % duty)
P_GAIN_DEFAULT = 850.0  # MX-106(2.0) factory Position P Gain (addr 84)


def servo_gains(stall_torque: float, p_gain: float, d_gain: float = 0.0) -> tuple[float, float]:
    """(stiffness N·m/rad, D-term N·m·s/rad) of an MX(2.0) position loop.

    Robotis e-manual (MX-106(2.0) control table): ``KPP = Position_P_Gain / 128`` and
    ``KPD = Position_D_Gain / 16`` PWM counts per encoder pulse of error (per pulse/ms
    for D, our reading), PWM limit 885 = 100 % duty.  Duty times stall torque gives
    ``stiffness = τ_stall · (P/128) · ticks_per_rad / 885``.  Back-EMF damping
    ``τ_stall/ω₀`` comes on top, in the motor model.
    """
    kp = stall_torque * (p_gain / 128.0) * TICKS_PER_RAD / PWM_MAX
    kd = stall_torque * (d_gain / 16.0) * TICKS_PER_RAD / PWM_MAX * 1e-3
    return kp, kd


class ServoBank:
    """The servo model of every joint of one robot, one row per joint (joint order).

    ``u = clip(K/τ_stall · (q* − q), ±1)``; ``τ = τ_stall (u − q̇/ω₀) − K_D q̇``,
    clipped to ``±τ_stall · max(0, 1 − |q̇|/ω₀)`` (:meth:`ServoModel.torque_limit`).
    Both physics backends call :meth:`torque_into` at every physics sub-step, so they
    drive their joints with the same numbers for the same state.
    """

    def __init__(self, robot: RobotSpec, p_gain: float, d_gain: float = 0.0,
                 torque_scale: tuple[float, ...] | None = None) -> None:
        kp, kd, stall, w0 = [], [], [], []
        for i, j in enumerate(robot.joints):
            m = robot.servo_models[j.servo_model]
            ts = torque_scale
            tau = m.stall_torque * (ts[i] if ts is not None and i < len(ts) else 1.0)
            a, b = servo_gains(tau, p_gain, d_gain)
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
