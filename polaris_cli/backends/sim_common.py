"""What the physics backends share: the simulated IMU and the standing targets.

backends/pybullet.py and backends/mujoco.py read the same IMU model (specific force
from the finite difference of the IMU link's world velocity, bias and white noise of
one unit drawn from the seed, saturation at the sensor's full scale) and settle the
robot holding the same pose; the servo model they share is :class:`polaris_cli.servos.
ServoBank`.  The IMU model is described in backends/pybullet.py's docstring.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from polaris_cli import imu_models
from polaris_cli.errors import ParameterError, UnknownNameError
from polaris_cli.imu_noise import noise_preset
from polaris_cli.push import contact_height, force_height, robot_pendulum, torso_box
from polaris_cli.servos import TICKS_PER_RAD
from polaris_cli.types import G, ImuSample, JointTargets, Observation, Push

if TYPE_CHECKING:
    from polaris_cli.robot import RobotSpec


class _FullScale(Mapping[str, tuple[float, float]]):
    """IMU name -> (m/s², rad/s) full scale, read from the IMU files; an IMU whose file
    gives none is absent (its readings never saturate)."""

    def __getitem__(self, name: str) -> tuple[float, float]:
        try:
            fs = imu_models.full_scale(name)
        except UnknownNameError:
            raise KeyError(name) from None
        if fs is None:
            raise KeyError(name)
        return fs

    def __iter__(self) -> Iterator[str]:
        return iter([n for n in imu_models.imu_names() if imu_models.full_scale(n) is not None])

    def __len__(self) -> int:
        return sum(1 for _ in self)


#: IMU full-scale ranges (m/s², rad/s) the readings saturate at, from each IMU file's
#: ``full_scale_g`` / ``full_scale_deg_s`` (polaris_cli/data/imus): PhidgetSpatial
#: Precision ±8 g, ±2000 °/s (SPEC.md, §3.2.1.5); MPU-6050 at its power-on default
#: ±2 g, ±250 °/s (PS-MPU-6000A-00; the thesis does not say how it was configured);
#: BNO055 at its defaults, ±4 g, ±2000 °/s.
FULL_SCALE: Mapping[str, tuple[float, float]] = _FullScale()


def noise_model(name: str, rng: np.random.Generator, unit: int | None = None) -> Any:
    """The IMU noise model ``name`` (an IMU file's, polaris_cli/data/imus or a plugin's)
    with one unit's bias (``ImuNoiseModel.draw_unit``: drawn from ``rng``, or unit
    ``unit``'s); None = ideal."""
    if name in imu_models.IDEAL_NAMES:
        return None

    return noise_preset(name).draw_unit(rng, unit)


_STANDING: dict[tuple[Any, ...], np.ndarray] = {}


def gains_key(robot: RobotSpec, p_gain: float | None, d_gain: float | None) -> tuple[float, ...]:
    """The servo gains a world is built with, per joint, as a cache key: a robot.toml
    whose gains changed is a new world even under the same robot name."""
    p, d = robot.position_gains(p_gain, d_gain)
    return tuple(p) + tuple(d)


def standing(robot: RobotSpec, p_gain: float | None) -> np.ndarray:
    """gait.standing_targets for this robot and P gain (None: each joint's own),
    computed once per process."""
    key = (robot.name, str(robot.urdf_path), tuple(robot.position_gains(p_gain)[0]))
    if key not in _STANDING:
        from polaris_cli.gait import standing_targets

        _STANDING[key] = standing_targets(robot, True if p_gain is None else p_gain)
    return _STANDING[key]


@dataclass
class ImuUnit:
    """One episode's simulated IMU: its noise model (None = ideal), the physics steps
    between two samples (``every``) and the sample period ``dt``."""

    noise: Any
    every: int
    dt: float
    acc_sigma: np.ndarray | None = None
    gyro_sigma: np.ndarray | None = None
    acc_bias: np.ndarray | None = None
    gyro_bias: np.ndarray | None = None
    full_scale: tuple[float, float] | None = None

    @classmethod
    def ideal(cls, h: float) -> ImuUnit:
        """The IMU while the world settles: every sub-step, no noise, no random numbers."""
        return cls(None, 1, h)

    @classmethod
    def draw(cls, model: str, rng: np.random.Generator, rate: float | None,
             physics_hz: float, h: float, unit: int | None = None) -> ImuUnit:
        """The unit ``model`` with its bias drawn from ``rng`` (or unit ``unit``'s),
        sampled at ``rate`` Hz (default: the model's rate, 1000 Hz for "ideal"), at most
        once per sub-step."""
        noise = noise_model(model, rng, unit)
        rate = float(rate or (noise.sample_rate if noise else 1000.0))
        if rate <= 0 or not math.isfinite(rate):
            raise ParameterError(f"imu_rate = {rate} Hz; it must be > 0")
        every = max(1, round(physics_hz / rate))
        dt = every * h
        if noise is None:
            return cls(None, every, dt)
        # the finite difference averages over the sample period, so the bandwidth
        # follows the rate: σ scales with sqrt(rate) at the sensor's noise density
        noise = noise.at_rate(1.0 / dt)
        return cls(noise, every, dt, np.array(noise.acc_noise), np.array(noise.gyro_noise),
                   np.array(noise.acc_bias), np.array(noise.gyro_bias),
                   FULL_SCALE.get(noise.name))

    def readings(self, rng: np.random.Generator | None, R: np.ndarray, v: np.ndarray,
                 w: np.ndarray, v_prev: np.ndarray,
                 started: bool) -> tuple[np.ndarray, np.ndarray]:
        """(specific force, rate) in the IMU frame, (n, 3) each, from n raw states of
        the IMU link: ``R`` (n, 3, 3) link to world, world velocity ``v`` and angular
        velocity ``w``; ``v_prev`` the velocity one sample before the first.

        a_k = (v_k − v_{k−1}) / Δt_imu,  f_k = R_kᵀ (a_k − g),  ω_k = R_kᵀ ω_world,k
        """
        a = np.empty_like(v)
        if started:
            a[0] = v[0] - v_prev
            a[1:] = v[1:] - v[:-1]
            a *= 1.0 / self.dt
        else:
            a[:] = 0.0
        a[:, 2] += G
        acc = (a[:, None, :] @ R)[:, 0, :]  # Rᵀ a, row-wise
        gyro = (w[:, None, :] @ R)[:, 0, :]
        if self.noise is not None:
            assert rng is not None
            n = len(v)
            noise = rng.standard_normal((2, n, 3))
            acc += self.acc_bias + noise[0] * self.acc_sigma
            gyro += self.gyro_bias + noise[1] * self.gyro_sigma
            if self.full_scale is not None:  # the sensor saturates at its range
                np.clip(acc, -self.full_scale[0], self.full_scale[0], out=acc)
                np.clip(gyro, -self.full_scale[1], self.full_scale[1], out=gyro)
        return acc, gyro


def imu_batch(t: list[float], acc: np.ndarray, gyro: np.ndarray) -> tuple[ImuSample, ...]:
    """ImuSamples from the rows of :meth:`ImuUnit.readings`."""
    return tuple(ImuSample(ti, acc[i], gyro[i]) for i, ti in enumerate(t))


class SimulatedBackend:
    """What the physics backends share above the physics: the observation (encoder
    quantised, truth on request), the IMU burst, goal checking and the push queue.

    A backend that mixes it in keeps ``robot``, ``t``, ``q``, ``dq``, ``goal``,
    ``lower`` / ``upper``, ``quantise``, ``want_truth``, ``_imu_batch``,
    ``_since_read``, ``_burst`` and ``_pushes``, and has ``_require()`` and ``truth()``.
    """

    def read(self) -> Observation:
        self._require()  # type: ignore[attr-defined]
        self._burst = tuple(self._since_read)
        self._since_read = []
        q = self.q
        if self.quantise:
            q = np.round(q * TICKS_PER_RAD) / TICKS_PER_RAD
        truth = self.truth() if self.want_truth else None
        return Observation(self.t, q, self.dq.copy(), self._imu_batch[-1], truth)

    def imu_samples(self) -> tuple[ImuSample, ...]:
        """The IMU samples of the last step(), oldest first (reset's one before any)."""
        return self._imu_batch

    def imu_burst(self) -> tuple[ImuSample, ...]:
        """IMU samples taken between the read() before the last one and the last one.

        A loop that reads once per tick gets ``imu_rate · dt`` samples, the last being
        ``read().imu``; a second read() without a step() in between gets none.
        """
        return self._burst

    def write(self, targets: JointTargets) -> None:
        robot = self._require()
        q = np.asarray(targets.q, dtype=float)
        if q.shape != (robot.dof,) or not np.all(np.isfinite(q)):
            raise ParameterError(f"joint targets must be {robot.dof} finite angles, got "
                                 f"shape {q.shape}")
        self.goal = np.clip(q, self.lower, self.upper)


    def apply_push(self, push: Push) -> None:
        """Queue a push: force (torso frame) at the bottom of the robot's torso
        (:func:`polaris_cli.push.force_height` above the torso origin: 0 on Polaris,
        whose torso origin is the bottom of its torso box) + ``height`` (world z), from
        ``t_start``."""
        robot = self._require()  # type: ignore[attr-defined]
        if push.duration <= 0 or push.force < 0:
            raise ParameterError(f"push of {push.force} N for {push.duration} s; need "
                                 "force >= 0 and duration > 0")

        self._push_z0 = force_height(robot)
        self._pushes.append(push)

    @property
    def imu_bias(self) -> tuple[np.ndarray, np.ndarray]:
        """(accelerometer, gyroscope) bias of this simulated unit (judges and tests)."""
        if self.noise is None:  # type: ignore[attr-defined]
            return np.zeros(3), np.zeros(3)
        return np.array(self.noise.acc_bias), np.array(self.noise.gyro_bias)

    def fallen(self) -> bool:
        """Sim-truth fall: a body other than the feet touches the ground, or the torso
        tilts more than the robot's ``fall_tilt``."""
        robot = self._require()  # type: ignore[attr-defined]
        return self.contacts()[1] or self.tilt() > robot.fall_tilt



def pendulum_release(push: Push, distance: float, mass: float | None, rope: float | None,
                     hit_height: float | None, radius: float,
                     robot: RobotSpec) -> dict[str, Any]:
    """The pendulum body's set-up: released ``distance`` m (horizontal) from the torso on
    a ``rope`` m rope so that it hits at ``push.t_start`` (the exact quarter period,
    ``√(l/g)·K(sin(θ₀/2))``), at ``hit_height`` above the torso origin, ``radius`` m from
    the torso's side.

    From ``robot`` (polaris_cli.push): ``mass`` and ``rope`` None are its pendulum's
    (:func:`~polaris_cli.push.robot_pendulum`: robot.toml ``[push]``, else the thesis's
    2 kg on 1.4 m); ``hit_height`` None is its contact height
    (:func:`~polaris_cli.push.contact_height`: ``[push] hit_height_m``, else the
    torso link's collision box mid-height, 0.13 m on Polaris) plus ``push.height``; the
    ball's centre starts the swing's bottom ``radius`` beyond the torso's face: half the
    torso box's depth for front / back hits, half its width for side hits
    (:meth:`~polaris_cli.push.TorsoBox.standoff`; 0.06 / 0.10 m on Polaris)."""

    pend = robot_pendulum(robot)
    mass = pend.mass if mass is None else mass
    rope = pend.rope if rope is None else rope
    if not 0 < distance < rope:
        raise ParameterError(f"pendulum release distance {distance} m must lie in (0, "
                             f"{rope}) m")
    torso = torso_box(robot)
    assert torso is not None
    theta = math.asin(distance / rope)
    k = math.sin(theta / 2)
    a, b = 1.0, math.sqrt(1 - k * k)  # arithmetic-geometric mean -> K(k)
    for _ in range(30):
        a, b = (a + b) / 2, math.sqrt(a * b)
    quarter = math.sqrt(rope / G) * math.pi / (2 * a)
    depth = torso.standoff(push.angle_deg)
    if hit_height is None:
        hit_height = contact_height(robot, pend) + push.height
    return {"push": push, "theta": theta, "rope": rope, "mass": mass, "radius": radius,
            "release": push.t_start - quarter, "hit_height": hit_height,
            "standoff": depth + radius, "ball": None, "impulse": 0.0,
            "touching": False, "touched": False, "apart": 0}


def world_scales(mass_scale: Any, torque_scale: Any) -> tuple[tuple[float, ...] | None,
                                                              tuple[float, ...] | None]:
    """A randomised world's per-link mass and per-servo torque factors, checked (> 0)."""
    out = []
    for name, sc in (("mass_scale", mass_scale), ("torque_scale", torque_scale)):
        v = None if sc is None else tuple(map(float, sc))
        if v is not None and any(not (math.isfinite(x) and x > 0) for x in v):
            raise ParameterError(f"{name} factors must be > 0")
        out.append(v)
    return out[0], out[1]
