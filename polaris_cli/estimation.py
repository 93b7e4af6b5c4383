"""State estimation from the robot's own sensors: attitude, support foot, CoM, DCM.

One estimator per control loop; the feedback gait, the strategies (``obs.estimate``) and
the benchmarks read what it writes.  It never reads simulator truth: its inputs are the
joint encoders (``obs.q``), the IMU samples of the tick and the support foot the walking
engine commanded (the robot's own plan, not a measurement of contact).

Per tick:

* **Attitude** from gyro + accelerometer with x-io's Fusion AHRS (``imufusion``, a revised
  Madgwick filter with acceleration rejection), fed every IMU sample, biases removed
  with the IMU calibration when one is given.  Only roll and pitch are used: without a
  magnetometer the heading drifts, and every quantity below is expressed in the
  **level frame**: origin at the torso origin, z against gravity, x the torso's x axis
  projected on the ground.  ``R`` turns torso-frame vectors into it.
* **Soles and CoM** from Pinocchio FK of the measured joints, rotated into the level
  frame.  The frame the strategies see is anchored at the **stance sole**: ``com`` is
  the whole-body CoM relative to it.
* **CoM velocity**: a complementary filter.  The kinematic velocity (finite difference of
  the CoM relative to the stance sole) is right on average but noisy (12-bit encoders:
  0.088 deg on a 0.4 m leg is 0.6 mm, 6 cm/s at 100 Hz); the IMU's linear acceleration in
  the level frame (specific force rotated, gravity removed) is smooth but drifts.  The
  filter integrates the acceleration and pulls toward the kinematic velocity with time
  constant ``tau_vel``.  When the stance foot changes, the previous CoM is re-expressed
  relative to the new stance sole, so the difference never sees the switch.
* **DCM** ``ξ = x + ẋ/ω`` horizontally, ``ω = √(g/z)`` with ``z`` the CoM height above the
  stance sole (Englsberger et al. 2015; the instantaneous capture point of Pratt 2006).

Error against sim truth during pushes: ``benchmarks/estimation.py``.  The defaults were
chosen with it (concrete, 2.5 N·s on 4 sides x 2 phases, p95 of the push window): Fusion
gain 0.5 / 0.25 / 0.1 / 0.05 gave roll errors 1.5 / 1.1 / 0.9 / 0.85 deg (the walking sway
leaks into the accelerometer's gravity at high gain; 0.1 keeps a margin against gyro
bias); ``tau_vel`` 0.01 s (kinematics alone) / 0.02 / 0.03 / 0.05 / 0.1 s gave CoM
velocity errors 7.7 / 4.8 / 4.1 / 4.2 / 5.6 cm/s.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from polaris_cli.kinematics import Kinematics
from polaris_cli.types import G

if TYPE_CHECKING:
    from polaris_cli.robot import RobotSpec

@dataclass(frozen=True)
class Estimate:
    """One tick's estimated state (SI), level frame unless said otherwise."""

    t: float
    R: np.ndarray  # (3, 3) torso frame -> level frame (roll and pitch only)
    roll: float  # rad, + = left side up (about +x)
    pitch: float  # rad, + = forward (about +y)
    stance: str  # the foot the frame is anchored at: "left" | "right"
    soles: dict[str, np.ndarray]  # (3,) each sole relative to the torso origin
    com: np.ndarray  # (3,) CoM relative to the stance sole
    com_vel: np.ndarray  # (3,) CoM velocity
    dcm: np.ndarray  # (2,) ξ relative to the stance sole
    omega: float  # 1/s, √(g / CoM height)
    contact: tuple[bool, bool]  # (left, right) sole near the ground, from FK + attitude
    #: the gait's own plan (not a measurement): the foot of the step in progress (None
    #: standing), seconds to its touchdown, and whether it is still in double support
    swing: str | None = None
    step_left: float = 0.0
    double_support: bool = True
    #: s: the soonest the (left, right) foot could touch down if a plan named it now
    #: (``gait.earliest_touchdown``)
    soonest: tuple[float, float] = (0.0, 0.0)


def _rot_tilt(roll: float, pitch: float) -> np.ndarray:
    """R = Ry(pitch) · Rx(roll): torso -> level for a torso with no heading."""
    cr, sr, cp, sp = math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch)
    return np.array([[cp, sp * sr, sp * cr],
                     [0.0, cr, -sr],
                     [-sp, cp * sr, cp * cr]])


class StateEstimator:
    """Attitude (Fusion AHRS) + leg FK + IMU velocity fusion → CoM and DCM (see module)."""

    def __init__(self, robot: RobotSpec, calibration: Any = None, gain: float = 0.1,
                 acc_rejection_deg: float = 10.0, tau_vel: float = 0.03,
                 contact_height: float = 0.01, kinematics: Any = None) -> None:
        import imufusion


        self.robot = robot
        self.kin = kinematics if kinematics is not None else Kinematics(robot)
        self.cal = calibration
        self.tau_vel = float(tau_vel)
        self.contact_height = float(contact_height)
        s = imufusion.AhrsSettings()
        s.convention = imufusion.CONVENTION_NWU  # x forward, y left, z up (REP-103)
        s.gain = float(gain)
        s.gyroscope_range = 2000.0
        s.acceleration_rejection = float(acc_rejection_deg)
        s.magnetic_rejection = 0.0
        s.rejection_timeout = 500
        self._settings = s
        self._imufusion = imufusion
        imu_frame = robot.frames.get("imu")
        r_ti = np.eye(3)
        if imu_frame is not None:
            r_ti = np.array(self.kin.frame_pose(robot.home_q, imu_frame).rotation)
        self.R_torso_imu = r_ti  # IMU frame -> torso frame
        self._imu_rotated = not np.array_equal(r_ti, np.eye(3))
        self.reset()

    def reset(self) -> None:
        """Forget the past: the next update starts from the accelerometer's attitude."""
        self.ahrs = self._imufusion.Ahrs()
        self.ahrs.set_settings(self._settings)
        self._t_imu: float | None = None
        self._period = 0.0
        self._prev_com_t: np.ndarray | None = None  # last CoM, torso origin, level frame
        self._prev_soles: dict[str, np.ndarray] | None = None
        self._prev_t: float | None = None
        self.vel = np.zeros(3)
        self.last: Estimate | None = None

    # ------------------------------------------------------------------ attitude
    def _imu_vectors(self, smp: Any, bias: tuple[list[float], list[float]] | None
                     ) -> tuple[list[float], list[float]]:
        """(specific force, rate) of one sample in the torso frame, ``bias`` (the
        calibration's, as floats) removed, as floats.  The same arithmetic as
        ``cal.correct`` then ``R_torso_imu @``, without the sample object, numpy or the
        product when the IMU sits in the torso's axes (bit-identical)."""
        acc, gyro = smp.acc, smp.gyro
        # tolist: one call for three floats
        acc = acc.tolist() if isinstance(acc, np.ndarray) else [float(v) for v in acc]
        gyro = gyro.tolist() if isinstance(gyro, np.ndarray) else [float(v) for v in gyro]
        if bias is not None:
            (ab0, ab1, ab2), (gb0, gb1, gb2) = bias
            acc = [acc[0] - ab0, acc[1] - ab1, acc[2] - ab2]
            gyro = [gyro[0] - gb0, gyro[1] - gb1, gyro[2] - gb2]
        if self._imu_rotated:  # numpy's product (its summation order), then floats again
            acc = (self.R_torso_imu @ np.array(acc)).tolist()
            gyro = (self.R_torso_imu @ np.array(gyro)).tolist()
        return acc, gyro

    def _attitude(self, samples: Sequence[Any]) -> tuple[float, float, list[float]]:
        """Fusion fed every sample: (roll, pitch, the newest sample's specific force in
        the torso frame)."""
        ahrs = self.ahrs
        cal = self.cal
        bias = None if cal is None else (cal.acc_bias.tolist(), cal.gyro_bias.tolist())
        deg = math.degrees  # = np.degrees on floats, bit for bit
        a: list[float] = []
        for smp in samples:
            a, g = self._imu_vectors(smp, bias)
            if self._t_imu is None:
                dt = 0.0
                # start level with the accelerometer, not from identity
                r0 = math.atan2(a[1], a[2])
                p0 = math.atan2(-a[0], math.hypot(a[1], a[2]))
                cr, sr, cp, sp = (math.cos(r0 / 2), math.sin(r0 / 2), math.cos(p0 / 2),
                                  math.sin(p0 / 2))
                ahrs.set_quaternion(np.array([cr * cp, sr * cp, cr * sp, -sr * sp]))
                ahrs.skip_startup()
            else:
                dt = max(1e-6, smp.t - self._t_imu)
            self._t_imu = smp.t
            if dt > 0.0:
                if abs(dt - self._period) > 1e-3 * self._period:
                    ahrs.set_sample_period(dt)
                    self._period = dt
                # tuples: Fusion takes any sequence, and two numpy arrays cost more than it
                ahrs.update_no_magnetometer((deg(g[0]), deg(g[1]), deg(g[2])),
                                            (a[0] / G, a[1] / G, a[2] / G))
        w, x, y, z = ahrs.get_quaternion().tolist()
        roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
        pitch = math.asin(max(-1.0, min(1.0, 2.0 * (w * y - z * x))))
        return roll, pitch, a

    # ------------------------------------------------------------------ tick
    def update(self, obs: Any, samples: Sequence[Any], stance: str,
               phase: tuple[Any, ...] = (None, 0.0, True)) -> Estimate:
        """Fold in one tick: ``obs`` (no truth needed), its IMU samples, the stance foot the
        gait commands now ("left" or "right") and its step phase (``gait.phase()``)."""
        roll, pitch, acc_t = self._attitude(samples or (obs.imu,))
        R = _rot_tilt(roll, pitch)
        c_t = np.asarray(self.kin.fk_com_fast(np.asarray(obs.q, dtype=float)), dtype=float)
        left, right = self.kin.sole_positions_fast()
        # the products stay numpy's (its BLAS sums in its own order; ndarray.dot makes the
        # same call as @ with less dispatch); the rest is floats
        soles = {"left": R.dot(np.asarray(left, dtype=float)),
                 "right": R.dot(np.asarray(right, dtype=float))}
        com_l = R.dot(c_t)
        z_left, z_right = float(soles["left"][2]), float(soles["right"][2])
        low = min(z_left, z_right)
        contact = (z_left - low < self.contact_height, z_right - low < self.contact_height)
        t = float(obs.t)
        com = com_l - soles[stance]
        cx, cy, cz = com.tolist()
        # IMU linear acceleration in the level frame (the newest sample; torso ≈ CoM)
        ax, ay, az = R.dot(acc_t).tolist()
        az -= G
        if self._prev_t is not None and t > self._prev_t:
            dt = t - self._prev_t
            # the previous CoM relative to *this* tick's stance sole: no jump at a switch
            px, py, pz = (self._prev_com_t - self._prev_soles[stance]).tolist()
            k = min(1.0, dt / self.tau_vel)
            vx, vy, vz = self.vel.tolist()
            self.vel = np.array([(1.0 - k) * (vx + ax * dt) + k * ((cx - px) / dt),
                                 (1.0 - k) * (vy + ay * dt) + k * ((cy - py) / dt),
                                 (1.0 - k) * (vz + az * dt) + k * ((cz - pz) / dt)])
        self._prev_com_t, self._prev_soles, self._prev_t = com_l, soles, t
        height = max(0.05, cz)
        w = math.sqrt(G / height)
        vx, vy, _ = self.vel.tolist()
        dcm = np.array([cx + vx / w, cy + vy / w])
        est = Estimate(t, R, roll, pitch, stance, soles, com, self.vel.copy(), dcm, w,
                       contact, *phase)
        self.last = est
        return est

