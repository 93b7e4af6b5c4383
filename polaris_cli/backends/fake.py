"""The fake backend: a reduced-order model (3-D LIPM), deterministic and fast, for tests.

Every result it produces must say so: :attr:`FakeBackend.model_label` is
``"reduced-order LIPM (fake backend)"`` and the trial runner stores it with each result.
No physics engine runs; what follows is the whole model.  Frames: the torso frame of
types.py (x forward, y left, z up, origin at the bottom centre of the torso); the
world frame has z up with the ground at z = 0; the fake torso never yaws, so torso and
world axes coincide until the robot falls.

Joints
    Each joint moves toward its target no faster than its servo's no-load speed
    (``no_load_speed · dt`` per tick); no torque limit, no compliance, no backlash, and
    no sag under load: a gait's sag feed-forward must be off on this backend
    (:attr:`FakeBackend.servo_sag` is False; ``SingleStepEngine(sag_compensation=None)``),
    else the stance leg is driven 8 mm long and the fake walks backwards and falls in
    lateral steps.

Feet and support
    Every tick that the joints moved, Pinocchio forward kinematics
    (``Kinematics.fk_com_fast``, about 3 µs) gives the whole-body CoM ``c_t`` and both
    sole frames in the torso frame.  The lowest sole is on the ground (torso z =
    −lowest sole z).  A lifted foot touches down when its sole comes within
    ``contact_tol`` (default 5 mm) of the lowest sole; a foot on the ground lifts off
    when it is more than twice that above it (hysteresis, so a swing foot driven a few
    mm below the stance foot does not make the stance foot chatter).  A foot that comes
    down is *latched*: its world x, y (and yaw) are fixed and stay put until it lifts
    again.  It lands where the legs put it relative to the feet that were on the
    ground: at ``A + s`` with ``s`` its sole offset in the torso frame and ``A`` the
    *anchor*, the mean over the feet on the ground of (world position − sole offset),
    i.e. the torso origin as the stance legs place it.  So a step's length is measured
    from the stance foot, as in the capturability bounds of lipm.py (reach ``l_max``
    from the stance ankle), and a foot set down somewhere else moves the support
    polygon: the convex hull of the latched soles' rectangles (robot.toml ``[foot]``).
    :meth:`FakeBackend.sole_positions` reports the latched feet and, for a lifted foot,
    ``A + s``.

CoM: a LIPM (``lipm.Lipm3D`` dynamics, exact for inputs held over a sub-step)
    ``z0`` is the CoM height at the home pose (0.417 m on Polaris), ``m`` the URDF mass
    (6.902 kg).  Per axis ``ẍ = ω² (x − p) + F/m``; a push adds ``F`` (torso frame =
    world frame) for its duration, at the CoM (the LIPM has no rotation, so the push's
    point of application does not matter).  The torso origin in the world is the LIPM
    CoM minus ``c_t`` (kinematics and LIPM stay consistent: ``truth.com − truth.base_pos
    = c_t``).

CoP: ankle strategy, clamped to the support polygon
    The servos hold the posture, so the CoP goes where it brings the CoM back to where
    the joints put it, the *reference* ``r = A + c_t``.  The CoP is the capture-point
    controller ``p = ξ + (k/ω)(ξ − r)`` (``ξ = x + ẋ/ω``), clamped to the support
    polygon (the point of the polygon nearest the wish), held over each sub-step.
    Unclamped it gives ``ξ̇ = −k (ξ − r)``; ``k`` is ``ankle_gain`` (default ω, so the
    CoP wish is ``2ξ − r``).  We chose this over "the CoP is the polygon point nearest
    ``r``" because that pivot makes the LIPM diverge from the slightest offset
    (``ẍ = ω² (x − r)``): nothing would stand.  The difference ``x − r`` is the lean
    the LIPM hides (no tilt is shown before a fall).  With the clamp the model keeps
    the capture-point rule: while ``ξ`` stays inside the polygon the ankle alone
    recovers; once it is outside no CoP in the polygon can stop it and the robot must
    step.  For an impulse ``J`` from rest that is ``J < m ω d`` (``d`` the distance
    from the CoM to the polygon's edge in the push direction), the 0-step bound of
    ``lipm.max_recoverable_impulse``.  Measured on Polaris at 100 Hz (one sub-step per
    tick): a 10 ms push is survived up to 0.98 × the bound (the CoP is held for the
    tick), a 0.1 s push up to 1.10 × (the CoP works during the push); with
    ``imu_rate=1000`` 1.01 × and 1.12 ×.

Fall rule
    The robot falls at the end of a tick where either
    (a) ``ξ`` has been more than ``fall_margin`` (default 2 cm) outside the support
    polygon for ``fall_time`` (the clock restarts whenever a foot touches down); by
    default :data:`FALL_TIME_OMEGA` LIPM time constants, ``fall_time = 2.43 / ω`` with
    the robot's own ω = √(g / z0): 0.5 s on Polaris (ω = 4.85 1/s, its longest step
    pace of Table 3.4, so a recovery step has time to land), less on a robot whose CoM
    is lower, since its capture point runs away faster (e^{ωt}),
    or (b) the CoM is more than ``fall_distance`` (default the foot length) outside the
    polygon.  From then on the robot is a rigid body tipping over the polygon point
    nearest ``ξ`` (the fall edge), toward ``ξ``: ``φ̈ = (g/ρ) sin φ`` for the CoM's
    angle from the vertical about that point (ρ its distance), starting from the CoM's
    velocity along the fall direction (at least 0.2 rad/s; the velocity across it is
    dropped), until the CoM reaches the ground; the rest of the turn to a flat torso
    (tilt 90°) happens about the CoM.  The tilt starts from 0 (the lean the LIPM hid is
    not shown as a jump).  ``truth.other_contact`` is True from the fall on, the torso
    quaternion carries the tilt (so judges using ``tilt > fall_tilt`` see it too), and
    :attr:`fallen`, :attr:`fall_t`, :attr:`fall_direction`, :attr:`fall_reason` say
    when, where and why.  Foot contact flags stay as they were at the fall.  On
    Polaris a 0.1 s push of twice the 0-step bound, standing, falls by rule (b) about
    0.4 s after the push starts, and the torso is flat about 0.35 s later.

IMU (rigid with the torso, reading the CoM's acceleration)
    Specific force ``Rᵀ (a − g)``, g = (0, 0, −9.81): level and still it reads +9.81 on
    z; ``a`` is the CoM acceleration averaged over each IMU period (exact from the
    LIPM), ``R`` the torso tilt (identity until a fall).  Joint motion does not shake
    the IMU (a speed-limited servo would give unbounded finite-difference spikes) and
    the LIPM's CoM height is constant, so ``a_z = 0`` before a fall.  Gyro: the tilt
    rate (zero before a fall).  Noise: ``imu_noise.noise_preset(robot.imu_model)`` (or the
    ``imu_model`` option; ``"ideal"`` for none) at ``imu_rate`` via ``at_rate`` (white
    noise density fixed), one unit's bias drawn from the reset seed.  ``imu_rate``
    (default: the control rate, one sample per tick) gives ``imu_rate · dt`` samples per
    tick; the LIPM is integrated in as many sub-steps (the CoP updated each one).
    ``read().imu`` is the newest sample; :meth:`imu_burst` returns every sample taken
    since the previous ``read()`` (for a detector that wants all of them), and
    :meth:`imu_samples` those of the last ``step()`` (both as the pybullet backend).

Pushes
    :meth:`apply_push` queues a :class:`~polaris_cli.types.Push`; it acts from its
    absolute ``t_start`` for ``duration`` (a window that already passed does nothing).
    Within a sub-step the force is its mean over the sub-step, so the impulse delivered
    is exact whatever the alignment with the ticks.  A point mass has no lever arm:
    ``push.height`` changes nothing here.

Determinism and speed
    Same seed, same calls → bit-identical observations (one ``numpy`` Generator seeded
    at reset, plain float arithmetic).  The hot path is scalar Python on floats.
    Measured on one core of the (shared, loaded) development machine, read + write +
    step per 100 Hz tick: about 20 µs standing, 35 µs with the joints moving (FK each
    tick), 45 µs at ``imu_rate=1000``; so a 5 s trial costs 10-18 ms in the backend
    (60-100 trials/s/core), and about 55 ms with the single-step gait and the control
    loop around it (about half of it theirs).  The Pinocchio model is built once per
    robot and thread (0.2 s) and shared by every FakeBackend of that thread.

What it is not: no angular momentum, no foot roll before the fall, no slipping
(friction is ignored, so the surface only gets recorded), no impacts.  Use the
pybullet backend for anything a figure will quote about a real robot.
"""

from __future__ import annotations

import math
import threading
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from polaris_cli.backends.base import Backend
from polaris_cli.errors import DeviceError, ParameterError
from polaris_cli.imu_noise import check_imu_unit, noise_preset, trial_unit
from polaris_cli.lipm import judge_capture
from polaris_cli.polygon import signed_distance
from polaris_cli.types import G, ImuSample, JointTargets, Observation, Push, SimTruth, Surface

if TYPE_CHECKING:
    from polaris_cli.kinematics import Kinematics
    from polaris_cli.lipm import CaptureVerdict, Lipm3D
    from polaris_cli.robot import RobotSpec

#: longest time step of the rigid-body fall integration (s)
_FALL_H = 1e-3
#: the fall rule's grace in LIPM time constants (fall_time = FALL_TIME_OMEGA / ω): what
#: 0.5 s is on Polaris (ω = √(9.81 / 0.41652) = 4.8531 1/s), so Polaris keeps its 0.5 s
#: exactly (0.5 ω / ω) and a robot with another CoM height gets its own time
FALL_TIME_OMEGA = 2.4265456182077227


# --------------------------------------------------------------------------- geometry


def _hull(points: list[tuple[float, float]]) -> list[tuple[float, float]]:
    """Counter-clockwise convex hull (Andrew's monotone chain) of a few 2-D points.

    Points are snapped to a 1 nm grid and collinear points dropped with an exact test:
    an absolute tolerance on the cross product would drop a real corner when two
    corners differ by float noise (1e-17 m) in x, as side-by-side soles from FK do.
    """
    pts = sorted({(round(x, 9), round(y, 9)) for x, y in points})
    if len(pts) <= 2:
        return pts

    def cross(o: tuple[float, float], a: tuple[float, float], b: tuple[float, float]) -> float:
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    lower: list[tuple[float, float]] = []
    for p in pts:
        while len(lower) >= 2 and cross(lower[-2], lower[-1], p) <= 0.0:
            lower.pop()
        lower.append(p)
    upper: list[tuple[float, float]] = []
    for p in reversed(pts):
        while len(upper) >= 2 and cross(upper[-2], upper[-1], p) <= 0.0:
            upper.pop()
        upper.append(p)
    return lower[:-1] + upper[:-1]


def _edges(poly: list[tuple[float, float]]) -> tuple[tuple[float, ...], ...]:
    """Per edge (ax, ay, ex, ey, 1/|e|²) of a CCW polygon, for :func:`_outside`."""
    out = []
    n = len(poly)
    for i in range(n):
        ax, ay = poly[i]
        bx, by = poly[(i + 1) % n]
        ex, ey = bx - ax, by - ay
        out.append((ax, ay, ex, ey, 1.0 / max(ex * ex + ey * ey, 1e-300)))
    return tuple(out)


def _outside(edges: tuple[tuple[float, ...], ...], px: float, py: float
             ) -> tuple[float, float, float]:
    """(distance outside, nearest x, nearest y) of a point to a convex CCW polygon.

    ``(0.0, px, py)`` when the point is inside or on the boundary.
    """
    for ax, ay, ex, ey, _ in edges:
        if ex * (py - ay) - ey * (px - ax) < 0.0:
            break
    else:
        return 0.0, px, py
    best = math.inf
    nx = ny = 0.0
    for ax, ay, ex, ey, inv in edges:
        rx, ry = px - ax, py - ay
        t = (rx * ex + ry * ey) * inv
        t = 0.0 if t < 0.0 else (1.0 if t > 1.0 else t)
        cx, cy = ax + t * ex, ay + t * ey
        d2 = (px - cx) ** 2 + (py - cy) ** 2
        if d2 < best:
            best, nx, ny = d2, cx, cy
    return math.sqrt(best), nx, ny


def _foot_corners(x: float, y: float, yaw: float, toe: float, heel: float, half_w: float
                  ) -> list[tuple[float, float]]:
    """Corners of a sole rectangle (as polygon.foot_rectangle), world x y."""
    c, s = math.cos(yaw), math.sin(yaw)
    out = []
    for lx, ly in ((toe, half_w), (-heel, half_w), (-heel, -half_w), (toe, -half_w)):
        out.append((x + c * lx - s * ly, y + s * lx + c * ly))
    return out


# --------------------------------------------------------------------------- shared model


class _RobotModel:
    """What a robot costs to build once: Pinocchio model, mass, home CoM height."""

    def __init__(self, robot: RobotSpec) -> None:
        from polaris_cli.kinematics import Kinematics

        self.kin: Kinematics = Kinematics(robot)
        kin = self.kin
        self.mass = kin.total_mass()
        home = robot.home_q
        c = kin.fk_com_fast(home)
        left, right = kin.sole_positions_fast()
        self.com_home_t = (float(c[0]), float(c[1]), float(c[2]))
        self.z0 = kin.home_com_height()
        torso = kin.frame_pose(home, robot.frames["torso"])
        imu = kin.frame_pose(home, robot.frames["imu"])
        r_ti = torso.rotation.T @ imu.rotation  # IMU axes in the torso frame
        self.imu_rot = None if np.allclose(r_ti, np.eye(3), atol=1e-12) else r_ti.copy()
        self.vmax = np.array([robot.servo_models[j.servo_model].no_load_speed
                              for j in robot.joints])


_MODELS: dict[tuple[Any, ...], _RobotModel] = {}


def _model_for(robot: RobotSpec) -> _RobotModel:
    key = (str(robot.urdf_path), robot.name, tuple(robot.joint_names),
           tuple(sorted(robot.frames.items())), robot.home_q.tobytes(),
           tuple(j.servo_model for j in robot.joints), robot.servo_voltage,
           threading.get_ident())
    m = _MODELS.get(key)
    if m is None:
        m = _MODELS[key] = _RobotModel(robot)
    return m


# --------------------------------------------------------------------------- backend


class FakeBackend(Backend):
    """Reduced-order model: servo-speed joints, LIPM CoM over latched feet, sim IMU.

    Options (keyword): ``dt`` control period (default ``1/robot.control_hz``);
    ``imu_rate`` IMU samples per second (default the control rate; a whole multiple of
    it); ``imu_model`` overrides robot.toml ``[imu] model`` ("ideal" = no noise);
    ``ankle_gain`` k (1/s) of the ankle-strategy CoP (default ω); ``contact_tol`` (m,
    default 0.005); ``fall_margin`` (m, 0.02), ``fall_time`` (s, default
    :data:`FALL_TIME_OMEGA` / ω: 0.5 s on Polaris) and ``fall_distance`` (m, default the
    foot length) of the fall rule; ``truth`` put
    SimTruth in every read (default on).  See the module docstring for the model.
    """

    name: ClassVar[str] = "fake"
    description: ClassVar[str] = "reduced-order LIPM, no physics engine; for tests and demos"
    #: stored with every result this backend produces
    model_label: ClassVar[str] = "reduced-order LIPM (fake backend)"
    #: the joints reach their targets under any load: gaits switch sag feed-forward off
    servo_sag: ClassVar[bool] = False

    def __init__(self, dt: float | None = None, *, imu_rate: float | None = None,
                 imu_model: str | None = None, ankle_gain: float | None = None,
                 contact_tol: float = 0.005, fall_margin: float = 0.02,
                 fall_time: float | None = None, fall_distance: float | None = None,
                 truth: bool = True, imu_unit: str = "robot") -> None:
        for label, v, unit in (("dt", dt, "s"), ("imu_rate", imu_rate, "Hz"),
                               ("ankle_gain", ankle_gain, "1/s"),
                               ("fall_distance", fall_distance, "m")):
            if v is not None and not (math.isfinite(v) and v > 0):
                raise ParameterError(f"fake backend {label} = {v} {unit}; it must be > 0")
        if fall_time is not None and not (math.isfinite(fall_time) and fall_time >= 0):
            raise ParameterError(f"fake backend fall_time = {fall_time} s; it must be >= 0")
        for label, v, unit in (("contact_tol", contact_tol, "m"),
                               ("fall_margin", fall_margin, "m")):
            if not (math.isfinite(v) and v >= 0):
                raise ParameterError(f"fake backend {label} = {v} {unit}; it must be >= 0")
        self._dt_override = dt
        self.imu_rate_opt, self.imu_model_opt = imu_rate, imu_model
        self.imu_unit = check_imu_unit(imu_unit)  # imu_noise.IMU_UNITS
        self.ankle_gain_opt = ankle_gain
        self.contact_tol, self.fall_margin = contact_tol, fall_margin
        self.fall_time_opt = fall_time
        self.fall_time = 0.5 if fall_time is None else fall_time  # until reset: ω
        self.fall_distance_opt = fall_distance
        self.want_truth = truth
        self.robot: RobotSpec | None = None
        self._obs: Observation | None = None

    # ------------------------------------------------------------------ set-up
    def reset(self, robot: RobotSpec, surface: Surface, seed: int) -> Observation:

        model = _model_for(robot)
        self._m = model
        self.robot, self.surface, self.seed = robot, surface, seed
        self.dt = float(self._dt_override or 1.0 / robot.control_hz)
        rate = float(self.imu_rate_opt or 1.0 / self.dt)
        n_sub = round(rate * self.dt)
        if n_sub < 1 or abs(n_sub - rate * self.dt) > 1e-6:
            raise ParameterError(
                f"fake backend imu_rate = {rate:g} Hz is not a whole multiple of the control "
                f"rate {1.0 / self.dt:g} Hz; choose e.g. {1.0 / self.dt:g} or "
                f"{10.0 / self.dt:g} Hz")
        self.imu_rate = rate
        self._n_sub = n_sub
        self._h = self.dt / n_sub
        self.mass, self.z0 = model.mass, model.z0
        self.w = math.sqrt(G / self.z0)
        self.fall_time = (FALL_TIME_OMEGA / self.w if self.fall_time_opt is None
                          else float(self.fall_time_opt))
        self.ankle_gain = float(self.ankle_gain_opt or self.w)
        self._kw = self.ankle_gain / self.w
        self._ch, self._sh = math.cosh(self.w * self._h), math.sinh(self.w * self._h)
        foot = robot.foot
        self._foot = (foot.toe, foot.heel, foot.width / 2.0)
        self.fall_distance = float(self.fall_distance_opt or foot.length)

        # IMU noise: one unit's bias from the seed, then white noise per sample
        self.rng = np.random.default_rng(seed)
        name = self.imu_model_opt or robot.imu_model
        if name in ("ideal", "none"):
            self.noise = None
            self._bias = np.zeros(6)
            self._sigma = np.zeros(6)
        else:
            self.noise = noise_preset(name).at_rate(rate).draw_unit(
                self.rng, trial_unit(self.imu_unit, robot.name, name))
            self._bias = np.array(self.noise.acc_bias + self.noise.gyro_bias)
            self._sigma = np.array(self.noise.acc_noise + self.noise.gyro_noise)

        # joints
        self.n_tick = 0
        self.t = 0.0
        self.q = robot.home_q.copy()
        self.dq = np.zeros_like(self.q)
        self.goal = self.q.copy()
        self._vstep = model.vmax * self.dt
        self._vstep_neg = -self._vstep
        self._inv_dt = 1.0 / self.dt
        self._lower, self._upper = robot.lower, robot.upper
        self._fk()

        # CoM, feet, support
        cx, cy, _ = self._ct
        self._x, self._y, self._vx, self._vy = cx, cy, 0.0, 0.0  # torso starts at (0, 0)
        self._px, self._py = cx, cy
        self._contact = [False, False]
        self._feet: list[tuple[float, float, float]] = [(0.0, 0.0, 0.0), (0.0, 0.0, 0.0)]
        self._edges: tuple[tuple[float, ...], ...] = ()
        self._poly: list[tuple[float, float]] = []
        self._pushes: list[tuple[float, float, float, float]] = []
        self._out_ticks = 0
        self.touchdowns = 0
        self._update_contacts()
        self._ref = self._reference()
        self._base = self._base_now()
        self._base_vel = (0.0, 0.0, 0.0)
        self._com_vz = 0.0

        # falling
        self.fallen = False
        self.fall_t: float | None = None
        self.fall_reason = ""
        self.fall_direction: np.ndarray | None = None
        self._tilt, self._tilt_rate, self._lying = 0.0, 0.0, False
        self._axis = (0.0, 1.0, 0.0)

        self._last: tuple[ImuSample, ...] = ()
        self._pending: list[ImuSample] = []
        self._burst: tuple[ImuSample, ...] = ()
        self._emit_imu([0.0], [0.0], [0.0], [0.0], [0.0], [0.0], [0.0], 0.0)
        self._obs = None
        return self.read()

    def _require(self) -> RobotSpec:
        if self.robot is None:
            raise DeviceError("fake backend used before reset(); call reset(robot, surface, seed)")
        return self.robot

    def _fk(self) -> None:
        """CoM and soles (torso frame) for the current q, read at once (shared model)."""
        kin = self._m.kin
        c = kin.fk_com_fast(self.q)
        left, right = kin.sole_positions_fast()
        self._ct = (float(c[0]), float(c[1]), float(c[2]))
        self._soles = ((float(left[0]), float(left[1]), float(left[2])),
                       (float(right[0]), float(right[1]), float(right[2])))

    def _sole_yaws(self) -> tuple[float, float]:
        """Yaw of each sole for the current q (FK again: only when a foot lands)."""
        kin = self._m.kin
        kin.fk_com_fast(self.q)
        kin.sole_positions_fast()  # places the two sole frames
        of = kin.data.oMf
        out = []
        for side in ("left", "right"):
            rot = of[kin._sole_fid[side]].rotation
            out.append(math.atan2(float(rot[1, 0]), float(rot[0, 0])))
        return out[0], out[1]

    # ------------------------------------------------------------------ support
    def _update_contacts(self) -> None:
        """Which feet touch; latch the world place of each foot that comes down."""
        (lx, ly, lz), (rx, ry, rz) = self._soles
        zmin = lz if lz < rz else rz
        was = self._contact
        # hysteresis: down within contact_tol of the lowest sole, up beyond twice that
        tl = self.contact_tol * (2.0 if was[0] else 1.0)
        tr = self.contact_tol * (2.0 if was[1] else 1.0)
        now = (lz - zmin <= tl, rz - zmin <= tr)
        if now[0] == was[0] and now[1] == was[1]:
            return
        # a landing foot goes where the legs put it relative to the feet that were down
        if was[0] or was[1]:
            tx, ty = self._anchor(was)
        else:  # reset: the torso origin starts above the world origin
            tx, ty = self._x - self._ct[0], self._y - self._ct[1]
        yaws = None
        for i, (sx, sy) in enumerate(((lx, ly), (rx, ry))):
            if now[i] and not was[i]:
                if yaws is None:
                    yaws = self._sole_yaws()
                self._feet[i] = (tx + sx, ty + sy, yaws[i])
                if self.n_tick > 0:
                    self.touchdowns += 1
                    self._out_ticks = 0  # a new support: a new chance to capture
        self._contact = [now[0], now[1]]
        toe, heel, hw = self._foot
        pts: list[tuple[float, float]] = []
        for i in (0, 1):
            if now[i]:
                fx, fy, fyaw = self._feet[i]
                pts += _foot_corners(fx, fy, fyaw, toe, heel, hw)
        self._poly = _hull(pts)
        self._edges = _edges(self._poly)

    def _anchor(self, feet: tuple[bool, bool] | list[bool]) -> tuple[float, float]:
        """Torso origin (world x y) as the legs place it over the latched ``feet``: the
        mean over them of (foot world position − its sole offset in the torso frame)."""
        sx = sy = 0.0
        n = 0
        for i in (0, 1):
            if feet[i]:
                fx, fy, _ = self._feet[i]
                s = self._soles[i]
                sx += fx - s[0]
                sy += fy - s[1]
                n += 1
        return sx / n, sy / n

    def _reference(self) -> tuple[float, float]:
        """Where the joints put the CoM, given the latched feet (world x y)."""
        tx, ty = self._anchor(self._contact)
        return tx + self._ct[0], ty + self._ct[1]

    def _base_now(self) -> tuple[float, float, float]:
        """Torso origin in the world (upright): LIPM CoM minus the kinematic CoM."""
        zmin = min(self._soles[0][2], self._soles[1][2])
        return self._x - self._ct[0], self._y - self._ct[1], -zmin

    # ------------------------------------------------------------------ Backend
    def read(self) -> Observation:
        self._require()
        if self._pending:
            self._burst = tuple(self._pending)
            self._pending = []
        else:
            self._burst = ()
        if self._obs is None:
            self._obs = Observation(self.t, self.q.copy(), self.dq.copy(), self._last[-1],
                                    self._truth() if self.want_truth else None)
        return self._obs

    def imu_burst(self) -> tuple[ImuSample, ...]:
        """IMU samples taken since the read() before the last one, up to the last one.

        A loop that reads once per tick gets ``imu_rate · dt`` samples, oldest first,
        the last being ``read().imu``; a second read() without a step() leaves it empty.
        """
        return self._burst

    def imu_samples(self) -> tuple[ImuSample, ...]:
        """The IMU samples of the last step() (the reset's one sample before any)."""
        return self._last

    def write(self, targets: JointTargets) -> None:
        self._require()
        q = np.asarray(targets.q, dtype=float)
        if q.shape != self.q.shape:
            raise ParameterError(f"joint targets have shape {q.shape}; robot "
                                 f"'{self.robot.name}' has {self.q.size} joints")
        self.goal = np.minimum(np.maximum(q, self._lower), self._upper)  # robot.clamp

    def apply_push(self, push: Push) -> None:
        """Queue a push: its force (torso frame = world) from ``t_start`` for ``duration``."""
        self._require()
        if not (push.duration > 0 and push.force >= 0 and math.isfinite(push.force)):
            raise ParameterError(f"push of {push.force} N for {push.duration} s; need "
                                 "force >= 0 and duration > 0")
        f = push.force_vector()
        self._pushes.append((float(push.t_start), float(push.t_start + push.duration),
                             float(f[0]), float(f[1])))

    def step(self) -> None:
        self._require()
        move = self.goal - self.q
        np.minimum(move, self._vstep, out=move)
        np.maximum(move, self._vstep_neg, out=move)
        base_old = self._base
        com_z_old = base_old[2] + self._ct[2] if not self.fallen else self._fall_com[2]
        if move.any():
            self.q = self.q + move
            self._fk()
        self.dq = move * self._inv_dt
        t0 = self.n_tick * self.dt
        if self.fallen:
            self._step_fallen(t0)
        else:
            self._step_lipm(t0)
        self.n_tick += 1
        self.t = self.n_tick * self.dt
        if not self.fallen:
            self._base = self._base_now()
            self._check_fall()
            com_z = self._base[2] + self._ct[2]
        else:
            self._base = self._fallen_base()
            com_z = self._fall_com[2]
        b = self._base
        self._base_vel = ((b[0] - base_old[0]) / self.dt, (b[1] - base_old[1]) / self.dt,
                          (b[2] - base_old[2]) / self.dt)
        self._com_vz = (com_z - com_z_old) / self.dt
        self._obs = None

    # ------------------------------------------------------------------ dynamics
    def _push_force(self, ta: float, tb: float) -> tuple[float, float]:
        """Mean push force (N, world x y) over [ta, tb)."""
        fx = fy = 0.0
        inv = 1.0 / (tb - ta)
        for s, e, px, py in self._pushes:
            ov = (e if e < tb else tb) - (s if s > ta else ta)
            if ov > 0.0:
                fx += px * ov * inv
                fy += py * ov * inv
        return fx, fy

    def _step_lipm(self, t0: float) -> None:
        self._update_contacts()
        rx, ry = self._ref = self._reference()
        w, kw, ch, sh, h = self.w, self._kw, self._ch, self._sh, self._h
        w2m = 1.0 / (self.mass * w * w)
        edges = self._edges
        x, y, vx, vy = self._x, self._y, self._vx, self._vy
        n = self._n_sub
        ax_l, ay_l, t_l = [0.0] * n, [0.0] * n, [0.0] * n
        for i in range(n):
            ta = t0 + i * h
            xi, yi = x + vx / w, y + vy / w
            wx, wy = xi + kw * (xi - rx), yi + kw * (yi - ry)
            _, px, py = _outside(edges, wx, wy)
            fx, fy = self._push_force(ta, ta + h) if self._pushes else (0.0, 0.0)
            ox, oy = px - fx * w2m, py - fy * w2m  # the force shifts the pivot
            relx, rely = x - ox, y - oy
            nvx = relx * w * sh + vx * ch
            nvy = rely * w * sh + vy * ch
            x, y = ox + relx * ch + vx / w * sh, oy + rely * ch + vy / w * sh
            ax_l[i], ay_l[i] = (nvx - vx) / h, (nvy - vy) / h
            vx, vy = nvx, nvy
            t_l[i] = ta + h
        self._x, self._y, self._vx, self._vy = x, y, vx, vy
        self._px, self._py = px, py
        if self._pushes:
            tend = t0 + n * h
            self._pushes = [p for p in self._pushes if p[1] > tend + 1e-12]
        zeros = [0.0] * n
        self._emit_imu(t_l, ax_l, ay_l, zeros, zeros, zeros, zeros, 0.0)

    def _check_fall(self) -> None:
        edges = self._edges
        dxi, nx, ny = _outside(edges, self._x + self._vx / self.w, self._y + self._vy / self.w)
        self._out_ticks = self._out_ticks + 1 if dxi > self.fall_margin else 0
        dcom, cnx, cny = _outside(edges, self._x, self._y)
        reason = ""
        if self._out_ticks * self.dt >= self.fall_time - 1e-9:
            reason = (f"capture point {dxi * 100:.1f} cm outside the support polygon for "
                      f"{self._out_ticks * self.dt:.2f} s (> {self.fall_margin * 100:.1f} cm "
                      f"for {self.fall_time:.2f} s)")
        elif dcom > self.fall_distance:
            reason = (f"CoM {dcom * 100:.1f} cm outside the support polygon "
                      f"(> {self.fall_distance * 100:.1f} cm)")
        if reason:
            self._start_fall(reason, dxi, nx, ny, dcom, cnx, cny)

    def _start_fall(self, reason: str, dxi: float, nx: float, ny: float, dcom: float,
                    cnx: float, cny: float) -> None:
        xi_x, xi_y = self._x + self._vx / self.w, self._y + self._vy / self.w
        # the fall edge: the polygon point nearest the capture point (or the CoM)
        if dxi > 0.0:
            ex, ey, ux, uy = nx, ny, xi_x - nx, xi_y - ny
        else:
            ex, ey, ux, uy = cnx, cny, self._x - cnx, self._y - cny
        norm = math.hypot(ux, uy)
        if norm < 1e-12:  # degenerate: fall the way the CoM moves, or forward
            ux, uy = self._vx, self._vy
            norm = math.hypot(ux, uy)
            if norm < 1e-12:
                ux, uy, norm = 1.0, 0.0, 1.0
        ux, uy = ux / norm, uy / norm
        com = (self._x, self._y, self._base[2] + self._ct[2])
        along = (com[0] - ex) * ux + (com[1] - ey) * uy
        rho = math.hypot(along, com[2])
        self._fall_pivot = (ex, ey, 0.0)
        self._fall_r0 = (com[0] - ex, com[1] - ey, com[2])  # CoM relative to the edge
        self._fall_rho = rho
        self._fall_phi0 = math.atan2(along, com[2])
        v_along = self._vx * ux + self._vy * uy
        self._tilt = 0.0
        self._tilt_rate = max(v_along * math.cos(self._fall_phi0) / rho, 0.2)
        self._axis = (-uy, ux, 0.0)
        # from here the CoM moves on a circle about the edge (its LIPM velocity across
        # the fall direction is dropped)
        self._fall_com, self._fall_vel = self._fall_state()
        self.fallen = True
        self.fall_t = self.t
        self.fall_reason = reason
        self.fall_direction = np.array([ux, uy])
        self._lying = False

    def _rotate(self, v: tuple[float, float, float], angle: float, inverse: bool = False
                ) -> tuple[float, float, float]:
        """Rodrigues: ``v`` turned by ``angle`` about the fall axis (or back, ``inverse``)."""
        ax, ay, az = self._axis
        c, s = math.cos(angle), math.sin(angle)
        if inverse:
            s = -s
        vx, vy, vz = v
        cx, cy, cz = ay * vz - az * vy, az * vx - ax * vz, ax * vy - ay * vx
        dot = (ax * vx + ay * vy + az * vz) * (1.0 - c)
        return (vx * c + cx * s + ax * dot, vy * c + cy * s + ay * dot,
                vz * c + cz * s + az * dot)

    def _fall_state(self) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        """CoM position and velocity (world) for the current tilt and tilt rate.

        The CoM turns with the body about the edge until it reaches the ground (its
        angle from the vertical φ0 + tilt = 90°); the rest of the turn to a flat torso
        happens about the CoM.
        """
        cap = 0.5 * math.pi - self._fall_phi0
        turn = self._tilt if self._tilt < cap else cap
        wr = self._tilt_rate if self._tilt < cap else 0.0
        r = self._rotate(self._fall_r0, turn)
        ex, ey, ez = self._fall_pivot
        ax, ay, az = self._axis
        vel = (wr * (ay * r[2] - az * r[1]), wr * (az * r[0] - ax * r[2]),
               wr * (ax * r[1] - ay * r[0]))
        return (ex + r[0], ey + r[1], ez + r[2]), vel

    def _step_fallen(self, t0: float) -> None:
        n, h = self._n_sub, self._h
        m = max(1, math.ceil(h / _FALL_H - 1e-9))
        hh = h / m
        k = G / self._fall_rho
        phi0 = self._fall_phi0
        end = 0.5 * math.pi
        out: list[list[float]] = [[0.0] * n for _ in range(7)]
        for i in range(n):
            v_start = self._fall_vel
            for _ in range(m):
                if self._lying:
                    break
                phi = self._tilt + phi0
                if phi < end:  # rigid tipping about the edge; it keeps going over
                    self._tilt_rate += hh * k * max(math.sin(phi), 0.05)
                self._tilt += hh * self._tilt_rate
                if self._tilt >= end:
                    self._tilt, self._tilt_rate, self._lying = end, 0.0, True
            self._fall_com, self._fall_vel = self._fall_state()
            out[0][i] = t0 + (i + 1) * h
            for j in range(3):
                out[1 + j][i] = (self._fall_vel[j] - v_start[j]) / h
                out[4 + j][i] = self._tilt_rate * self._axis[j]
        self._emit_imu(out[0], out[1], out[2], out[3], out[4], out[5], out[6], self._tilt)
        self._x, self._y = self._fall_com[0], self._fall_com[1]
        self._vx, self._vy = self._fall_vel[0], self._fall_vel[1]

    def _fallen_base(self) -> tuple[float, float, float]:
        r = self._rotate(self._ct, self._tilt)
        c = self._fall_com
        return c[0] - r[0], c[1] - r[1], c[2] - r[2]

    # ------------------------------------------------------------------ IMU
    def _emit_imu(self, ts: list[float], ax: list[float], ay: list[float], az: list[float],
                  gx: list[float], gy: list[float], gz: list[float], tilt: float) -> None:
        """Turn world accelerations (gravity not included) and rates into IMU samples."""
        n = len(ts)
        if n == 1 and tilt == 0.0 and self._m.imu_rot is None:  # the common tick
            v = np.array((ax[0], ay[0], az[0] + G, gx[0], gy[0], gz[0]))
            if self.noise is not None:
                v += self._bias + self.rng.standard_normal(6) * self._sigma
            sample = ImuSample(ts[0], v[:3], v[3:])
            self._last = (sample,)
            self._pending.append(sample)
            return
        if tilt == 0.0:
            rows = [(ax[i], ay[i], az[i] + G, gx[i], gy[i], gz[i]) for i in range(n)]
        else:
            rows = []
            for i in range(n):
                a = self._rotate((ax[i], ay[i], az[i] + G), tilt, inverse=True)
                g = self._rotate((gx[i], gy[i], gz[i]), tilt, inverse=True)
                rows.append(a + g)
        true = np.array(rows)
        if self._m.imu_rot is not None:
            r = self._m.imu_rot
            true[:, :3] = true[:, :3] @ r
            true[:, 3:] = true[:, 3:] @ r
        if self.noise is not None:
            true += self._bias + self.rng.standard_normal((n, 6)) * self._sigma
        samples = tuple(ImuSample(ts[i], true[i, :3], true[i, 3:]) for i in range(n))
        self._last = samples
        self._pending.extend(samples)

    # ------------------------------------------------------------------ truth
    def _quat(self) -> np.ndarray:
        if self._tilt == 0.0:
            return np.array([0.0, 0.0, 0.0, 1.0])
        s = math.sin(0.5 * self._tilt)
        ax, ay, az = self._axis
        return np.array([ax * s, ay * s, az * s, math.cos(0.5 * self._tilt)])

    def _truth(self) -> SimTruth:
        if self.fallen:
            com, vel = self._fall_com, self._fall_vel
            wr = self._tilt_rate
            ang = (wr * self._axis[0], wr * self._axis[1], 0.0)
        else:
            com = (self._x, self._y, self._base[2] + self._ct[2])
            vel = (self._vx, self._vy, self._com_vz)
            ang = (0.0, 0.0, 0.0)
        return SimTruth(
            base_pos=np.array(self._base), base_quat=self._quat(),
            base_lin_vel=np.array(self._base_vel), base_ang_vel=np.array(ang),
            com=np.array(com), com_vel=np.array(vel),
            foot_contacts=(self._contact[0], self._contact[1]),
            other_contact=self.fallen,
        )

    # ------------------------------------------------------------------ extras
    @property
    def capture_point(self) -> np.ndarray:
        """ξ = x + ẋ/ω of the LIPM, world x y (m)."""
        return np.array([self._x + self._vx / self.w, self._y + self._vy / self.w])

    @property
    def capture_margin(self) -> float:
        """Signed distance (m) of ξ to the support polygon: negative inside (slow path)."""

        return signed_distance(self.capture_point, self.support_polygon())

    @property
    def cop(self) -> np.ndarray:
        """The CoP of the last LIPM sub-step, world x y (m)."""
        return np.array([self._px, self._py])

    @property
    def reference(self) -> np.ndarray:
        """Where the joints put the CoM over the latched feet (the CoP's target), world x y."""
        return np.array(self._ref)

    def support_polygon(self) -> np.ndarray:
        """Convex hull (k, 2), counter-clockwise, of the latched soles, world x y (m)."""
        self._require()
        return np.array(self._poly, dtype=float).reshape(-1, 2)

    def sole_positions(self) -> np.ndarray:
        """(2, 3) world positions of the left and right sole frames.

        A foot on the ground reports its latched x, y (fake feet never slip); a lifted
        foot is where the legs put it relative to the feet on the ground (where it
        would land), not relative to the LIPM-displaced torso.
        """
        self._require()
        out = np.empty((2, 3))
        b = self._base
        if not self.fallen:
            tx, ty = self._anchor(self._contact)
        for i in (0, 1):
            s = self._soles[i]
            if self.fallen:
                r = self._rotate((s[0], s[1], s[2]), self._tilt)
                out[i] = (b[0] + r[0], b[1] + r[1], b[2] + r[2])
            elif self._contact[i]:
                fx, fy, _ = self._feet[i]
                out[i] = (fx, fy, b[2] + s[2])
            else:
                out[i] = (tx + s[0], ty + s[1], b[2] + s[2])
        return out

    @property
    def lipm(self) -> Lipm3D:
        """A :class:`~polaris_cli.lipm.Lipm3D` holding the model's current state (a copy)."""
        from polaris_cli.lipm import Lipm3D

        self._require()
        return Lipm3D(z0=self.z0, mass=self.mass, g=G, com=np.array([self._x, self._y]),
                      com_vel=np.array([self._vx, self._vy]),
                      cop=np.array([self._px, self._py]), t=self.t)

    @property
    def kinematics(self) -> Kinematics:
        """The Pinocchio model this backend shares with every FakeBackend of its thread."""
        self._require()
        return self._m.kin

    def verdict(self, n_steps: int = 0, l_max: float = 0.0, dt_step: float = 0.3
                ) -> CaptureVerdict:
        """``lipm.judge_capture`` on the current state and support polygon (slow path)."""

        return judge_capture((self._x, self._y), (self._vx, self._vy), self.support_polygon(),
                             self.z0, n_steps, l_max, dt_step, G)
