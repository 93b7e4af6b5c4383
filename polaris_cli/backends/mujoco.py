"""The MuJoCo backend: the second physics engine, with pybullet's servo, IMU and pushes.

A figure that holds in one physics engine only is a property of that engine; this
backend runs the same robot, servo model, IMU model, surfaces and pushes in MuJoCo
(``pip install 'polaris-cli[mujoco]'``) so that a controller can be checked in both.

What is the same as backends/pybullet.py (shared code, not a copy)
------------------------------------------------------------------
* The servo model: :class:`polaris_cli.servos.ServoBank` (duty ``clip(K/τ_stall · e,
  ±1)``, back-EMF, the torque-speed envelope, ``servo_gains`` from the MX control
  table), evaluated at every physics sub-step (default 500 Hz) on the joint state
  after the previous one; the same ``p_gain`` / ``d_gain`` / ``torque_scale`` options.
  The torque goes in as a generalised force on the joint (``qfrc_applied``; no MuJoCo
  actuator, so no force range clips it, as pybullet's TORQUE_CONTROL does not).
* The armature values :data:`polaris_cli.servos.ARMATURE`, the URDF's joint damping
  (0.1 N·m·s/rad of gear friction), joint limits and masses (``mass_scale`` in the
  same body order as pybullet's links), encoder quantisation of the reading.
* The IMU: :class:`polaris_cli.backends.sim_common.ImuUnit` (finite difference of the
  IMU link's world velocity over one sample period, ``f = Rᵀ (a − g)``, the seeded
  unit's bias and noise, saturation), at the URDF's ``imu`` link.
* The settle: ``settle`` s holding ``gait.standing_targets`` after placing the robot
  on its soles in the home pose, then t = 0; resets restore the settled state.
* Pushes: force in the torso frame, turned by the torso's yaw into the world and
  kept horizontal, at the bottom of the torso's collision box (``push.force_height``:
  the torso origin on Polaris) raised by ``push.height``, from ``t_start``
  for ``duration``, every sub-step; pile drag on deep surfaces (turf).
* Sim truth: torso origin pose, the torso's (CoM) velocity, whole-body CoM and its
  velocity, foot contacts, anything else on the ground; :meth:`fallen` is the same
  test (a body other than the feet on the ground, or tilt > ``fall_tilt``).

The model: the URDF compiled by MuJoCo's own importer at load time (``MjSpec``, with
``fusestatic`` off so that the ``imu`` and sole links stay bodies), a free joint on
the torso, a ground plane, no self-collision (as in pybullet: the soles touch edge to
edge at the default stance).

Where it differs from pybullet, and why
---------------------------------------
Contact model.  MuJoCo's contacts are soft constraints: the solver drives each
contact's acceleration toward ``aref = −B·v − K·d·r`` with a regulariser ``R =
(1 − d)/d · Â`` (``d`` the impedance, ``Â`` MuJoCo's constant estimate of the
contact's inverse inertia, from ``body_invweight0``).  Giving MuJoCo the surface's
numbers as they stand (``solref = (−k, −c)``) would be wrong by units: MuJoCo's
"direct" stiffness is an acceleration per metre (1/s²), not N/m.

* Soft surfaces (``contact_stiffness`` > 0: carpet, turf).  pybullet turns the
  per-body numbers into one spring-damper per contact point, solved implicitly
  (Bullet's ERP/CFM: ``f = −k r_{n+1} − c v_{n+1}``), with ground and sole combined as
  Bullet combines them: stiffness in series (k/2 when both bodies carry k) and
  damping summed (2c) (btManifoldResult::calculateCombinedContactStiffness/Damping).
  That is the surface the measured sinkages of surfaces.py describe (turf: 8 points
  × 4e3 N/m × 2.2 mm = 70 N = Polaris's weight).  Here the same law is built into
  MuJoCo's contact, exactly: with ``B = 1/h``, ``R = 1/(h (c' + h k'))`` and ``K·d =
  k'/(h (c' + h k'))`` (k' = k/2, c' = 2c, h the time step) the solver's normal force
  of each contact is ``−k' r_{n+1} − c' v_{n+1}``, Bullet's implicit spring-damper.
  ``R`` fixes the impedance ``d = h(c'+hk')Â / (1 + h(c'+hk')Â)`` from the sole
  bodies' ``Â`` (0.77 on turf, 0.83 on carpet at 500 Hz), given as a flat ``solimp``
  (no depth dependence); ``solref = (−K d², −d/h)`` (MuJoCo divides by ``d²`` and
  ``d``).  The calibration is for the soles; another body that touches the ground
  (a fall) gets the same ``solref``, a stiffness scaled by its own ``Â``.
* Rigid surfaces (concrete): the stiffest contact MuJoCo resolves at the time step,
  a critically damped time constant of 2 steps (``solref = (2h, 1)``, MuJoCo's stated
  stability limit; default ``solimp`` 0.9-0.95).  MuJoCo's default time constant,
  0.02 s, is a general-purpose soft contact: walking in place a footfall sank 2.5 mm
  into it, deeper than into carpet (1.9 mm); with 2h the soles sink 0.02 mm standing
  and 0.10 mm at most walking in place (pybullet's concrete: 0.01 and 0.15 mm).
  Chosen on those depths, not on any walking or push outcome.
* Contact points: box against plane, up to 4 corner points per foot, as Bullet's
  box-box manifold; the ground is MuJoCo's infinite plane (cheap in MuJoCo; pybullet
  uses a 100 m box for its broadphase).  A foot "touches" (``SimTruth.foot_contacts``)
  when MuJoCo has a contact for it, that is when it penetrates; pybullet's contact
  points also include those within its contact-breaking threshold (a few mm).

Friction.  MuJoCo's elliptic cone, the Coulomb cone itself (pybullet: two
independent friction directions, each limited to μ·f_n, a square cone up to √2
wider on the diagonal); μ is the surface's ``lateral_friction`` (pybullet multiplies
it by the feet's 1.0).  MuJoCo's friction is regularised too (a stuck contact
creeps at ``R_t·f_t`` per step); ``impratio`` = 100 (``R_t = R/100``) makes it as
near Bullet's hard friction constraint as the solver allows: a stuck sole under
10 N of tangential load per corner creeps ≈ 0.1 mm/s on turf.  Rolling and spinning
friction (2 mm on turf, 0.5 mm on carpet, per point) are not modelled (``condim`` 3):
the four corner points already resist the sole's roll and spin with 5-11 cm of
lever.  Restitution is not modelled (every built-in surface has 0).

Solver and integrator.  MuJoCo's Newton solver (100 iterations, tolerance 1e-8, to
convergence in practice) on the convex contact problem, against Bullet's projected
Gauss-Seidel (50 iterations).  Semi-implicit Euler in both at the same step; MuJoCo
integrates the joint damping implicitly (``eulerdamp``), Bullet explicitly (0.1
N·m·s/rad: negligible either way next to the servo's 1.7 N·m·s/rad of back-EMF,
which both evaluate explicitly in the servo model).

Armature.  MuJoCo has the reflected rotor inertia itself (``dof_armature``: added to
the joint's own diagonal of the mass matrix, the exact rotor model); pybullet adds it
to the child link's inertia about the axis, which over-counts the coupling when the
parent turns about the same axis.  That difference is why the engines' robots respond
differently to the same push (measured in session 15, ``benchmarks/engine_response.py``):
the armature on the links is inertia the whole body carries when it tips with its
joints held (Σ ≈ 0.13 kg·m² about the pitch axes against the body's ≈ 1.3 about its
sole edge), so pybullet's robot turns slower.  ``armature="link"`` builds pybullet's
approximation here (the axial value on the child body; on light links that MuJoCo
would refuse as unphysical, the least about the other two axes that it accepts): the
push response and the outcomes then match pybullet's.  The default is the exact model.

Pendulum body (``--push-model pendulum``): the same ball, rope and timing as
pybullet's; the ball is added to the compiled model at its release (``MjSpec.
recompile``), the rope a rigid rod on a ball joint, and the ball-torso contact is
MuJoCo's default (rigid) contact, as pybullet's is Bullet's.

Measured against pybullet (500 Hz, walking in place, ideal IMU)
------------------------------------------------------------------
========  ======================  ======================  ==========================
surface   sole sinkage standing   deepest, walking        60 s walk in place (CLI)
========  ======================  ======================  ==========================
concrete  0.02 mm (pb 0.01)       0.10 mm (pb 0.15)       no fall, 0.95 m drift
carpet    1.05 mm (pb 1.05)       1.91 mm (pb 1.91)       no fall, 1.09 m drift
turf      2.00 mm (pb 1.97)       3.51 mm (pb 3.48)       no fall, 0.61 m drift
========  ======================  ======================  ==========================

Walking in place drifts forward about three times as far as in pybullet (0.26-0.39 m
in 60 s there), with less foot slip (3-17 cm against 25-34 cm); torso tilt RMS is
within 0.2° of pybullet's.  Pushes at 40 cm, push at a random gait phase (10 per
side): dcm_step 8/10, 10/10, 8/10, 10/10 (front, back, left, right; pybullet 9, 10, 8,
10), open_loop 8, 10, 5, 10 (pybullet 9, 10, 6, 9); at the thesis's fixed phase,
front, 30 seeds: dcm_step 23/30 (pybullet 29/30), open_loop 0/30 in both.

Speed, one core, quiet machine (``benchmarks/sim_speed.py``, walking at step-x 3 cm,
sim truth on): 30× real time at 500 Hz (pybullet 13.5×), 22× at 1 kHz (pybullet
8.8×); the backend alone 44× (pybullet 16×).  MuJoCo's step is 13-16 µs and the
servo model 5 µs per sub-step, so Python (servo law, IMU, truth) and our control code
(0.08 ms per tick, a ceiling of about 125× by itself) set the pace, not MuJoCo.

The Observation carries the quantised joint states, the IMU and, for judges only,
:class:`SimTruth`; strategies see ``Observation.without_truth()`` (control.py).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from polaris_cli.backends.base import Backend
from polaris_cli.backends.sim_common import (
    ImuUnit,
    SimulatedBackend,
    gains_key,
    imu_batch,
    pendulum_release,
    standing,
    world_scales,
)
from polaris_cli.errors import DeviceError, ParameterError
from polaris_cli.imu_noise import check_imu_unit, trial_unit
from polaris_cli.servos import ARMATURE, ServoBank
from polaris_cli.types import G, ImuSample, Observation, Push, SimTruth, Surface
from polaris_cli.urdf import resolved_urdf

if TYPE_CHECKING:
    from polaris_cli.robot import RobotSpec

INSTALL_HINT = "install mujoco: pip install 'polaris-cli[mujoco]'"
#: MuJoCo's friction regulariser ratio (elliptic cones): friction R = contact R / 100
IMPRATIO = 100.0

#: where the servos' reflected rotor inertia goes: "joint" (``dof_armature``, exact) or
#: "link" (pybullet's approximation: on the child body's rigid inertia)
ARMATURE_MODELS = ("joint", "link")


def _rotor_on_link(body: Any, axis: np.ndarray, ia: float) -> None:
    """Add ``ia`` to ``body``'s inertia about the joint ``axis`` (body frame) as pybullet's
    backend does.  MuJoCo refuses an inertia that breaks A + B >= C, which the axial value
    alone does on light links (pybullet takes it): there the two smaller principal
    moments get the least that makes it valid, at most ``ia / 2`` each (a disc's)."""
    a = np.abs(axis) / max(float(np.abs(axis).sum()), 1e-12)
    full = np.asarray(body.fullinertia, dtype=float)
    has_full = bool(np.all(np.isfinite(full)) and np.any(full != 0.0))
    if has_full:
        xx, yy, zz, xy, xz, yz = full
        m = np.array([[xx, xy, xz], [xy, yy, yz], [xz, yz, zz]])
    else:  # principal moments in the inertial frame (pybullet adds in its own, too)
        m = np.diag(np.asarray(body.inertia, dtype=float))
    m = m + np.diag(ia * a)
    ev, vec = np.linalg.eigh(m)
    gap = ev[2] - ev[0] - ev[1]
    if gap > 0.0:
        fill = 0.5 * gap * (1.0 + 1e-9) + 1e-12
        m = m + fill * (np.outer(vec[:, 0], vec[:, 0]) + np.outer(vec[:, 1], vec[:, 1]))
    if has_full:
        body.fullinertia = [m[0, 0], m[1, 1], m[2, 2], m[0, 1], m[0, 2], m[1, 2]]
    else:
        body.inertia = np.diag(m).tolist()


#: rigid ground: contact time constant in physics steps (MuJoCo: stable down to 2)
RIGID_TIMECONST_STEPS = 2.0


class MujocoMissing(DeviceError):
    """The mujoco package is not installed (exit 2, one line)."""

    def __init__(self) -> None:
        super().__init__(INSTALL_HINT)


def _import_mujoco() -> Any:
    try:
        import mujoco
    except ImportError as exc:
        raise MujocoMissing() from exc
    return mujoco


def soft_contact(stiffness: float, damping: float, h: float,
                 inv_weight: float) -> tuple[list[float], list[float]]:
    """(solref, solimp) that make MuJoCo's contact Bullet's implicit spring-damper.

    ``stiffness`` (N/m) and ``damping`` (N·s/m) are per contact point as Bullet
    combines them (ground and sole together); ``h`` the time step; ``inv_weight`` the
    Â MuJoCo uses for the contact (the sole body's ``body_invweight0[0]``).  The
    normal force per point is then ``−k r_{n+1} − c v_{n+1}`` (module docstring).
    """
    k, c = float(stiffness), float(damping)
    if k <= 0 or c < 0 or h <= 0 or inv_weight <= 0:
        raise ParameterError(f"soft contact needs k > 0, c >= 0 (got k = {k}, c = {c})")
    g = h * (c + h * k) * inv_weight  # = Â / R
    d = g / (1.0 + g)
    if not 1e-4 <= d <= 0.9999:
        raise ParameterError(f"contact stiffness {k:g} N/m, damping {c:g} N·s/m at "
                             f"{1 / h:g} Hz give MuJoCo impedance {d:.5f}, outside "
                             "[0.0001, 0.9999]; choose another physics_hz")
    kd = k / (h * (c + h * k))  # K·d of aref = −B v − K d r
    return [-kd * d, -d / h], [d, d, 0.001, 0.5, 2.0]


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cross product of (..., 3) arrays (np.cross is 10x slower on small ones)."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)


class MujocoBackend(SimulatedBackend, Backend):
    """Polaris in MuJoCo (no display); implements Pushable.

    Options (all keyword, as the pybullet backend's): ``physics_hz`` (default 500);
    ``imu_rate``, ``imu_model``; ``p_gain`` / ``d_gain``; ``quantise``; ``truth``;
    ``settle``; ``mass_scale`` / ``torque_scale``; and ``impratio`` (friction
    regulariser, default 100), ``solver_iterations`` (default 100, MuJoCo's), ``armature``
    (:data:`ARMATURE_MODELS`: "joint", MuJoCo's exact rotor model, the default; "link",
    pybullet's approximation, to compare the engines; module docstring).
    """

    name: ClassVar[str] = "mujoco"
    description: ClassVar[str] = "MuJoCo physics, torque/speed-limited servo model, sim IMU"
    model_label: ClassVar[str] = "MuJoCo rigid-body physics (Dynamixel servo model, armature)"
    #: the servos are compliant: gaits should use their sag feed-forward at ``p_gain``
    servo_sag: ClassVar[bool] = True

    def __init__(self, physics_hz: float = 500.0, imu_rate: float | None = None,
                 imu_model: str | None = None, p_gain: float | None = None,
                 d_gain: float | None = None, quantise: bool = True, truth: bool = True,
                 settle: float = 0.5, mass_scale: Sequence[float] | None = None,
                 torque_scale: Sequence[float] | None = None,
                 impratio: float = IMPRATIO, solver_iterations: int = 100,
                 imu_unit: str = "robot", armature: str = "joint", gui: bool = False) -> None:
        if gui:
            raise ParameterError("--gui needs the pybullet backend (the mujoco backend "
                                 "has no window)")
        if physics_hz <= 0 or not math.isfinite(physics_hz):
            raise ParameterError(f"physics_hz = {physics_hz}; it must be > 0")
        if (p_gain is not None and not p_gain > 0) or (d_gain is not None and not d_gain >= 0):
            raise ParameterError(f"servo gains P = {p_gain}, D = {d_gain}; need P > 0, D >= 0")
        if settle < 0 or not math.isfinite(settle):
            raise ParameterError(f"settle = {settle} s; it must be >= 0")
        if not (impratio >= 1 and math.isfinite(impratio)):
            raise ParameterError(f"impratio = {impratio}; it must be >= 1")
        if armature not in ARMATURE_MODELS:
            raise ParameterError(f"armature = {armature!r}; give one of "
                                 f"{', '.join(ARMATURE_MODELS)}")
        self.armature = armature
        self.mj = _import_mujoco()
        self.physics_hz = float(physics_hz)
        self.imu_rate_opt, self.imu_model_opt = imu_rate, imu_model
        self.imu_unit = check_imu_unit(imu_unit)  # imu_noise.IMU_UNITS
        #: one P / D register value for every joint; None: each joint's (robot.toml)
        self.p_gain = None if p_gain is None else float(p_gain)
        self.d_gain = None if d_gain is None else float(d_gain)
        self.quantise, self.want_truth = quantise, truth
        self.settle = float(settle)
        self.impratio, self.solver_iterations = float(impratio), int(solver_iterations)
        self.mass_scale, self.torque_scale = world_scales(mass_scale, torque_scale)
        self.m: Any = None
        self.d: Any = None
        self._key: tuple | None = None
        self._saved: Any = None  # MjData of the settled world
        self.robot: RobotSpec | None = None
        self._pushes: list[Push] = []
        self._pendulum: dict | None = None  # a swinging 2 kg body (push model "pendulum")
        self.pendulum_impulse: float | None = None  # N*s it delivered to the robot
        self.pendulum_contact_t: float | None = None  # s: when the ball first touched it
        self._imu_batch: tuple[ImuSample, ...] = ()
        self._since_read: list[ImuSample] = []
        self._burst: tuple[ImuSample, ...] = ()
        self._stale = True
        self.noise: Any = None  # the IMU unit's noise model, drawn at reset (None = ideal)
        self.imu_dt = 1e-3

    @property
    def imu_rate(self) -> float:
        """IMU samples per second (after reset: physics rate / samples' spacing)."""
        return 1.0 / self.imu_dt

    # ------------------------------------------------------------------ set-up
    def reset(self, robot: RobotSpec, surface: Surface, seed: int) -> Observation:
        """Robot in its settled home stance on ``surface`` at t = 0; the first reading.

        The world is compiled and settled once per (robot, surface, options); later
        resets with the same ones copy that settled state back (bit-identical)."""
        key = (robot.name, str(robot.urdf_path), repr(surface), self.physics_hz, self.settle,
               gains_key(robot, self.p_gain, self.d_gain), self.mass_scale, self.torque_scale,
               self.impratio, self.solver_iterations, self.armature)
        if self._pendulum is not None or self.pendulum_impulse is not None:
            self._key = None  # a pendulum body was added to this world: build it anew
        self._pendulum, self.pendulum_impulse = None, None
        self.pendulum_contact_t = None
        if self.m is not None and self._key == key:
            self.mj.mj_copyData(self.d, self.m, self._saved)
        else:
            self._build(robot, surface)
            self._key = key
            self._saved = self.mj.MjData(self.m)
            self.mj.mj_copyData(self._saved, self.m, self.d)
        self.robot, self.surface, self.seed = robot, surface, int(seed)
        self._episode()
        return self.read()

    def _compile(self, robot: RobotSpec, surface: Surface) -> None:
        mj = self.mj

        spec = mj.MjSpec.from_file(str(resolved_urdf(robot, "mujoco")))
        spec.compiler.fusestatic = False  # keep the imu and sole links as bodies
        spec.compiler.discardvisual = True
        opt = spec.option
        opt.timestep = self.h
        opt.gravity = [0.0, 0.0, -G]
        opt.integrator = mj.mjtIntegrator.mjINT_EULER
        opt.cone = mj.mjtCone.mjCONE_ELLIPTIC
        opt.solver = mj.mjtSolver.mjSOL_NEWTON
        opt.impratio = self.impratio
        opt.iterations = self.solver_iterations
        torso = spec.body(robot.frames["torso"])
        if torso is None:
            raise DeviceError(f"the URDF has no torso link '{robot.frames['torso']}'")
        torso.add_freejoint()
        for j in robot.joints:
            js = spec.joint(j.name)
            if js is None:
                raise DeviceError(f"joint '{j.name}' of robot.toml is not in the URDF that "
                                  "MuJoCo loaded")
            ia = ARMATURE.get(j.servo_model, 0.0)
            if self.armature == "joint":
                js.armature = ia
            elif ia > 0.0:
                _rotor_on_link(js.parent, np.asarray(js.axis, dtype=float), ia)
            js.actfrclimited = mj.mjtLimited.mjLIMITED_FALSE  # torques: the servo model's
        # no self-collision: robot geoms collide with the ground only
        for g in spec.geoms:
            g.contype, g.conaffinity = 2, 1
        if self.mass_scale is not None:
            bodies = [b for b in spec.bodies if b.name != "world"]
            for k, b in enumerate(bodies):
                if k >= len(self.mass_scale):
                    break
                f = self.mass_scale[k]
                b.mass = b.mass * f
                b.inertia = [v * f for v in b.inertia]
        floor = spec.worldbody.add_geom()
        floor.name = "ground"
        floor.type = mj.mjtGeom.mjGEOM_PLANE
        floor.size = [0.0, 0.0, 1.0]
        floor.contype, floor.conaffinity = 1, 2
        floor.priority = 1  # its friction and contact parameters decide every contact
        floor.condim = 3
        floor.friction = [surface.lateral_friction, 0.0, 0.0]
        # rigid: the stiffest contact the step resolves (time constant 2 h, critically
        # damped; MuJoCo's default 0.02 s lets a footfall sink 2.5 mm: softer than carpet)
        floor.solref = [RIGID_TIMECONST_STEPS * self.h, 1.0]
        self._spec = spec
        self.m = spec.compile()
        if surface.contact_stiffness > 0:
            # the ground's numbers as Bullet combines them with the sole's (docstring)
            k, c = surface.contact_stiffness / 2.0, 2.0 * surface.contact_damping
            soles = [self.m.body(robot.frames[s]).id for s in ("left_sole", "right_sole")]
            feet = [int(self.m.body_parentid[b]) for b in soles]
            inv_w = float(np.mean([self.m.body_invweight0[b, 0] for b in feet]))
            solref, solimp = soft_contact(k, c, self.h, inv_w)
            gid = self.m.geom("ground").id
            self.m.geom_solref[gid] = solref
            self.m.geom_solimp[gid] = solimp
            floor.solref, floor.solimp = solref, solimp  # kept by a recompile (pendulum)
        self.d = mj.MjData(self.m)

    def _build(self, robot: RobotSpec, surface: Surface) -> None:
        """Compile the world, place the robot on its soles and let it settle."""
        mj = self.mj
        self.robot, self.surface = robot, surface
        self.dt = 1.0 / robot.control_hz
        self.substeps = max(1, round(self.physics_hz * self.dt))
        self.h = self.dt / self.substeps
        self._compile(robot, surface)
        m, d = self.m, self.d
        jid = [m.joint(j.name).id for j in robot.joints]
        self.qadr = np.array([m.jnt_qposadr[i] for i in jid], dtype=np.intp)
        self.vadr = np.array([m.jnt_dofadr[i] for i in jid], dtype=np.intp)
        self.torso_id = m.body(robot.frames["torso"]).id
        self.ground_id = m.geom("ground").id
        self.sole_ids = tuple(m.body(robot.frames[s]).id for s in ("left_sole", "right_sole"))
        # the collision bodies of the feet are the soles' parents (the sole is a frame)
        self.foot_ids = tuple(int(m.body_parentid[b]) for b in self.sole_ids)
        self.imu_id = m.body(robot.imu_link).id
        b = self.imu_id
        while b != self.torso_id:  # the IMU must be rigid with the torso (no joint between)
            if m.body_jntnum[b] > 0 or b == 0:
                raise DeviceError(f"IMU link '{robot.imu_link}' is not rigidly attached to "
                                  "the torso")
            b = int(m.body_parentid[b])
        self.masses = m.body_mass[1:].copy()
        self.mass = float(self.masses.sum())
        self.servos = ServoBank(robot, self.p_gain, self.d_gain, self.torque_scale)
        self.kp, self.kd = self.servos.kp, self.servos.kd
        self.stall, self.w0 = self.servos.stall, self.servos.w0
        self.duty_gain = self.servos.duty_gain
        self.lower, self.upper = robot.lower, robot.upper
        n = robot.dof

        # home pose, standing with the soles on the ground
        self.goal = robot.clamp(robot.home_q.copy())
        mj.mj_resetData(m, d)
        d.qpos[0:7] = [0.0, 0.0, 1.0, 1.0, 0.0, 0.0, 0.0]
        d.qpos[self.qadr] = self.goal
        mj.mj_kinematics(m, d)
        # the IMU link's pose in the torso frame (constant: rigid)
        Rt = d.xmat[self.torso_id].reshape(3, 3)
        self._imu_r = Rt.T @ (d.xpos[self.imu_id] - d.xpos[self.torso_id])
        self._imu_R = Rt.T @ d.xmat[self.imu_id].reshape(3, 3)
        rx, ry, rz = self._imu_r
        # ω × r = C ω with C = −[r]×; stored transposed for row vectors
        self._imu_cross_t = np.array([[0.0, rz, -ry], [-rz, 0.0, rx], [ry, -rx, 0.0]]).T
        zmin = min(self._geom_bottom(g) for g in range(m.ngeom)
                   if m.geom_bodyid[g] in self.foot_ids)
        d.qpos[2] = 1.0 - zmin
        mj.mj_forward(m, d)
        self.t, self.nstep = 0.0, 0
        self._pushes = []
        self._xfrc_on = False
        self._pile_drag = float(surface.extra.get("pile_drag_ns_per_m", 0.0))
        self._pile_depth = float(surface.extra.get("pile_depth_m", 0.0))
        self._imu_unit = ImuUnit.ideal(self.h)  # the settle draws no random numbers
        self.noise, self.imu_every, self.imu_dt = None, 1, self.h
        self._imu_raw: list[float] = []  # sample times; the states are in _rawbuf
        self._rawbuf = np.empty((self.substeps + 1, 10))
        self._since_read = []
        self.torque = np.zeros(n)
        self._read_joints()
        self._imu_v_prev = self._imu_state()[2]
        # settle into the stance holding the pose the walking engine starts from
        if self.settle > 0:
            self.goal = robot.clamp(standing(robot, self.p_gain))
            for _ in range(round(self.settle / self.dt)):
                self.step()

    def _geom_bottom(self, g: int) -> float:
        """Lowest world z of geom ``g``: a box's lowest corner, a mesh's lowest vertex,
        else its bounding sphere's bottom."""
        m, d = self.m, self.d
        R = d.geom_xmat[g].reshape(3, 3)
        if m.geom_type[g] == self.mj.mjtGeom.mjGEOM_BOX:
            return float(d.geom_xpos[g][2] - np.abs(R[2]) @ m.geom_size[g])
        if m.geom_type[g] == self.mj.mjtGeom.mjGEOM_MESH:
            k = m.geom_dataid[g]
            v = m.mesh_vert[m.mesh_vertadr[k]:m.mesh_vertadr[k] + m.mesh_vertnum[k]]
            return float(d.geom_xpos[g][2] + (v @ R[2]).min())
        return float(d.geom_xpos[g][2] - m.geom_rbound[g])

    def _episode(self) -> None:
        """Per-reset state: time, pushes, the seeded IMU unit, the first sample."""
        robot = self.robot
        assert robot is not None
        self.t, self.nstep = 0.0, 0
        self.d.time = 0.0
        self._pushes = []
        self._clear_xfrc()
        self.goal = robot.clamp(standing(robot, self.p_gain)) if self.settle > 0 else \
            robot.clamp(robot.home_q.copy())
        self._read_joints()
        self.torque = np.zeros(robot.dof)
        self.rng = np.random.default_rng(self.seed)
        model = self.imu_model_opt or robot.imu_model
        unit = ImuUnit.draw(model, self.rng, self.imu_rate_opt, self.physics_hz, self.h,
                            trial_unit(self.imu_unit, robot.name, model))
        self._imu_unit = unit
        self.noise, self.imu_every, self.imu_dt = unit.noise, unit.every, unit.dt
        self._imu_raw = []
        self._imu_v_prev = self._imu_state()[2]
        self._since_read = []
        self._rawbuf[0, 0:4] = self.d.qpos[3:7]
        self._rawbuf[0, 4:10] = self.d.qvel[0:6]
        self._imu_raw.append(self.t)
        self._flush_imu()  # the first reading: still, reads gravity
        self._stale = True

    # ------------------------------------------------------------------ the loop
    def _require(self) -> RobotSpec:
        if self.robot is None or self.m is None:
            raise DeviceError("mujoco backend used before reset(); call reset(robot, surface, "
                              "seed)")
        return self.robot

    def _read_joints(self) -> None:
        self.q = self.d.qpos[self.qadr]
        self.dq = self.d.qvel[self.vadr]

    def servo_torque(self, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        """The torques the servo model gives at joint state (q, dq) for ``self.goal``
        (the same ServoBank as the pybullet backend's)."""
        return self.servos.torque(self.goal, q, dq)

    def step(self) -> None:
        """Advance one control period: ``substeps`` physics steps, the servo model at
        every one on the state after the previous one, the IMU sampled every
        ``imu_every``.  ``mj_step1`` / ``mj_step2`` (MuJoCo's split step) so that the
        external forces see the current kinematics."""
        self._require()
        mj, m, d = self.mj, self.m, self.d
        step1, step2 = mj.mj_step1, mj.mj_step2
        qpos, qvel, qfrc = d.qpos, d.qvel, d.qfrc_applied
        qadr, vadr = self.qadr, self.vadr
        goal, servo = self.goal, self.servos.torque_into
        tau = np.empty(len(qadr))
        q, dq = self.q, self.dq
        raw, every = self._imu_raw, self.imu_every
        drag = self._pile_drag > 0.0
        buf, k = self._rawbuf, len(raw)
        nstep, h = self.nstep, self.h
        for _ in range(self.substeps):
            step1(m, d)
            servo(goal, q, dq, tau)
            qfrc[vadr] = tau
            if self._pushes or drag or self._xfrc_on:
                self._external_forces()
            step2(m, d)
            nstep += 1
            self.nstep = nstep
            if self._pendulum is not None:
                self._pendulum_substep()
                m, d = self.m, self.d  # the ball's release recompiles the model
                qpos, qvel, qfrc = d.qpos, d.qvel, d.qfrc_applied
            q, dq = qpos[qadr], qvel[vadr]
            if nstep % every == 0:  # the free joint's state: torso quaternion and
                buf[k, 0:4] = qpos[3:7]  # origin velocity (world), angular (torso frame)
                buf[k, 4:10] = qvel[0:6]
                raw.append(nstep * h)
                k += 1
        self.t = nstep * h
        self.q, self.dq, self.torque = q, dq, tau
        self._stale = True
        self._flush_imu()

    # ------------------------------------------------------------------ forces
    def _clear_xfrc(self) -> None:
        self.d.xfrc_applied[:] = 0.0
        self._xfrc_on = False

    def _external_forces(self) -> None:
        """Pushes and pile drag for the sub-step about to run (kinematics current)."""
        d = self.d
        xf = d.xfrc_applied
        xf[:] = 0.0
        self._xfrc_on = False
        t = self.nstep * self.h  # the sub-step about to run covers [t, t + h)
        if self._pushes:
            live = []
            for push in self._pushes:
                if t + 1e-12 >= push.t_start + push.duration:
                    continue
                live.append(push)
                if t + 1e-12 < push.t_start:
                    continue
                pos = d.qpos[0:3]
                w, x, y, z = d.qpos[3:7]
                yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
                f = push.force_vector()
                c, s = math.cos(yaw), math.sin(yaw)
                fw = np.array([c * f[0] - s * f[1], s * f[0] + c * f[1], 0.0])
                at = np.array([pos[0], pos[1], pos[2] + (self._push_z0 + push.height)])
                b = self.torso_id
                xf[b, 0:3] += fw
                xf[b, 3:6] += _cross(at - d.xipos[b], fw)
                self._xfrc_on = True
            self._pushes = live
        if self._pile_drag > 0.0:
            self._apply_pile_drag(xf)

    def _apply_pile_drag(self, xf: np.ndarray) -> None:
        """Deep pile (turf): a foot below the pile top is dragged against its horizontal
        velocity, ``F = −c · v_h · immersion``, at the sole (as in pybullet)."""
        mj, m, d = self.mj, self.m, self.d
        vel = np.empty(6)
        for sb in self.sole_ids:
            z = d.xpos[sb][2]
            if z >= self._pile_depth:
                continue
            imm = min(1.0, (self._pile_depth - z) / self._pile_depth)
            mj.mj_objectVelocity(m, d, mj.mjtObj.mjOBJ_XBODY, sb, vel, 0)  # (rot, lin)
            c = -self._pile_drag * imm
            # on the sole body (welded to the foot) at its origin: no moment about it
            xf[sb, 0] += c * vel[3]
            xf[sb, 1] += c * vel[4]
            self._xfrc_on = True

    def apply_pendulum(self, push: Push, distance: float, mass: float | None = None,
                       rope: float | None = None, hit_height: float | None = None,
                       radius: float = 0.05) -> None:
        """The second push model, as the pybullet backend's: a real ``mass`` kg ball on
        a ``rope`` m rope released ``distance`` m (horizontal) from the torso so that it
        hits at ``push.t_start`` (the exact pendulum quarter period), on the side
        ``push.angle_deg`` at ``hit_height`` above the torso origin (default: the
        robot's ``[push] hit_height_m``, else its torso box's mid-height, plus
        ``push.height``); ``mass`` and ``rope`` default to the robot's pendulum.  The
        rope is a rigid massless rod (a ball joint at the fixed pivot; pybullet: a
        point-to-point constraint); the ball is added to the model at its release
        (``MjSpec.recompile``, which keeps the robot's state), collides with the robot
        only, and stops colliding after its first contact ends.  :attr:`pendulum_impulse`
        is the sum of contact normal forces × time.
        """
        robot = self._require()
        self._pendulum = pendulum_release(push, distance, mass, rope, hit_height, radius,
                                          robot)

    def _pendulum_substep(self) -> None:
        """After a sub-step: release the ball when its time comes, else add the contact
        impulse it gave the robot in that sub-step."""
        pd, mj = self._pendulum, self.mj
        assert pd is not None
        if pd["ball"] is None:
            if self.nstep * self.h + 1e-12 < pd["release"]:
                return
            pos, quat = self.torso_pose()
            x, y, z, w = quat
            yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
            a = math.radians(pd["push"].angle_deg) + yaw
            u = np.array([math.cos(a), math.sin(a), 0.0])  # the way the ball moves the robot
            hit = pos - u * pd["standoff"] + np.array([0, 0, pd["hit_height"]])
            pivot = hit + np.array([0.0, 0.0, pd["rope"]])
            start = pivot + pd["rope"] * (-u * math.sin(pd["theta"])
                                          + np.array([0, 0, -math.cos(pd["theta"])]))
            # the rope as a massless rigid rod: a body at the pivot on a ball joint, the
            # ball at the rope's end (exact, no constraint to regularise)
            spec = self._spec
            body = spec.worldbody.add_body()
            body.name, body.pos = "pendulum", pivot.tolist()
            joint = body.add_joint()
            joint.type = mj.mjtJoint.mjJNT_BALL
            off = (start - pivot).tolist()
            body.explicitinertial = True
            body.mass, body.ipos = pd["mass"], off
            body.inertia = [0.4 * pd["mass"] * pd["radius"] ** 2] * 3  # a solid ball
            geom = body.add_geom()
            geom.type = mj.mjtGeom.mjGEOM_SPHERE
            geom.size, geom.pos = [pd["radius"], 0.0, 0.0], off
            geom.contype, geom.conaffinity = 1, 2  # the robot's geoms, not the ground
            self.m, self.d = spec.recompile(self.m, self.d)
            pd["ball"] = self.m.body("pendulum").id
            pd["geom"] = int(self.m.body_geomadr[pd["ball"]])
            self._stale = True
            return
        m, d = self.m, self.d
        force, f6 = 0.0, np.empty(6)
        g = pd["geom"]
        for i in range(d.ncon):
            c = d.contact[i]
            if g in (c.geom1, c.geom2):
                mj.mj_contactForce(m, d, i, f6)
                force += f6[0]
        if force > 0:
            if not pd["touched"]:
                self.pendulum_contact_t = self.nstep * self.h  # the state it was seen in
            pd["impulse"] += force * self.h
            pd["touched"] = True
            pd["apart"] = 0
        elif pd["touched"]:
            pd["apart"] += 1
            if pd["apart"] > 10:  # the first contact is over: take the ball away
                m.geom_contype[g] = m.geom_conaffinity[g] = 0  # it swings on, apart
                self.pendulum_impulse = pd["impulse"]
                self._pendulum = None
                return
        self.pendulum_impulse = pd["impulse"]

    # ------------------------------------------------------------------ IMU
    def _imu_state(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(R link→world, world velocity, world angular velocity) of the IMU link now."""
        state = np.concatenate([self.d.qpos[3:7], self.d.qvel[0:6]])[None, :]
        R, v, w = self._imu_rows(state)
        return R[0], v[0], w[0]

    def _imu_rows(self, state: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """IMU link states from (n, 10) free-joint states (torso quaternion w x y z,
        torso origin velocity in the world, angular velocity in the torso frame)."""
        n = len(state)
        Rt = np.empty((n, 9))
        q2m = self.mj.mju_quat2Mat
        for i in range(n):
            q2m(Rt[i], state[i, 0:4])
        Rt = Rt.reshape(n, 3, 3)  # torso -> world
        w = (Rt @ state[:, 7:10, None])[:, :, 0]
        # rigid: v = v_o + ω × (R r) = v_o + R (ω_torso × r), ω_torso × r = ω_torso @ Cᵀ
        v = state[:, 4:7] + (Rt @ (state[:, 7:10] @ self._imu_cross_t)[:, :, None])[:, :, 0]
        return Rt @ self._imu_R, v, w

    def _flush_imu(self) -> None:
        raw = self._imu_raw
        if not raw:
            return
        R, v, w = self._imu_rows(self._rawbuf[: len(raw)])
        acc, gyro = self._imu_unit.readings(getattr(self, "rng", None), R, v, w,
                                            self._imu_v_prev, bool(self.nstep))
        self._imu_v_prev = v[-1]
        self._imu_batch = imu_batch(raw, acc, gyro)
        self._since_read.extend(self._imu_batch)
        self._imu_raw = []

    # ------------------------------------------------------------------ truth
    def _sync(self) -> None:
        """Kinematics, contacts and CoM velocity of the current state (after a step,
        MuJoCo's are those of the state before its last sub-step).  Changes nothing
        the next step uses: mj_step1 computes all of them again."""
        if self._stale:
            mj, m, d = self.mj, self.m, self.d
            mj.mj_kinematics(m, d)
            mj.mj_comPos(m, d)
            mj.mj_collision(m, d)
            mj.mj_comVel(m, d)
            mj.mj_subtreeVel(m, d)
            self._stale = False

    def torso_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """(torso origin in the world, quaternion xyzw): the URDF link frame."""
        self._require()
        w, x, y, z = self.d.qpos[3:7]
        return self.d.qpos[0:3].copy(), np.array([x, y, z, w])

    def sole_positions(self) -> np.ndarray:
        """(2, 3) world positions of the left and right sole frames (sim truth)."""
        self._require()
        self._sync()
        return np.array([self.d.xpos[b] for b in self.sole_ids])

    def contacts(self) -> tuple[tuple[bool, bool], bool]:
        """((left foot, right foot) touch the ground, anything else touches it)."""
        self._require()
        self._sync()
        m, d = self.m, self.d
        left = right = other = False
        lf, rf = self.foot_ids
        gnd = self.ground_id
        if d.ncon:
            geoms = d.contact.geom[: d.ncon]
            for g1, g2 in geoms:
                if g1 != gnd and g2 != gnd:
                    continue
                b = int(m.geom_bodyid[g2 if g1 == gnd else g1])
                if b == lf:
                    left = True
                elif b == rf:
                    right = True
                else:
                    other = True
        return (left, right), other

    def truth(self) -> SimTruth:
        self._require()
        self._sync()
        d = self.d
        pos, quat = self.torso_pose()
        b = self.torso_id
        Rt = d.xmat[b].reshape(3, 3)
        ang = Rt @ d.qvel[3:6]
        lin = d.qvel[0:3] + _cross(ang, d.xipos[b] - pos)  # the torso's CoM, as pybullet
        com = d.subtree_com[b].copy()
        com_vel = d.subtree_linvel[b].copy()
        feet, other = self.contacts()
        return SimTruth(pos, quat, lin, ang, com, com_vel, feet, other)

    def tilt(self) -> float:
        """Angle (rad) between the torso's z axis and the vertical."""
        self._require()
        _, x, y, _ = self.d.qpos[3:7]
        return math.acos(max(-1.0, min(1.0, 1.0 - 2.0 * (x * x + y * y))))


    # ------------------------------------------------------------------ close
    def close(self) -> None:
        self.m = self.d = self._saved = None
        self._key = None
