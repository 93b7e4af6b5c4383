"""Leg inverse kinematics (analytic, thesis eqs. 3.6-3.22) and Pinocchio FK / CoM.

Frames: the torso frame has its origin at the bottom centre of the torso, x forward,
y left, z up (z is negative below the torso).  Every array in robot order follows
``spec.joints``; leg angles follow ``LEG_ROLES`` (hip yaw, hip roll, hip pitch, knee,
ankle pitch, ankle roll).

Mapping of the thesis's corrected equations (SPEC.md, "Kinematics") onto our axes
(URDF: yaw about +z, roll about +x, pitch about +y, the same for both legs; positive
hip pitch swings the foot backward; positive knee bends the knee forward):

* Hip-yaw frame (eqs. 3.6-3.9): ``d = (x, y - s*thdy, z + thdz)`` with ``s = +1`` for the
  left leg, ``-1`` for the right, then ``p = Rz(dht)^T d``, i.e.
  ``px = x'cos(dht) + y'sin(dht)``, ``py = -x'sin(dht) + y'cos(dht)``.  The thesis prints
  the transpose (its yaw is positive the other way).
* Eq. 3.10: the thesis writes ``pz = z - (thdz + hthfz)`` with z measured downward;
  with z up, the hip roll/pitch point sits at ``-(thdz + hthfz)``, so
  ``pz = z + thdz + hthfz`` (negative).
* Eqs. 3.11-3.14: ``L = |p|``; interior knee angle from the law of cosines, and our knee
  joint is its supplement: ``knee = acos((L² - hlkz² - kalz²) / (2 hlkz kalz))``.
* Eqs. 3.15-3.22: ``hip_roll = atan2(py, -pz)`` (= the thesis's
  ``asin(py / sqrt(py² + pz²))`` for a foot below the hip); in the roll plane the
  ankle direction is ``a = atan2(-px, sqrt(py² + pz²))`` and
  ``hip_pitch = a - atan2(kalz sin(knee), hlkz + kalz cos(knee))`` (the thesis's
  ``asin(px/L) + asin(kalz sin(knee)/L)`` with our pitch sign; atan2 stays valid for
  unequal thigh and shank).  Keeping the sole parallel to the torso needs
  ``ankle_pitch = -(hip_pitch + knee)`` (the thesis's ``pi - knee - hip_pitch`` with its
  interior angle) and ``ankle_roll = -hip_roll`` (the thesis's "= hip roll" with its
  servo signs).  The right leg's pitch servos are turned 180 deg on the robot; that is
  the servo sign in robot.toml, not a change of joint axis, so one formula serves both.

The analytic IK is checked against Pinocchio forward kinematics in
tests/test_kinematics.py.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from polaris_cli.errors import KinematicsError, ParameterError
from polaris_cli.polygon import convex_hull
from polaris_cli.types import LEG_ROLES, LegDims
from polaris_cli.urdf import resolved_urdf

if TYPE_CHECKING:
    from polaris_cli.robot import RobotSpec

_SIDES = {"left": 1.0, "right": -1.0}
#: slack on the law of cosines before a target counts as out of reach (float noise only)
_REACH_EPS = 1e-9

Limits = tuple[Sequence[float], Sequence[float]]


def _side_sign(side: str) -> float:
    try:
        return _SIDES[side]
    except KeyError:
        raise KinematicsError(f"leg side '{side}' is not 'left' or 'right'") from None


# ------------------------------------------------------------------------ analytic IK


def leg_ik(dims: LegDims, side: str, ankle: np.ndarray | Sequence[float], yaw: float = 0.0,
           limits: Limits | None = None, signs: Sequence[int] | None = None) -> np.ndarray:
    """Joint angles (6,) in LEG_ROLES order that put the ankle point at ``ankle``.

    ``ankle`` is the intersection of the ankle pitch and roll axes in the torso frame;
    the sole ends parallel to the torso's x-y plane, turned by ``yaw`` about z.
    ``limits`` = (lower(6), upper(6)) in LEG_ROLES order makes angles outside them an
    error too; ``signs`` (6) are the joints' URDF axis signs (``JointSpec.axis_sign``).
    Unreachable targets raise KinematicsError, never NaN.
    """
    out = np.empty(6)
    _leg_ik_into(dims, _side_sign(side), float(ankle[0]), float(ankle[1]), float(ankle[2]),
                 float(yaw), out, limits, side, signs)
    return out


def sole_ik(dims: LegDims, side: str, sole: np.ndarray | Sequence[float], yaw: float = 0.0,
            limits: Limits | None = None) -> np.ndarray:
    """``leg_ik`` for a sole point (the ankle is ``ankle_height`` straight above it)."""
    return leg_ik(dims, side, (sole[0], sole[1], sole[2] + dims.ankle_height), yaw, limits)


def _leg_ik_into(dims: LegDims, s: float, x: float, y: float, z: float, yaw: float,
                 out: np.ndarray | list[float], limits: Limits | None, side: str,
                 signs: Sequence[int] | None = None) -> None:
    """Scalar core on ``math`` floats (faster than numpy for 6 numbers); fills ``out``.

    ``signs`` (6, the joints' ``axis_sign``) turns the formula's angles into the URDF's
    convention where a joint's axis points the other way (limits apply after)."""
    if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z) and math.isfinite(yaw)):
        raise KinematicsError(f"{side} leg target ({x}, {y}, {z}, yaw {yaw}) is not finite")
    c, sn = math.cos(yaw), math.sin(yaw)
    dx, dy = x, y - s * dims.thdy
    px = c * dx + sn * dy
    py = -sn * dx + c * dy
    pz = z + dims.thdz + dims.hthfz
    t, k = dims.thigh, dims.shank
    lr2 = py * py + pz * pz
    l2 = px * px + lr2
    cos_knee = (l2 - t * t - k * k) / (2.0 * t * k)
    if cos_knee > 1.0 + _REACH_EPS or cos_knee < -1.0 - _REACH_EPS:
        far = "beyond" if cos_knee > 1.0 else "inside"
        raise KinematicsError(
            f"{side} ankle target ({x:.4f}, {y:.4f}, {z:.4f}) m is {far} the leg's reach: "
            f"hip-ankle distance {math.sqrt(l2):.4f} m, leg spans "
            f"[{abs(t - k):.4f}, {t + k:.4f}] m")
    knee = math.acos(min(1.0, max(-1.0, cos_knee)))
    roll = math.atan2(py, -pz)
    a = math.atan2(-px, math.sqrt(lr2))
    pitch = a - math.atan2(k * math.sin(knee), t + k * math.cos(knee))
    out[0] = yaw
    out[1] = roll
    out[2] = pitch
    out[3] = knee
    out[4] = -(pitch + knee)
    out[5] = -roll
    if signs is not None:
        for i in range(6):
            out[i] *= signs[i]
    if limits is not None:
        lo, hi = limits
        for i, (v, v_lo, v_hi) in enumerate(zip(out, lo, hi, strict=True)):
            if v < v_lo - 1e-9 or v > v_hi + 1e-9:
                raise KinematicsError(
                    f"{side} ankle target ({x:.4f}, {y:.4f}, {z:.4f}) m, yaw {yaw:.3f} rad needs "
                    f"{LEG_ROLES[i]} = {math.degrees(out[i]):.1f} deg, outside its limits "
                    f"[{math.degrees(lo[i]):.1f}, {math.degrees(hi[i]):.1f}] deg")


def leg_ik_batch(dims: LegDims, side: str, ankles: np.ndarray, yaws: np.ndarray | float = 0.0,
                 limits: Limits | None = None) -> np.ndarray:
    """Vectorised ``leg_ik`` for (N,3) ankle targets: (N,6) angles, same errors."""
    s = _side_sign(side)
    p = np.asarray(ankles, dtype=float).reshape(-1, 3)
    yaw = np.broadcast_to(np.asarray(yaws, dtype=float), (p.shape[0],))
    if not (np.isfinite(p).all() and np.isfinite(yaw).all()):
        raise KinematicsError(f"{side} leg targets contain non-finite values")
    c, sn = np.cos(yaw), np.sin(yaw)
    dx, dy = p[:, 0], p[:, 1] - s * dims.thdy
    px = c * dx + sn * dy
    py = -sn * dx + c * dy
    pz = p[:, 2] + dims.thdz + dims.hthfz
    t, k = dims.thigh, dims.shank
    lr2 = py * py + pz * pz
    cos_knee = (px * px + lr2 - t * t - k * k) / (2.0 * t * k)
    bad = np.flatnonzero(np.abs(cos_knee) > 1.0 + _REACH_EPS)
    if bad.size:
        i = int(bad[0])
        raise KinematicsError(
            f"{side} ankle target {i} ({p[i, 0]:.4f}, {p[i, 1]:.4f}, {p[i, 2]:.4f}) m is out of "
            f"the leg's reach [{abs(t - k):.4f}, {t + k:.4f}] m ({bad.size} of {len(p)} targets)")
    knee = np.arccos(np.clip(cos_knee, -1.0, 1.0))
    roll = np.arctan2(py, -pz)
    pitch = np.arctan2(-px, np.sqrt(lr2)) - np.arctan2(k * np.sin(knee), t + k * np.cos(knee))
    out = np.stack([yaw, roll, pitch, knee, -(pitch + knee), -roll], axis=1)
    if limits is not None:
        lo, hi = np.asarray(limits[0], float), np.asarray(limits[1], float)
        viol = (out < lo - 1e-9) | (out > hi + 1e-9)
        if viol.any():
            i, j = (int(v) for v in np.argwhere(viol)[0])
            raise KinematicsError(
                f"{side} ankle target {i} needs {LEG_ROLES[j]} = {math.degrees(out[i, j]):.1f} "
                f"deg, outside [{math.degrees(lo[j]):.1f}, {math.degrees(hi[j]):.1f}] deg "
                f"({int(viol.any(axis=1).sum())} of {len(p)} targets)")
    return out


def index_slot(ix: np.ndarray) -> slice | np.ndarray:
    """``ix`` as a slice when its indices are adjacent and increasing (writing a slice of
    an array costs less than writing through an index array), else ``ix`` itself."""
    if len(ix) and np.array_equal(ix, np.arange(ix[0], ix[0] + len(ix))):
        return slice(int(ix[0]), int(ix[0]) + len(ix))
    return ix


# ------------------------------------------------------------------------ geometry


def _rot_z(yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _level_heading(level: np.ndarray) -> np.ndarray:
    """The sole orientation (torso frame) that is level (its z along ``level``'s, the
    world's up) and heads where the torso heads (its x the torso's x, levelled): what
    the analytic IK's two-angle levelling gives, without its dependence on the leg."""
    z = np.asarray(level, dtype=float)[:, 2]
    x = np.array([1.0, 0.0, 0.0]) - z[0] * z
    x /= np.linalg.norm(x)
    return np.column_stack([x, np.cross(z, x), z])


# ------------------------------------------------------------------------ Pinocchio


@dataclass(frozen=True)
class LegGeometry:
    """What the walking engine needs to know of a leg, whatever its layout (m, torso
    frame, zero pose): each hip pitch axis point, the hip-to-ankle length of the
    straight leg, and the ankle (roll axis) height above the sole."""

    hips: dict[str, tuple[float, float, float]]
    reach: float
    ankle_height: float



class Kinematics:
    """Pinocchio model of a robot with a free-flyer root, in the robot's joint order.

    The free flyer makes the root link (torso) a body whose mass counts; Pinocchio
    merges fixed-joint children (battery, IMU, soles) into their parents' inertia and
    keeps them as frames.  ``base`` arguments are a ``pin.SE3`` or a (7,) array
    ``[x, y, z, qx, qy, qz, qw]``; without one the torso sits at the origin.

    One instance reuses one ``pin.Data`` and one configuration buffer (no allocation
    per tick), so it is not thread-safe: give each thread or process its own.
    """

    def __init__(self, spec: RobotSpec) -> None:
        import pinocchio as pin

        self._pin = pin
        self.spec = spec
        path = str(spec.urdf_path)
        self.model = pin.buildModelFromUrdf(path, pin.JointModelFreeFlyer())
        self.data = self.model.createData()
        self._path = path
        names = list(self.model.names)
        missing = [n for n in spec.joint_names if n not in names]
        if missing:
            raise KinematicsError(f"{spec.urdf_path}: joints {', '.join(missing)} not in the "
                                  "Pinocchio model")
        jids = [self.model.getJointId(n) for n in spec.joint_names]
        #: q_pin[self.q_index] = q (robot order); likewise for velocities
        self.q_index = np.array([self.model.idx_qs[j] for j in jids], dtype=np.intp)
        self.v_index = np.array([self.model.idx_vs[j] for j in jids], dtype=np.intp)
        self._q = pin.neutral(self.model)
        self.frame_ids = {f.name: i for i, f in enumerate(self.model.frames)}
        for alias, link in spec.frames.items():
            if link not in self.frame_ids:
                raise KinematicsError(f"{spec.urdf_path}: frame '{link}' ({alias}) not found")
        self._sole_fid = {
            "left": self.model.getFrameId(spec.frames["left_sole"]),
            "right": self.model.getFrameId(spec.frames["right_sole"]),
        }
        self._named = {n: self.frame_ids[n] for n in self.frame_ids
                       if n not in ("universe", "root_joint")}
        self._named.update({a: self.frame_ids[link] for a, link in spec.frames.items()})
        self._leg_idx = {s: np.array(spec.leg_indices(s), dtype=np.intp)
                         for s in ("left", "right")} if self._has_leg_roles() else {}
        # plain float lists: per-element reads of numpy arrays cost ~0.1 us each on the hot path
        self._leg_limits: dict[str, Limits] = {
            s: (spec.lower[ix].tolist(), spec.upper[ix].tolist())
            for s, ix in self._leg_idx.items()}
        self._mass = float(sum(inert.mass for inert in self.model.inertias))
        self._ik_buf = [0.0] * 6
        #: where each leg's angles go in robot order
        self._leg_slot = {s: index_slot(ix) for s, ix in self._leg_idx.items()}
        self._ik_buf_r = [0.0] * 6
        self._rx_buf = np.eye(3)  # swing_leg_ik's rotation, rewritten per call
        ends = [(sl.start, sl.stop) for sl in self._leg_slot.values() if isinstance(sl, slice)]
        #: both legs' angles as one slice when the right leg follows the left
        self._legs_slot = (slice(ends[0][0], ends[1][1])
                           if len(ends) == 2 and ends[0][1] == ends[1][0] else None)
        #: per leg: the joints' axis signs for the analytic formula, None when all +1
        self._signs: dict[str, tuple[int, ...] | None] = {}
        for side, ix in self._leg_idx.items():
            sg = tuple(spec.joints[i].axis_sign for i in ix)
            self._signs[side] = None if all(v == 1 for v in sg) else sg
        self._analytic = spec.ik_kind == "analytic" and spec.ik is not None
        self._num: dict[str, dict[str, Any]] = {}
        self._geometry: LegGeometry | None = None
        self._geom: Any = None
        self._sole_offset: dict[str, Any] = {}

    def _has_leg_roles(self) -> bool:
        roles = {j.role for j in self.spec.joints}
        return all(f"{s}_{r}" in roles for s in ("left", "right") for r in LEG_ROLES)

    # ------------------------------------------------------------- configuration
    def to_pin(self, q: np.ndarray, base: Any = None) -> np.ndarray:
        """Pinocchio configuration (nq,) from robot-order angles and a base pose."""
        qp = self._q.copy()
        self._fill(qp, q, base)
        return qp

    def from_pin(self, q_pin: np.ndarray) -> np.ndarray:
        """Robot-order joint angles from a Pinocchio configuration."""
        return np.asarray(q_pin)[self.q_index].copy()

    def _fill(self, qp: np.ndarray, q: np.ndarray, base: Any) -> None:
        qp[self.q_index] = q
        if base is None:
            qp[:7] = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0)
        elif isinstance(base, self._pin.SE3):
            qp[:7] = self._pin.SE3ToXYZQUAT(base)
        else:
            b = np.asarray(base, dtype=float)
            if b.shape != (7,):
                raise KinematicsError(f"base pose must be a pin.SE3 or [x y z qx qy qz qw], "
                                      f"got shape {b.shape}")
            qp[:7] = b
            qp[3:7] /= np.linalg.norm(b[3:7])

    def _check_q(self, q: np.ndarray) -> np.ndarray:
        q = np.asarray(q, dtype=float)
        if q.shape != (self.spec.dof,):
            raise KinematicsError(f"q has shape {q.shape}; robot '{self.spec.name}' has "
                                  f"{self.spec.dof} joints")
        return q

    # ------------------------------------------------------------- forward kinematics
    def fk(self, q: np.ndarray, base: Any = None) -> dict[str, Any]:
        """Placements (pin.SE3) of every link frame and of robot.toml's frame aliases."""
        pin = self._pin
        qp = self._q
        self._fill(qp, self._check_q(q), base)
        pin.framesForwardKinematics(self.model, self.data, qp)
        of = self.data.oMf
        return {n: pin.SE3(of[i]) for n, i in self._named.items()}

    def frame_pose(self, q: np.ndarray, frame: str, base: Any = None) -> Any:
        """One frame's placement (pin.SE3); ``frame`` is a link name or a frames alias."""
        fid = self._frame_id(frame)
        self._fill(self._q, self._check_q(q), base)
        self._pin.framesForwardKinematics(self.model, self.data, self._q)
        return self._pin.SE3(self.data.oMf[fid])

    def _frame_id(self, frame: str) -> int:
        try:
            return self._named[frame]
        except KeyError:
            raise KinematicsError(f"frame '{frame}' is not in robot '{self.spec.name}' "
                                  f"(e.g. {', '.join(list(self._named)[:8])}, ...)") from None

    def sole_poses(self, q: np.ndarray, base: Any = None) -> dict[str, Any]:
        """{"left": SE3, "right": SE3} of the sole frames."""
        self._fill(self._q, self._check_q(q), base)
        self._pin.framesForwardKinematics(self.model, self.data, self._q)
        return {s: self._pin.SE3(self.data.oMf[f]) for s, f in self._sole_fid.items()}

    def com(self, q: np.ndarray, base: Any = None) -> np.ndarray:
        """Whole-body centre of mass (3,): torso frame, or world when ``base`` is given."""
        self._fill(self._q, self._check_q(q), base)
        return np.array(self._pin.centerOfMass(self.model, self.data, self._q, False))

    def total_mass(self) -> float:
        """Sum of all link masses, kg (the torso included, thanks to the free flyer)."""
        return self._mass

    def home_com_height(self) -> float:
        """CoM height above the lower sole in the home pose, m: the LIPM's ``z0``.

        One definition, because the capturability bounds, the fake backend's model and
        the capture-point strategy must all use the same pendulum length; raises
        ParameterError when ``[home_deg]`` puts the CoM at or below the soles.
        """
        q = self.spec.home_q
        com = self.com(q)
        z0 = float(com[2] - min(p.translation[2] for p in self.sole_poses(q).values()))
        if not z0 > 0.0:
            raise ParameterError(f"robot '{self.spec.name}': the home-pose CoM is not above "
                                 f"the soles (height {z0:.4f} m); check [home_deg]")
        return z0

    # ------------------------------------------------------------- hot path
    def fk_com_fast(self, q: np.ndarray) -> np.ndarray:
        """One tick's FK + CoM, torso at the origin: numpy in, CoM (3,) out, no dicts.

        Skips shape checks and allocations besides the returned CoM; afterwards
        ``sole_positions_fast`` places the soles from the same joint placements.
        """
        qp = self._q
        qp[self.q_index] = q
        return self._pin.centerOfMass(self.model, self.data, qp, False)

    def com_fast(self, q: np.ndarray) -> np.ndarray:
        """CoM (3,) in the torso frame with no validation and no FK of frames."""
        qp = self._q
        qp[self.q_index] = q
        return self._pin.centerOfMass(self.model, self.data, qp, False)

    def sole_positions_fast(self) -> tuple[np.ndarray, np.ndarray]:
        """Left and right sole positions from the last ``fk_com_fast`` (copy to keep); it
        updates those two frames of ``data.oMf`` only (all 51 of Polaris's cost more)."""
        pin, model, data = self._pin, self.model, self.data
        return (pin.updateFramePlacement(model, data, self._sole_fid["left"]).translation,
                pin.updateFramePlacement(model, data, self._sole_fid["right"]).translation)

    def legs_ik_into(self, q: np.ndarray, left_ankle: Sequence[float],
                     right_ankle: Sequence[float], left_yaw: float = 0.0,
                     right_yaw: float = 0.0) -> np.ndarray:
        """Both legs' IK written into ``q`` (robot order) in place; returns ``q``.

        The walking engine's hot path: soles parallel to the torso, turned by the yaws.
        Analytic (thesis formula, with the URDF's axis signs) or, for ``ik = "numerical"``,
        damped least squares warm-started from the leg's last solution (a few
        iterations per tick).  Raises KinematicsError when a target is out of reach or
        needs angles past the joint limits (:meth:`leg_ik_clamped` then gives the
        nearest pose)."""
        if not self._leg_idx:
            raise KinematicsError(f"robot '{self.spec.name}' lacks the leg roles "
                                  f"({', '.join(LEG_ROLES)}) that the walking engine needs")
        if self._analytic:
            dims, lb, rb, lim, sg = self.spec.ik, self._ik_buf, self._ik_buf_r, \
                self._leg_limits, self._signs
            a = left_ankle
            _leg_ik_into(dims, 1.0, float(a[0]), float(a[1]), float(a[2]),  # type: ignore[arg-type]
                         float(left_yaw), lb, lim["left"], "left", sg["left"])
            a = right_ankle
            _leg_ik_into(dims, -1.0, float(a[0]), float(a[1]), float(a[2]),  # type: ignore[arg-type]
                         float(right_yaw), rb, lim["right"], "right", sg["right"])
            if self._legs_slot is not None:
                q[self._legs_slot] = lb + rb  # adjacent legs: one write for both
            else:
                q[self._leg_slot["left"]], q[self._leg_slot["right"]] = lb, rb
            return q
        for side, a, yaw in (("left", left_ankle, left_yaw), ("right", right_ankle, right_yaw)):
            rot = _rot_z(yaw) if yaw else None
            q[self._leg_idx[side]] = self._num_ik(side, a, rot, strict=True)
        return q

    # ------------------------------------------------------------- the gait's leg IK
    @property
    def geometry(self) -> LegGeometry:
        """Hip points, reach and ankle height: from robot.toml [ik] (analytic) or
        measured on the URDF at the zero pose (numerical)."""
        if self._geometry is None:
            self._geometry = self._measure_geometry()
        return self._geometry

    def _measure_geometry(self) -> LegGeometry:
        spec = self.spec
        if self._analytic:
            d = spec.ik
            assert d is not None
            hips = {s: (0.0, sg * d.thdy, -(d.thdz + d.hthfz)) for s, sg in _SIDES.items()}
            return LegGeometry(hips, d.thigh + d.shank, d.ankle_height)
        if not self._leg_idx:
            raise KinematicsError(f"robot '{spec.name}' lacks the leg roles "
                                  f"({', '.join(LEG_ROLES)}) that the walking engine needs")
        pin = self._pin
        data = self.model.createData()
        pin.framesForwardKinematics(self.model, data, self.to_pin(np.zeros(spec.dof)))
        hips, reach, height = {}, [], []
        for side, ix in self._leg_idx.items():
            joint = [data.oMi[self.model.getJointId(spec.joints[i].name)].translation
                     for i in ix]
            hips[side] = tuple(float(v) for v in joint[2])  # the hip pitch axis
            reach.append(float(np.linalg.norm(joint[5] - joint[2])))
            height.append(float(joint[5][2] - data.oMf[self._sole_fid[side]].translation[2]))
        return LegGeometry(hips, min(reach), float(np.mean(height)))

    def reachable(self, side: str, ankle: Sequence[float]) -> tuple[float, float, float]:
        """``ankle`` pulled onto the leg's reach (99.9 % of the straight leg) from the hip."""
        g = self.geometry
        hip = g.hips[side]
        d = [float(a) - b for a, b in zip(ankle, hip, strict=True)]
        n = math.sqrt(sum(x * x for x in d))
        reach = 0.999 * g.reach
        if n <= reach or n == 0.0:
            return (float(ankle[0]), float(ankle[1]), float(ankle[2]))
        return tuple(h + x * reach / n for h, x in zip(hip, d, strict=True))  # type: ignore[return-value]

    def leg_ik_clamped(self, side: str, ankle: Sequence[float],
                       rot: np.ndarray | None = None) -> np.ndarray:
        """The nearest pose the leg can take for an ankle target (sole parallel to the
        torso, or at ``rot`` in the torso frame for numerical IK): the target pulled
        onto the reach, the angles clamped to the joint limits, as the servos' angle
        limits would stop them.  Joint convention, (6,) in LEG_ROLES order."""
        a = self.reachable(side, ankle)
        idx = self._leg_idx[side]
        if self._analytic:
            sol = np.array(self._analytic_canonical(side, a))
            sg = self._signs[side]
            if sg is not None:
                sol = sol * np.asarray(sg)
            return np.clip(sol, self.spec.lower[idx], self.spec.upper[idx])
        return self._num_ik(side, a, rot, strict=False)

    def _analytic_canonical(self, side: str, ankle: Sequence[float]) -> list[float]:
        """The thesis formula's angles (every axis along +x/+y/+z), no limit check, as
        floats (``leg_ik`` without its array)."""
        x, y, z = ankle.tolist() if isinstance(ankle, np.ndarray) else ankle
        out = [0.0] * 6
        _leg_ik_into(self.spec.ik, _side_sign(side), float(x), float(y), float(z), 0.0,  # type: ignore[arg-type]
                     out, None, side)
        return out

    def swing_leg_ik(self, side: str, ankle: Sequence[float], level: np.ndarray
                     ) -> tuple[np.ndarray, bool]:
        """A swing leg's angles (joint convention) putting its ankle at ``ankle`` (torso
        frame) with the sole at orientation ``level`` (torso frame, e.g. ``Rᵀ`` of the
        measured attitude ``R`` for a level sole); True when the target was clamped."""
        clamped = False
        if not self._analytic:
            rot = _level_heading(level)
            try:
                return self._num_ik(side, ankle, rot, strict=True), False
            except KinematicsError:
                return self.leg_ik_clamped(side, ankle, rot), True
        try:
            sol = self._analytic_canonical(side, ankle)
        except KinematicsError:
            sol = self._analytic_canonical(side, self.reachable(side, ankle))
            clamped = True
        # level the sole: R_foot(torso) = Rx(hr) Ry(dp) Rx(dr - hr) must equal ``level``
        hr = sol[1]
        c, sn = math.cos(hr), math.sin(hr)
        rx_t = self._rx_buf  # Rx(-hr) = [[1, 0, 0], [0, c, sn], [0, -sn, c]], written in place
        rx_t[1, 1], rx_t[1, 2], rx_t[2, 1], rx_t[2, 2] = c, sn, -sn, c
        M = rx_t.dot(level)  # (the BLAS call of @, with less dispatch)
        sol[4] += math.atan2(-M[2, 0], M[0, 0])
        sol[5] += math.atan2(-M[1, 2], M[1, 1]) + hr
        sg = self._signs[side]
        return (np.array(sol) if sg is None else np.array(sol) * np.asarray(sg)), clamped

    def _num_state(self, side: str) -> dict[str, Any]:
        """Per-leg buffers of the numerical IK: its own pin.Data (the hot path's FK and
        CoM in ``self.data`` stay untouched), the ankle joint, and the last solution."""
        st = self._num.get(side)
        if st is None:
            pin = self._pin
            idx = self._leg_idx[side]
            jid = self.model.getJointId(self.spec.joints[idx[5]].name)
            data = self.model.createData()
            seed = self.spec.home_q.copy()
            if not seed[idx].any():  # a straight leg is singular: start from mid-range
                mid = 0.5 * (self.spec.lower[idx] + self.spec.upper[idx])
                seed[idx] = np.clip(mid, -0.5 * math.pi, 0.5 * math.pi)
            qp = self.to_pin(seed)
            pin.forwardKinematics(self.model, data, self.to_pin(np.zeros(self.spec.dof)))
            st = {"data": data, "qp": qp, "jid": jid, "qcols": self.q_index[idx],
                  "vcols": self.v_index[idx], "lo": self.spec.lower[idx],
                  "hi": self.spec.upper[idx], "R0": np.array(data.oMi[jid].rotation),
                  "iters": 0, "calls": 0}
            self._num[side] = st
        return st

    def _num_ik(self, side: str, ankle: Sequence[float], rot: np.ndarray | None,
                strict: bool, max_iter: int = 25, tol: float = 1e-7) -> np.ndarray:
        """The walking engine's leg IK: :meth:`_dls` for the ankle joint's placement
        (position ``ankle``, orientation ``rot`` · its zero-pose one), warm-started from
        this leg's last solution.  ``strict``: raise KinematicsError unless it ends
        within 0.1 mm and 0.01 rad."""
        st = self._num_state(side)
        R = st["R0"] if rot is None else rot @ st["R0"]
        target = self._pin.SE3(R, np.asarray(ankle, dtype=float))
        qp, qcols = st["qp"], st["qcols"]
        start = qp[qcols].copy()
        pos_err, rot_err = self._dls(st, target, qp, max_iter, tol)
        if strict and (pos_err > 1e-4 or rot_err > 1e-2):
            qp[qcols] = start  # the next tick starts from a pose that was reachable
            p = target.translation
            raise KinematicsError(
                f"{side} ankle target ({p[0]:.4f}, {p[1]:.4f}, {p[2]:.4f}) m not reached "
                f"within the joint limits: {pos_err * 1000:.2f} mm, {rot_err:.4f} rad off")
        return qp[qcols].copy()

    def _dls(self, st: dict[str, Any], target: Any, qp: np.ndarray, max_iter: int,
             tol: float) -> tuple[float, float]:
        """Damped least squares on one leg's six joints (``st``: :meth:`_num_state`) for
        its ankle joint's placement ``target`` (pin.SE3, torso frame), iterating ``qp`` (a
        whole Pinocchio configuration) in place, clamped to the joint limits every step;
        the final (position m, rotation rad) error.  The one numerical leg IK: the
        walking engine's per tick and :meth:`numerical_ik` both run it."""
        pin = self._pin
        model, data, jid = self.model, st["data"], st["jid"]
        qcols, vcols = st["qcols"], st["vcols"]
        eye = 1e-8 * np.eye(6)
        n = 0
        for n in range(1, max_iter + 1):  # noqa: B007 - n counts the iterations
            pin.forwardKinematics(model, data, qp)
            err = pin.log6(data.oMi[jid].actInv(target)).vector
            if err.dot(err) < tol * tol:
                break
            jac = pin.computeJointJacobian(model, data, qp, jid)[:, vcols]
            dq = np.linalg.solve(jac.T @ jac + eye, jac.T @ err)
            qp[qcols] = np.clip(qp[qcols] + dq, st["lo"], st["hi"])
        else:
            pin.forwardKinematics(model, data, qp)
        st["iters"] += n
        st["calls"] += 1
        cur = data.oMi[jid]
        return (float(np.linalg.norm(cur.translation - target.translation)),
                float(np.linalg.norm(pin.log3(cur.rotation.T @ target.rotation))))

    def ik_iterations(self) -> float:
        """Mean numerical-IK iterations per leg solve so far (0 for analytic IK)."""
        calls = sum(st["calls"] for st in self._num.values())
        return sum(st["iters"] for st in self._num.values()) / calls if calls else 0.0

    # ------------------------------------------------------------- inverse kinematics
    def leg_ik(self, side: str, ankle: np.ndarray | Sequence[float], yaw: float = 0.0,
               q0: np.ndarray | None = None) -> np.ndarray:
        """Leg angles (6,) in LEG_ROLES order for an ankle target, within joint limits.

        Analytic when robot.toml says ``ik = "analytic"``, else damped least squares.
        """
        _side_sign(side)
        if not self._leg_idx:
            raise KinematicsError(f"robot '{self.spec.name}' lacks the leg roles "
                                  f"({', '.join(LEG_ROLES)}) that leg IK needs")
        if self._analytic:
            return leg_ik(self.spec.ik, side, ankle, yaw, self._leg_limits[side],  # type: ignore[arg-type]
                          self._signs[side])
        rot = _rot_z(yaw)
        off = self._ankle_to_sole(side)
        target = self._pin.SE3(rot @ off.rotation, np.asarray(ankle, float) + rot @ off.translation)
        return self.numerical_ik(side, target, q0)

    def sole_ik(self, side: str, sole: np.ndarray | Sequence[float], yaw: float = 0.0,
                q0: np.ndarray | None = None) -> np.ndarray:
        """``leg_ik`` for a sole-frame target point (flat foot, turned by ``yaw``)."""
        off = self._ankle_to_sole(side)
        ankle = np.asarray(sole, float) - _rot_z(yaw) @ off.translation
        return self.leg_ik(side, ankle, yaw, q0)

    def _ankle_to_sole(self, side: str) -> Any:
        """Sole frame relative to the ankle-roll joint at the zero pose (torso axes)."""
        if side not in self._sole_offset:
            pin = self._pin
            qp = self.to_pin(np.zeros(self.spec.dof))
            pin.framesForwardKinematics(self.model, self.data, qp)
            jid = self.model.getJointId(self.spec.joints[self._leg_idx[side][5]].name)
            o_j = self.data.oMi[jid]
            o_s = self.data.oMf[self._sole_fid[side]]
            # rotation: the sole's zero-pose orientation; translation in torso axes
            self._sole_offset[side] = pin.SE3(o_s.rotation, o_s.translation - o_j.translation)
        return self._sole_offset[side]

    def numerical_ik(self, side: str, target: Any, q0: np.ndarray | None = None,
                     max_iter: int = 200) -> np.ndarray:
        """Leg angles (6,) putting the sole frame at ``target`` (pin.SE3, torso frame),
        from ``q0`` (the leg's six angles or all joints; default the home pose): the
        walking engine's damped least squares (:meth:`_dls`) to a tight tolerance; raises
        KinematicsError unless it ends within 0.1 mm and 0.01 rad."""
        st = self._num_state(side)
        idx = self._leg_idx[side]
        q = self.spec.home_q.copy() if q0 is None else np.array(q0, dtype=float)
        if q.shape == (6,):
            qq = self.spec.home_q.copy()
            qq[idx] = q
            q = qq
        qp = self.to_pin(q)
        pos_err, rot_err = self._dls(st, target * self._sole_in_ankle(side, st).inverse(),
                                     qp, max_iter, 1e-10)
        if pos_err > 1e-4 or rot_err > 1e-2:
            p = target.translation
            raise KinematicsError(
                f"{side} sole target ({p[0]:.4f}, {p[1]:.4f}, {p[2]:.4f}) m not reached within "
                f"the joint limits: {pos_err * 1000:.2f} mm, {rot_err:.4f} rad off after "
                f"{max_iter} iterations")
        return qp[st["qcols"]].copy()

    def _sole_in_ankle(self, side: str, st: dict[str, Any]) -> Any:
        """The sole frame's placement in the ankle joint's frame (constant: rigid)."""
        key = "sole_in_ankle"  # st is this leg's own
        if key not in st:
            pin = self._pin
            data = self.model.createData()
            pin.framesForwardKinematics(self.model, data, self.to_pin(np.zeros(self.spec.dof)))
            st[key] = data.oMi[st["jid"]].actInv(data.oMf[self._sole_fid[side]])
        return st[key]

    # ------------------------------------------------------------- support and summary
    def support_polygon(self, q: np.ndarray, contacts: tuple[bool, bool] = (True, True),
                        base: Any = None) -> np.ndarray:
        """Convex hull (k,2), counter-clockwise, of the sole rectangles in contact."""
        f = self.spec.foot
        corners = np.array([[f.toe, f.width / 2, 0.0], [f.toe, -f.width / 2, 0.0],
                            [-f.heel, -f.width / 2, 0.0], [-f.heel, f.width / 2, 0.0]])
        poses = self.sole_poses(q, base)
        pts = [(poses[s].rotation @ corners.T).T + poses[s].translation
               for s, on in zip(("left", "right"), contacts, strict=True) if on]
        if not pts:
            return np.zeros((0, 2))
        return convex_hull(np.vstack(pts)[:, :2])

    def standing_height(self) -> float:
        """Zero pose, feet flat: top of the highest collision shape minus the lowest sole, m."""

        pin = self._pin
        if self._geom is None:
            self._geom = pin.buildGeomFromUrdf(self.model, str(resolved_urdf(self.spec)),
                                               pin.GeometryType.COLLISION)
        gdata = pin.GeometryData(self._geom)
        qp = self.to_pin(np.zeros(self.spec.dof))
        pin.framesForwardKinematics(self.model, self.data, qp)
        pin.updateGeometryPlacements(self.model, self.data, self._geom, gdata)
        top = -np.inf
        signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
        for obj, pose in zip(self._geom.geometryObjects, gdata.oMg, strict=True):
            g = obj.geometry
            if hasattr(g, "halfSide"):
                pts = (pose.rotation @ (signs * np.asarray(g.halfSide)).T).T + pose.translation
                top = max(top, float(pts[:, 2].max()))
            elif hasattr(g, "vertices") and g.num_vertices > 0:  # a mesh: its highest vertex
                pts = (pose.rotation @ np.asarray(g.vertices()).T).T + pose.translation
                top = max(top, float(pts[:, 2].max()))
            else:  # other shapes: their bounding box
                g.computeLocalAABB()
                top = max(top, float(pose.translation[2] + g.aabb_radius))
        sole = min(self.data.oMf[f].translation[2] for f in self._sole_fid.values())
        return top - float(sole)

    def summary(self) -> dict[str, Any]:
        """Mass, height, CoM and support polygon for ``polaris robot show``."""
        home = self.spec.home_q
        return {
            "mass_kg": round(self.total_mass(), 4),
            "standing_height_m": round(self.standing_height(), 4),
            "com_home_m": [round(float(c), 5) + 0.0 for c in self.com(home)],  # no -0.0
            "com_zero_m": [round(float(c), 5) + 0.0 for c in self.com(np.zeros(self.spec.dof))],
            "support_polygon_home_m": [[round(float(x), 5) + 0.0, round(float(y), 5) + 0.0]
                                       for x, y in self.support_polygon(home)],
        }



def stance_pose(spec: RobotSpec) -> np.ndarray:
    """The home pose a robot.toml without leg entries in ``[home_deg]`` gets: its arms as
    given (or zero), its legs in the ``[walk]`` stance, ankles ``z_offset`` below the
    torso origin and ``y_offset`` either side of it, soles flat (as Polaris's
    ``[home_deg]`` was worked out by hand)."""
    p = spec.walk
    q = spec.clamp(spec.home_q.copy())
    Kinematics(spec).legs_ik_into(q, (0.0, p.y_offset, -p.z_offset),
                                  (0.0, -p.y_offset, -p.z_offset))
    return q
