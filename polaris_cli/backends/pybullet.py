"""The pybullet backend: Polaris on a surface, servos as torque-and-speed-limited motors.

DIRECT mode (no display) by default; ``gui=True`` opens the pybullet window.

Servo model (what a Dynamixel MX does, and why it is honest)
------------------------------------------------------------
pybullet's own joint motors are switched off (``VELOCITY_CONTROL`` with ``force=0``) and
every joint is driven in ``TORQUE_CONTROL`` by our model of the servo, evaluated at the
physics rate (every sub-step), not at the 100 Hz control rate:

* Position loop (Robotis e-manual, MX-106(2.0) control table): the duty cycle is
  ``u = clip(KPP · e, −1, 1)`` with ``KPP = Position_P_Gain / 128`` PWM counts per
  encoder pulse of error ``e`` and 885 counts = 100 %; factory P = 850, D = I = 0.  So
  full duty is reached at 133 pulses = 11.7° of error.
* Motor: a DC motor behind its gearbox at duty ``u`` gives ``τ = τ_stall (u − ω/ω₀)``
  (voltage minus back-EMF), clipped to the envelope ``|τ| ≤ τ_stall · max(0, 1 −
  |ω|/ω₀)`` (servos.ServoModel.torque_limit): the datasheet line, conservative when the
  joint is back-driven (a real motor brakes harder than stall; this one does not).
  Datasheet figures at the robot's supply voltage (14.8 V: MX-106 10.0 N·m, 55 rpm).
* Resulting gains, derived, not tuned: stiffness ``τ_stall · KPP · 4096/(2π) / 885`` =
  48.9 N·m/rad for an MX-106 at P = 850 (a cross-check: MuJoCo Menagerie's Robotis
  OP3 uses kp = 21.1 N·m/rad for its XM430-W350s; this formula with their 4.1 N·m
  stall and a factory P of 800-850 gives 19-20 N·m/rad); damping the
  back-EMF ``τ_stall/ω₀`` = 1.74 N·m·s/rad, plus the URDF's 0.1 N·m·s/rad of gear
  friction.  ``p_gain`` / ``d_gain`` set other register values.
* Reflected rotor inertia (armature, :data:`ARMATURE`) is added to each child link
  about its joint axis (pybullet has no armature).  Exact for the joint's own
  rotation; it over-counts the coupling when the parent turns about the same axis:
  inertia the whole body carries when it tips with its joints held, so the robot
  turns slower after a push than with MuJoCo's exact ``dof_armature`` (the engines'
  main difference, measured by ``benchmarks/engine_response.py``).  ``armature =
  "stable"`` puts on each link only what the explicit servo law needs (its inertia
  about the axis lifted to ``STABLE_MARGIN`` x damping x step; 2x was the least that
  stood without chatter on Polaris and the kid robot at 500 Hz): nearer MuJoCo's
  robot after a push and in its stride, but a fast joint then feels less than its
  rotor's inertia.
  Without it the explicit servo law at 1 kHz chattered on the light ankle and foot
  links (back-EMF damping × dt / link inertia > 2; standing, the IMU read up to
  20 m/s² off gravity); with it the loop is stable at 500 Hz and 1 kHz.
* Encoder quantisation (0.088°) is applied to the *reading*: ``q`` in the Observation
  is quantised to 4096 ticks/turn.  Backlash (0.33°) is not modelled.
* The code of this model (:class:`polaris_cli.servos.ServoBank`, ``servo_gains``,
  ``ARMATURE``) and of the IMU below (backends/sim_common.py) is shared with the
  MuJoCo backend (backends/mujoco.py), so the two engines drive the same servos.

Compliance is real: at the factory gain Polaris's crouched knees sag 4.8° standing
and the torso tips back 6.9° (concrete, measured); the walking engine's feed-forward
(gait.SagCompensation) takes that out, as a team would on the real robot.

Time step and solver (measured, ``benchmarks/sim_speed.py`` and the acceptance runs;
walking at step-x 3 cm on concrete, one core of the development machine)
------------------------------------------------------------------------
=========  =========================================================================
physics    result
=========  =========================================================================
 500 Hz    default.  13-17× real time (with sim truth; the spread is the machine's
           other load), physics ≈ 64 µs per sub-step of the ≈ 0.6 ms per tick;
           0.74 m in the first 10 s; deepest sole penetration on concrete 0.25 mm;
           IMU at 500 Hz (5 samples per tick)
1000 Hz    7-10×; 0.72 m in 10 s; penetration 0.03 mm; IMU at 1 kHz as on the real
           robot (§3.4.2): choose it where the push detector needs 1 kHz
=========  =========================================================================

Solver: pybullet's default 50 iterations (10 saves about 10 % of the physics time,
not worth the contact accuracy); the ground is a 100 m box, not an
infinite plane (a plane's AABB overlaps every link in the broadphase).  No self-
collision: with the URDF's 11 cm-wide feet at the default 5.5 cm y-offset the soles
touch edge to edge, and enabling collisions between the lower legs made the robot fall
at once (measured); the walking engine keeps the soles from overlapping instead.

The Observation carries joint states (quantised), the simulated IMU and, for judges
only, :class:`SimTruth` (torso pose and velocity, whole-body CoM, foot contacts and
whether anything other than a foot touches the ground).  :meth:`fallen` is the
sim-truth fall: a body other than the feet on the ground, or tilt > ``fall_tilt``.

Simulated IMU (at the ``imu`` link of the URDF, rigid with the torso)
--------------------------------------------------------------------
Specific force ``f = Rᵀ (a − g)`` with ``g = (0, 0, −9.81)`` and ``a`` the finite
difference of the IMU link's world velocity over one IMU sample period (a boxcar
average of the acceleration over the sample, like a sensor's integrating front end),
so level and still it reads +9.81 on z.  Rate ``ω`` is ``Rᵀ ω_world``.  Bias and white
noise come from :mod:`polaris_cli.imu_noise` (PhidgetSpatial Precision by default, MPU-6050
selectable, or "ideal"), one unit's bias drawn from the backend seed, σ scaled to the
sample rate (``ImuNoiseModel.at_rate``), saturated at the sensor's full scale
(:data:`FULL_SCALE`; "ideal" neither adds noise nor saturates).  ``imu_rate``
(default: the model's 1000 Hz, at most one sample per physics step) gives several
samples per control tick: :meth:`imu_burst` returns those since the previous read,
the Observation the newest.

Pushes: :meth:`apply_push` queues a :class:`Push`; from ``t_start`` for ``duration``
the force (torso frame, rotated by the torso's yaw into the world, kept horizontal)
acts on the torso at the bottom of its collision box (``push.force_height``: the torso
origin on Polaris, the bottom centre of its torso) raised by ``push.height``, every
physics sub-step.  Deep surfaces (``pile_drag_ns_per_m`` in the surface's [extra]) drag
a foot that is below the top of the pile, every sub-step (surfaces.py).
"""

from __future__ import annotations

import contextlib
import math
import os
import sys
import time
from collections.abc import Sequence
from typing import TYPE_CHECKING, ClassVar

import numpy as np

from polaris_cli.backends.base import Backend
from polaris_cli.backends.sim_common import (
    FULL_SCALE,
    ImuUnit,
    SimulatedBackend,
    gains_key,
    imu_batch,
    pendulum_release,
    world_scales,
)
from polaris_cli.backends.sim_common import standing as _standing
from polaris_cli.errors import DeviceError, ParameterError
from polaris_cli.imu_noise import check_imu_unit, trial_unit
from polaris_cli.servos import (
    ARMATURE,
    P_GAIN_DEFAULT,
    PWM_MAX,
    TICKS_PER_RAD,
    ServoBank,
    servo_gains,
)
from polaris_cli.surfaces import apply_surface
from polaris_cli.types import G, ImuSample, JointTargets, Observation, Push, SimTruth, Surface
from polaris_cli.urdf import resolved_urdf

if TYPE_CHECKING:
    from polaris_cli.robot import RobotSpec


#: shared with backends/mujoco.py (re-exported here for the code that imports them)
__all__ = ["ARMATURE", "FULL_SCALE", "P_GAIN_DEFAULT", "PWM_MAX", "TICKS_PER_RAD",
           "PybulletBackend", "servo_gains"]
GROUND_HALF = 50.0  # m, the ground is a 100 m x 100 m slab


def _import_pybullet():  # noqa: ANN202 - the module
    """pybullet, imported without the "pybullet build time" banner its C module prints
    (on the process's stderr, below Python: only a file-descriptor swap hides it)."""
    if "pybullet" in sys.modules:
        return sys.modules["pybullet"]
    sys.stderr.flush()
    saved = os.dup(2)
    try:
        with open(os.devnull, "wb") as null:
            os.dup2(null.fileno(), 2)
            try:
                import pybullet
            except ImportError as exc:  # pragma: no cover - pybullet is a dependency
                raise DeviceError(f"the pybullet backend needs pybullet ({exc}); "
                                  "pip install pybullet") from exc
    finally:
        os.dup2(saved, 2)
        os.close(saved)
    return pybullet


#: where the servos' rotor inertia goes (pybullet has no joint armature): "link", all of
#: it on the child link (the default); "stable", only the least the explicit servo law
#: needs on each light link (:meth:`PybulletBackend._add_armature`)
ARMATURE_MODELS = ("link", "stable")
#: "stable": each light link's inertia about its axis lifted to this x B·h
STABLE_MARGIN = 2.0


class PybulletBackend(SimulatedBackend, Backend):
    """Polaris in pybullet, DIRECT mode unless ``gui``; implements Pushable.

    Options (all keyword): ``gui`` open a window; ``physics_hz`` physics rate (default
    1000); ``solver_iterations`` (default 50, pybullet's default); ``imu_rate`` IMU
    samples per second (default: the IMU model's rate); ``imu_model`` overrides the
    robot's ``[imu] model`` ("phidget_spatial_precision" | "mpu6050" | "ideal");
    ``p_gain`` / ``d_gain`` one Dynamixel Position P / D Gain register value for every
    joint (default: each joint's, robot.toml ``[servo_gains]``); ``quantise`` encoder
    quantisation of the reading (default on);
    ``truth`` compute SimTruth in every read (default on); ``settle`` seconds of
    physics before t = 0 holding the pose the walking engine starts from
    (gait.standing_targets; default 0.5 s: the robot is placed with its soles on the
    ground and would otherwise start by landing in its stance).
    """

    name: ClassVar[str] = "pybullet"
    description: ClassVar[str] = "pybullet physics, torque/speed-limited servo model, sim IMU"
    model_label: ClassVar[str] = "pybullet rigid-body physics (Dynamixel servo model, armature)"
    #: the servos are compliant: gaits should use their sag feed-forward at ``p_gain``
    servo_sag: ClassVar[bool] = True

    def __init__(self, gui: bool = False, physics_hz: float = 500.0,
                 solver_iterations: int = 50, imu_rate: float | None = None,
                 imu_model: str | None = None, p_gain: float | None = None,
                 d_gain: float | None = None,
                 quantise: bool = True, truth: bool = True, settle: float = 0.5,
                 mass_scale: Sequence[float] | None = None,
                 torque_scale: Sequence[float] | None = None, imu_unit: str = "robot",
                 armature: str = "link") -> None:
        if armature not in ARMATURE_MODELS:
            raise ParameterError(f"armature = {armature!r}: pybullet has no joint armature; "
                                 f"give one of {', '.join(ARMATURE_MODELS)} (the rotor "
                                 "inertia on the child links), or --backend mujoco for "
                                 "\"joint\"")
        self.armature = armature
        if physics_hz <= 0 or not math.isfinite(physics_hz):
            raise ParameterError(f"physics_hz = {physics_hz}; it must be > 0")
        if (p_gain is not None and not p_gain > 0) or (d_gain is not None and not d_gain >= 0):
            raise ParameterError(f"servo gains P = {p_gain}, D = {d_gain}; need P > 0, D >= 0")
        self.gui, self.physics_hz = gui, float(physics_hz)
        self.solver_iterations = int(solver_iterations)
        self.imu_rate_opt, self.imu_model_opt = imu_rate, imu_model
        self.imu_unit = check_imu_unit(imu_unit)  # imu_noise.IMU_UNITS
        #: one P / D register value for every joint; None: each joint's (robot.toml)
        self.p_gain = None if p_gain is None else float(p_gain)
        self.d_gain = None if d_gain is None else float(d_gain)
        self.quantise, self.want_truth = quantise, truth
        if settle < 0 or not math.isfinite(settle):
            raise ParameterError(f"settle = {settle} s; it must be >= 0")
        self.settle = float(settle)
        # randomised worlds: per-link mass factors (base first, then URDF link order)
        # and per-servo stall-torque factors (joint order); extra entries are ignored
        self.mass_scale, self.torque_scale = world_scales(mass_scale, torque_scale)
        self.p = _import_pybullet()
        self.cid: int | None = None
        self._saved: tuple | None = None  # (key, pybullet state id) of the settled world
        self.robot: RobotSpec | None = None
        self._pushes: list[Push] = []
        self._pendulum: dict | None = None  # a swinging 2 kg body (push model "pendulum")
        self.pendulum_impulse: float | None = None  # N*s it delivered to the robot
        self.pendulum_contact_t: float | None = None  # s: when the ball first touched it
        self._imu_batch: tuple[ImuSample, ...] = ()
        self._since_read: list[ImuSample] = []
        self._burst: tuple[ImuSample, ...] = ()

    # ------------------------------------------------------------------ set-up
    def _connect(self) -> None:
        p = self.p
        if self.cid is not None:
            p.resetSimulation(physicsClientId=self.cid)
            return
        if self.gui and sys.platform.startswith("linux") and not (
                os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
            # pybullet's GUI would end the whole process without an X server
            raise DeviceError("--gui needs a display (DISPLAY is not set); run without "
                              "--gui, or write a video with --video out.gif")
        self.cid = p.connect(p.GUI if self.gui else p.DIRECT)
        if self.cid < 0:
            raise DeviceError("pybullet could not connect (no display for --gui?)")
        if self.gui:
            p.configureDebugVisualizer(p.COV_ENABLE_GUI, 0, physicsClientId=self.cid)

    def reset(self, robot: RobotSpec, surface: Surface, seed: int) -> Observation:
        """Robot in its settled home stance on ``surface`` at t = 0; the first reading.

        The world is built and settled once per (robot, surface, options); later resets
        with the same ones restore that saved state (bit-identical to building it again,
        tested), so a reset costs about a millisecond instead of about 50.
        """
        key = (robot.name, str(robot.urdf_path), repr(surface), self.physics_hz,
               self.solver_iterations, self.settle, gains_key(robot, self.p_gain, self.d_gain),
               self.mass_scale, self.torque_scale, self.armature)
        if self._pendulum is not None or self.pendulum_impulse is not None:
            self._saved = None  # a pendulum body was added to this world: build it anew
        self._pendulum, self.pendulum_impulse = None, None
        self.pendulum_contact_t = None
        if self.cid is not None and self._saved is not None and self._saved[0] == key:
            self.p.restoreState(self._saved[1], physicsClientId=self.cid)
        else:
            self._build(robot, surface)
            self._saved = (key, self.p.saveState(physicsClientId=self.cid))
        self.robot, self.surface, self.seed = robot, surface, int(seed)
        self._episode()
        return self.read()

    def _build(self, robot: RobotSpec, surface: Surface) -> None:
        """Load the world, set the dynamics and let the robot settle (no IMU noise)."""

        p = self.p
        self._connect()
        cid = self.cid
        self.robot, self.surface = robot, surface
        self.dt = 1.0 / robot.control_hz
        self.substeps = max(1, round(self.physics_hz * self.dt))
        self.h = self.dt / self.substeps
        p.setGravity(0, 0, -G, physicsClientId=cid)
        p.setPhysicsEngineParameter(fixedTimeStep=self.h, numSubSteps=0,
                                    numSolverIterations=self.solver_iterations,
                                    deterministicOverlappingPairs=1, physicsClientId=cid)
        # the ground: a large box so that soft contacts have a face to sink into
        # (a box, not an infinite plane: a plane's AABB overlaps every link, so the
        # broadphase would send all 20 links to the narrowphase every sub-step)
        half = [GROUND_HALF, GROUND_HALF, 0.5]
        col = p.createCollisionShape(p.GEOM_BOX, halfExtents=half, physicsClientId=cid)
        vis = p.createVisualShape(p.GEOM_BOX, halfExtents=half,
                                  rgbaColor=surface_colour(surface.name), physicsClientId=cid)
        self.ground = p.createMultiBody(0, col, vis, basePosition=[0, 0, -0.5],
                                        physicsClientId=cid)


        self.body = p.loadURDF(str(resolved_urdf(robot, "pybullet")), [0, 0, 1.0],
                               useFixedBase=False,
                               flags=p.URDF_USE_INERTIA_FROM_FILE, physicsClientId=cid)
        names: dict[str, int] = {}
        links: dict[str, int] = {}
        parent: dict[int, int] = {}
        for i in range(p.getNumJoints(self.body, physicsClientId=cid)):
            info = p.getJointInfo(self.body, i, physicsClientId=cid)
            names[info[1].decode()] = i
            links[info[12].decode()] = i
            parent[i] = info[16]
        links[robot.frames["torso"]] = -1
        try:
            self.jidx = [names[j.name] for j in robot.joints]
        except KeyError as exc:
            raise DeviceError(f"joint {exc} of robot.toml is not in the URDF that pybullet "
                              "loaded") from exc
        self.nlinks = len(names)
        self.imu_link = links[robot.imu_link]
        self.sole_links = (links[robot.frames["left_sole"]], links[robot.frames["right_sole"]])
        # the collision bodies of the feet are the soles' parents (the sole is a frame)
        self.foot_links = tuple(parent[s] for s in self.sole_links)
        self.link_ids = list(range(self.nlinks))
        # no air drag (pybullet's default 0.04 damping on every link is not physics)
        for li in [-1, *self.link_ids]:
            p.changeDynamics(self.body, li, linearDamping=0.0, angularDamping=0.0,
                             physicsClientId=cid)
        if self.mass_scale is not None:
            for k, li in enumerate([-1, *self.link_ids]):
                if k >= len(self.mass_scale):
                    break
                info = p.getDynamicsInfo(self.body, li, physicsClientId=cid)
                f = self.mass_scale[k]
                p.changeDynamics(self.body, li, mass=info[0] * f,
                                 localInertiaDiagonal=[v * f for v in info[2]],
                                 physicsClientId=cid)
        self.masses = np.array([p.getDynamicsInfo(self.body, li, physicsClientId=cid)[0]
                                for li in [-1, *self.link_ids]])
        self.mass = float(self.masses.sum())
        self.base_inertial = np.array(p.getDynamicsInfo(self.body, -1, physicsClientId=cid)[3])
        # servo models, one row per joint (polaris_cli.servos.ServoBank, shared with mujoco)
        self.servos = ServoBank(robot, self.p_gain, self.d_gain, self.torque_scale)
        self._add_armature(robot, names)
        apply_surface(p, cid, self.ground, self.body, self.foot_links, surface)
        self.kp, self.kd = self.servos.kp, self.servos.kd
        self.stall, self.w0 = self.servos.stall, self.servos.w0
        self.duty_gain = self.servos.duty_gain  # duty per radian of error
        self.lower, self.upper = robot.lower, robot.upper
        # pybullet's default velocity motors off: the joints are ours
        n = len(self.jidx)
        p.setJointMotorControlArray(self.body, self.jidx, p.VELOCITY_CONTROL,
                                    forces=[0.0] * n, physicsClientId=cid)

        # home pose, standing with the soles on the ground
        self.goal = robot.clamp(robot.home_q.copy())
        for k, qi in zip(self.jidx, self.goal, strict=True):
            p.resetJointState(self.body, k, float(qi), 0.0, physicsClientId=cid)
        p.resetBasePositionAndOrientation(self.body, [0, 0, 1.0], [0, 0, 0, 1],
                                          physicsClientId=cid)
        zmin = min(p.getAABB(self.body, fl, physicsClientId=cid)[0][2] for fl in self.foot_links)
        p.resetBasePositionAndOrientation(self.body, [0, 0, 1.0 - zmin], [0, 0, 0, 1],
                                          physicsClientId=cid)
        self.t = 0.0
        self.nstep = 0
        self._pushes = []
        self._pile_drag = float(surface.extra.get("pile_drag_ns_per_m", 0.0))
        self._pile_depth = float(surface.extra.get("pile_depth_m", 0.0))

        self._imu_unit = ImuUnit.ideal(self.h)  # the settle draws no random numbers
        self.noise, self.imu_every, self.imu_dt = None, 1, self.h
        self._imu_raw: list[tuple] = []
        self._since_read: list[ImuSample] = []
        self.torque = np.zeros(n)
        self._read_joints()
        ls = p.getLinkState(self.body, self.imu_link, computeLinkVelocity=1,
                            physicsClientId=cid)
        self._imu_v_prev = np.array(ls[6])
        # let the robot settle into its stance (contacts, servo sag) before t = 0, so
        # that the first observations are not the landing of a robot dropped in place;
        # it holds the pose the walking engine starts from (gait.standing_targets)
        self._wall0 = time.perf_counter()
        if self.settle > 0:
            self.goal = robot.clamp(_standing(robot, self.p_gain))
            for _ in range(round(self.settle / self.dt)):
                self.step()

    def _episode(self) -> None:
        """Per-reset state: time, pushes, the seeded IMU unit, the first sample."""
        p, cid, robot = self.p, self.cid, self.robot
        assert robot is not None
        self.t, self.nstep = 0.0, 0
        self._pushes = []
        self.goal = robot.clamp(_standing(robot, self.p_gain)) if self.settle > 0 else \
            robot.clamp(robot.home_q.copy())
        self._read_joints()
        self.torque = np.zeros(len(self.jidx))
        # IMU: noise model, rate, one unit's bias from the seed
        self.rng = np.random.default_rng(self.seed)
        model = self.imu_model_opt or robot.imu_model
        unit = ImuUnit.draw(model, self.rng, self.imu_rate_opt, self.physics_hz, self.h,
                            trial_unit(self.imu_unit, robot.name, model))
        self._imu_unit = unit
        self.noise, self.imu_every, self.imu_dt = unit.noise, unit.every, unit.dt
        self._wall0 = time.perf_counter()
        self._imu_raw = []
        ls = p.getLinkState(self.body, self.imu_link, computeLinkVelocity=1,
                            physicsClientId=cid)
        self._imu_v_prev = np.array(ls[6])
        self._since_read = []
        self._sample_imu()  # the first reading: still, reads gravity
        self._flush_imu()

    def _add_armature(self, robot: RobotSpec, names: dict[str, int]) -> None:
        """Reflected rotor inertia of each servo, added to its child link about the axis:
        all of it ("link"), or ("stable") only what lifts the link's own inertia about
        the axis to ``B·h``, the least for which the explicit servo law's damping ``B``
        (back-EMF + D term) does not overshoot in one physics step ``h``."""
        p, cid = self.p, self.cid
        damping = self.servos.stall / self.servos.w0 + self.servos.kd
        for i, j in enumerate(robot.joints):
            k = names[j.name]
            ia = ARMATURE.get(j.servo_model, 0.0)
            if ia <= 0.0:
                continue
            info = p.getJointInfo(self.body, k, physicsClientId=cid)
            axis = np.abs(np.array(info[13]))
            norm = max(axis.sum(), 1e-12)
            dyn = p.getDynamicsInfo(self.body, k, physicsClientId=cid)
            if self.armature == "stable":
                own = float(np.dot(np.array(dyn[2]), axis / norm))
                ia = min(ia, max(0.0, STABLE_MARGIN * float(damping[i]) * self.h - own))
            inertia = np.array(dyn[2]) + ia * axis / norm
            p.changeDynamics(self.body, k, localInertiaDiagonal=inertia.tolist(),
                             physicsClientId=cid)

    # ------------------------------------------------------------------ the loop
    def _require(self) -> RobotSpec:
        if self.robot is None or self.cid is None:
            raise DeviceError("pybullet backend used before reset(); call reset(robot, surface, "
                              "seed)")
        return self.robot

    def _read_joints(self) -> None:
        st = self.p.getJointStates(self.body, self.jidx, physicsClientId=self.cid)
        self.q = np.fromiter((s[0] for s in st), float, len(st))
        self.dq = np.fromiter((s[1] for s in st), float, len(st))

    def servo_torque(self, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        """The torques the servo model gives at joint state (q, dq) for ``self.goal``.

        ``u = clip(K/τ_stall · (q* − q), ±1)``; ``τ = τ_stall (u − q̇/ω₀) − K_D q̇``,
        clipped to ``±τ_stall · max(0, 1 − |q̇|/ω₀)``.
        """
        return self.servos.torque(self.goal, q, dq)

    def step(self) -> None:
        """Advance one control period: ``substeps`` physics steps, the servo model and
        the IMU evaluated at every one (allocation-light: this is the hot loop)."""
        self._require()
        p, cid, body, jidx = self.p, self.cid, self.body, self.jidx
        torque_mode = p.TORQUE_CONTROL
        set_motors, sim_step, joint_states = (p.setJointMotorControlArray, p.stepSimulation,
                                              p.getJointStates)
        link_state, imu_link = p.getLinkState, self.imu_link
        goal, servo = self.goal, self.servos.torque_into
        tau = np.empty(len(jidx))
        q, dq = self.q, self.dq
        imu_raw = self._imu_raw
        for _ in range(self.substeps):
            servo(goal, q, dq, tau)  # the servo model (servo_torque), in place
            set_motors(body, jidx, torque_mode, forces=tau.tolist(), physicsClientId=cid)
            if self._pushes:
                self._apply_pushes()
            if self._pendulum is not None:
                self._pendulum_substep()
            if self._pile_drag > 0.0:
                self._apply_pile_drag()
            sim_step(physicsClientId=cid)
            self.nstep += 1
            qd = np.array([s[:2] for s in joint_states(body, jidx, physicsClientId=cid)])
            q, dq = qd[:, 0], qd[:, 1]
            if self.nstep % self.imu_every == 0:
                ls = link_state(body, imu_link, computeLinkVelocity=1, physicsClientId=cid)
                imu_raw.append((self.nstep * self.h, ls[5], ls[6], ls[7]))
        self.t = self.nstep * self.h
        self.q, self.dq, self.torque = q, dq, tau
        self._flush_imu()
        if self.gui:  # watching: no faster than real time
            ahead = self.t - (time.perf_counter() - self._wall0)
            if ahead > 0:
                time.sleep(ahead)

    # ------------------------------------------------------------------ IMU
    def _sample_imu(self) -> None:
        ls = self.p.getLinkState(self.body, self.imu_link, computeLinkVelocity=1,
                                 physicsClientId=self.cid)
        self._imu_raw.append((self.t, ls[5], ls[6], ls[7]))

    def _flush_imu(self) -> None:
        """Turn the raw link states of this tick into IMU samples (vectorised).

        a_k = (v_k − v_{k−1}) / Δt_imu,  f_k = R_kᵀ (a_k − g),  ω_k = R_kᵀ ω_world,k
        """
        raw = self._imu_raw
        if not raw:
            return
        mat = self.p.getMatrixFromQuaternion
        n = len(raw)
        R = np.array([mat(r[1]) for r in raw]).reshape(n, 3, 3)  # body -> world
        v = np.array([r[2] for r in raw])
        w = np.array([r[3] for r in raw])
        acc, gyro = self._imu_unit.readings(getattr(self, "rng", None), R, v, w,
                                            self._imu_v_prev, bool(self.nstep))
        self._imu_v_prev = v[-1]
        self._imu_batch = imu_batch([r[0] for r in raw], acc, gyro)
        self._since_read.extend(self._imu_batch)
        self._imu_raw = []

    # ------------------------------------------------------------------ truth
    def torso_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """(torso origin in the world, quaternion xyzw): the URDF link frame."""
        pos, quat = self.p.getBasePositionAndOrientation(self.body, physicsClientId=self.cid)
        R = np.array(self.p.getMatrixFromQuaternion(quat)).reshape(3, 3)
        return np.array(pos) - R @ self.base_inertial, np.array(quat)

    def sole_positions(self) -> np.ndarray:
        """(2, 3) world positions of the left and right sole frames (sim truth)."""
        st = self.p.getLinkStates(self.body, list(self.sole_links), physicsClientId=self.cid)
        return np.array([s[4] for s in st])

    def contacts(self) -> tuple[tuple[bool, bool], bool]:
        """((left foot, right foot) touch the ground, anything else touches it)."""
        pts = self.p.getContactPoints(self.body, self.ground, physicsClientId=self.cid)
        left = right = other = False
        lf, rf = self.foot_links
        for c in pts:
            li = c[3]
            if li == lf:
                left = True
            elif li == rf:
                right = True
            else:
                other = True
        return (left, right), other

    def truth(self) -> SimTruth:
        p, cid, body = self.p, self.cid, self.body
        pos, quat = self.torso_pose()
        lin, ang = p.getBaseVelocity(body, physicsClientId=cid)
        bpos, _ = p.getBasePositionAndOrientation(body, physicsClientId=cid)
        st = p.getLinkStates(body, self.link_ids, computeLinkVelocity=1, physicsClientId=cid)
        cps = np.array([bpos] + [s[0] for s in st])
        cvs = np.array([lin] + [s[6] for s in st])
        com = self.masses @ cps / self.mass
        com_vel = self.masses @ cvs / self.mass
        feet, other = self.contacts()
        return SimTruth(pos, quat, np.array(lin), np.array(ang), com, com_vel, feet, other)

    def tilt(self) -> float:
        """Angle (rad) between the torso's z axis and the vertical."""
        _, quat = self.p.getBasePositionAndOrientation(self.body, physicsClientId=self.cid)
        R = self.p.getMatrixFromQuaternion(quat)
        return math.acos(max(-1.0, min(1.0, R[8])))


    # ------------------------------------------------------------------ pushes
    def hold_still(self, roll: float, pitch: float, n: int,
                   settle_s: float = 0.05) -> list[ImuSample]:
        """``n`` IMU readings with the torso held static (mass 0) at (roll, pitch) rad,
        after ``settle_s`` of it: the finite-difference IMU then reads exactly the
        rotated gravity plus the unit's bias and noise (the stationary calibration).
        The held world is not the walking one: the next reset builds it anew."""
        robot = self._require()
        p, cid, body = self.p, self.cid, self.body
        p.changeDynamics(body, -1, mass=0.0, physicsClientId=cid)
        self._saved = None
        quat = p.getQuaternionFromEuler([roll, pitch, 0.0])
        p.resetBasePositionAndOrientation(body, [0.0, 0.0, 1.5], quat, physicsClientId=cid)
        p.resetBaseVelocity(body, [0, 0, 0], [0, 0, 0], physicsClientId=cid)
        self.read()
        out: list[ImuSample] = []
        settle = max(1, round(settle_s / self.dt))
        ticks = 0
        while len(out) < n:
            self.write(JointTargets(robot.home_q.copy()))
            self.step()
            self.read()
            ticks += 1
            if ticks > settle:
                out.extend(self.imu_burst())
        return out[:n]

    def apply_pendulum(self, push: Push, distance: float, mass: float | None = None,
                       rope: float | None = None, hit_height: float | None = None,
                       radius: float = 0.05) -> None:
        """The second push model: a real ``mass`` kg ball on a ``rope`` m rope, released
        ``distance`` m (horizontal) from the torso so that it hits at ``push.t_start``;
        ``mass`` and ``rope`` default to the robot's pendulum (robot.toml ``[push]``,
        else the thesis's 2 kg on 1.4 m: ``polaris_cli.push.robot_pendulum``).

        The rope is a rigid point-to-point constraint (taut); the swing time is the exact
        pendulum quarter period, ``√(l/g)·K(sin(θ₀/2))``.  The ball hits the side
        ``push.angle_deg`` at ``hit_height`` above the torso origin (default: the robot's
        ``[push] hit_height_m``, else its torso collision box's mid-height, our reading of
        the RoboCup rule "the torso", plus ``push.height``), on the face of that box
        (``sim_common.pendulum_release``).
        The impulse it actually delivers (sum of contact normal forces × time) is kept in
        :attr:`pendulum_impulse`; after the first contact ends the ball is removed so it
        cannot hit twice.
        """
        robot = self._require()
        self._pendulum = pendulum_release(push, distance, mass, rope, hit_height, radius,
                                          robot)

    def _pendulum_substep(self) -> None:
        pd, p, cid = self._pendulum, self.p, self.cid
        assert pd is not None
        if pd["ball"] is None:
            if self.t + 1e-12 < pd["release"]:
                return
            pos, quat = self.torso_pose()
            yaw = p.getEulerFromQuaternion(quat)[2]
            a = math.radians(pd["push"].angle_deg) + yaw
            u = np.array([math.cos(a), math.sin(a), 0.0])  # the way the ball moves the robot
            hit = np.asarray(pos) - u * pd["standoff"] + np.array([0, 0, pd["hit_height"]])
            pivot = hit + np.array([0.0, 0.0, pd["rope"]])
            start = pivot + pd["rope"] * (-u * math.sin(pd["theta"])
                                          + np.array([0, 0, -math.cos(pd["theta"])]))
            col = p.createCollisionShape(p.GEOM_SPHERE, radius=pd["radius"], physicsClientId=cid)
            vis = p.createVisualShape(p.GEOM_SPHERE, radius=pd["radius"],
                                      rgbaColor=[0.8, 0.1, 0.1, 1], physicsClientId=cid)
            ball = p.createMultiBody(pd["mass"], col, vis, basePosition=start.tolist(),
                                     physicsClientId=cid)
            p.changeDynamics(ball, -1, linearDamping=0.0, angularDamping=0.0,
                             restitution=0.0, physicsClientId=cid)
            p.setCollisionFilterPair(ball, self.ground, -1, -1, 0, physicsClientId=cid)
            pd["constraint"] = p.createConstraint(
                ball, -1, -1, -1, p.JOINT_POINT2POINT, [0, 0, 0],
                (pivot - start).tolist(), pivot.tolist(), physicsClientId=cid)
            pd["ball"] = ball
            return
        ball = pd["ball"]
        force = sum(c[9] for c in p.getContactPoints(ball, self.body, physicsClientId=cid))
        if force > 0:
            if not pd["touched"]:
                self.pendulum_contact_t = self.nstep * self.h  # the state it was seen in
            pd["impulse"] += force * self.h
            pd["touching"] = pd["touched"] = True
            pd["apart"] = 0
        elif pd["touched"]:
            pd["apart"] += 1
            if pd["apart"] > 10:  # the first contact is over: take the ball away
                p.removeConstraint(pd["constraint"], physicsClientId=cid)
                p.removeBody(ball, physicsClientId=cid)
                self.pendulum_impulse = pd["impulse"]
                self._pendulum = None
                return
        self.pendulum_impulse = pd["impulse"]

    def _apply_pushes(self) -> None:
        t = self.t  # the sub-step about to run covers [t, t + h)
        live = []
        for push in self._pushes:
            if t + 1e-12 >= push.t_start + push.duration:
                continue
            live.append(push)
            if t + 1e-12 < push.t_start:
                continue
            pos, quat = self.torso_pose()
            yaw = self.p.getEulerFromQuaternion(quat)[2]
            f = push.force_vector()
            c, s = math.cos(yaw), math.sin(yaw)
            fw = [c * f[0] - s * f[1], s * f[0] + c * f[1], 0.0]
            at = [float(pos[0]), float(pos[1]),
                  float(pos[2]) + (self._push_z0 + push.height)]
            self.p.applyExternalForce(self.body, -1, fw, at, self.p.WORLD_FRAME,
                                      physicsClientId=self.cid)
        self._pushes = live

    def _apply_pile_drag(self) -> None:
        """Deep pile (turf): a foot below the pile top is dragged against its horizontal
        velocity, ``F = −c · v_h · immersion``, immersion = (depth − sole height)/depth."""
        p, cid, body = self.p, self.cid, self.body
        st = p.getLinkStates(body, list(self.sole_links), computeLinkVelocity=1,
                             physicsClientId=cid)
        for fl, s in zip(self.foot_links, st, strict=True):
            z = s[4][2]
            if z >= self._pile_depth:
                continue
            imm = min(1.0, (self._pile_depth - z) / self._pile_depth)
            v = s[6]
            c = -self._pile_drag * imm
            p.applyExternalForce(body, fl, [c * v[0], c * v[1], 0.0], list(s[4]),
                                 p.WORLD_FRAME, physicsClientId=cid)

    # ------------------------------------------------------------------ close
    def close(self) -> None:
        if self.cid is not None:
            with contextlib.suppress(Exception):  # already gone
                self.p.disconnect(physicsClientId=self.cid)
            self.cid = None
            self._saved = None


def surface_colour(name: str) -> list[float]:
    return {"concrete": [0.6, 0.6, 0.6, 1], "carpet": [0.55, 0.25, 0.25, 1],
            "turf": [0.2, 0.55, 0.2, 1]}.get(name, [0.5, 0.5, 0.5, 1])
