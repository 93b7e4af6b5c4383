"""Plain data that flows through one control tick (DESIGN.md, "Data flow").

SI units everywhere: metres, seconds, radians, newtons.  Frames follow ROS REP-103:
x forward, y left, z up, attached to the torso origin (bottom centre of the torso).

Push directions name the side of the torso that is hit, in the thesis's polar
convention: 0 deg = back, 90 deg = right, 180 deg = front, 270 deg = left.  A hit on
side ``theta`` pushes the robot along ``(cos theta, sin theta, 0)`` in the torso frame:
a hit on the back (0 deg) pushes it forward (+x), a hit on the right (90 deg) pushes it
left (+y).
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np

from polaris_cli.errors import UnknownNameError

# --------------------------------------------------------------------------- legs

#: joint roles of one leg, hip to foot: what the gait and the leg IK look for
LEG_ROLES = ("hip_yaw", "hip_roll", "hip_pitch", "knee", "ankle_pitch", "ankle_roll")


@dataclass(frozen=True)
class LegDims:
    """Analytic-IK dimensions (thesis symbols thdy, thdz, hthfz, hlkz, kalz), m."""

    thdy: float
    thdz: float
    hthfz: float
    thigh: float
    shank: float
    ankle_height: float


# --------------------------------------------------------------------------- sensing


@dataclass(frozen=True)
class ImuSample:
    """One IMU reading in the IMU frame: specific force (gravity included) and rate."""

    t: float
    acc: np.ndarray  # (3,) m/s^2; reads +9.81 on z when level and still
    gyro: np.ndarray  # (3,) rad/s


@dataclass(frozen=True)
class SimTruth:
    """What only a simulator knows.  Judges (trial.py) may read it; strategies never."""

    base_pos: np.ndarray  # (3,) torso origin in the world
    base_quat: np.ndarray  # (4,) x, y, z, w
    base_lin_vel: np.ndarray  # (3,)
    base_ang_vel: np.ndarray  # (3,)
    com: np.ndarray  # (3,) whole-body centre of mass, world
    com_vel: np.ndarray  # (3,)
    foot_contacts: tuple[bool, bool]  # (left, right) sole touches the ground
    other_contact: bool = False  # any body other than the feet touches the ground


@dataclass(frozen=True)
class ServoStatus:
    """Per-servo readings that only hardware has, in joint order."""

    load: np.ndarray  # fraction of max torque, signed
    voltage: np.ndarray  # V
    temperature: np.ndarray  # deg C
    error_bits: np.ndarray  # the servo's hardware error byte


@dataclass(frozen=True)
class Observation:
    """Everything a control tick may read, in the robot's joint order."""

    t: float
    q: np.ndarray
    dq: np.ndarray
    imu: ImuSample
    truth: SimTruth | None = None
    servo: ServoStatus | None = None
    #: the tick's state estimate (estimation.Estimate) from the robot's own sensors
    estimate: Any = None

    def without_truth(self) -> Observation:
        """The observation a strategy is allowed to see.  Built directly, as is
        :meth:`with_estimate`: ``dataclasses.replace`` cost 6% of a fake-backend trial."""
        return Observation(self.t, self.q, self.dq, self.imu, None, self.servo,
                           self.estimate)

    def with_estimate(self, estimate: Any) -> Observation:
        """This observation with the tick's state estimate attached."""
        return Observation(self.t, self.q, self.dq, self.imu, self.truth, self.servo,
                           estimate)


@dataclass(frozen=True)
class JointTargets:
    """Goal positions (rad) in joint order; backends clamp again before the bus."""

    q: np.ndarray


# --------------------------------------------------------------------------- pushes


class Direction(enum.Enum):
    """The side of the torso that is hit, with its thesis angle in degrees."""

    BACK = 0.0
    RIGHT = 90.0
    FRONT = 180.0
    LEFT = 270.0

    @property
    def label(self) -> str:
        return self.name.lower()

    @classmethod
    def nearest(cls, angle_deg: float) -> Direction:
        """The named side closest to an angle (thesis convention)."""
        a = angle_deg % 360.0
        return min(cls, key=lambda d: abs((a - d.value + 180.0) % 360.0 - 180.0))


class Strength(enum.Enum):
    """Push strength classes; the values are the thesis's release distances in m."""

    LIGHT = 0.30
    MEDIUM = 0.40
    STRONG = 0.50

    @property
    def label(self) -> str:
        return self.name.lower()


#: the thesis's three release distances (light, medium, strong), m: Strength's values
THESIS_DISTANCES: tuple[float, float, float] = tuple(s.value for s in Strength)  # type: ignore[assignment]


#: m/s^2: the gravity the thesis computes with, and our simulators and LIPM models use
G = 9.81
#: m/s^2: standard gravity, the unit IMU datasheets quote accelerations in
G0 = 9.80665


def push_unit_vector(angle_deg: float) -> np.ndarray:
    """Horizontal direction a hit on side ``angle_deg`` pushes the torso, torso frame."""
    a = math.radians(angle_deg)
    return np.array([math.cos(a), math.sin(a), 0.0])


@dataclass(frozen=True)
class Push:
    """A horizontal force applied at the bottom of the torso for ``duration`` s."""

    angle_deg: float  # side hit, thesis convention
    force: float  # N, magnitude
    duration: float = 0.1  # s
    t_start: float = 0.0  # s, simulation time
    #: m above the backend's usual contact point (an operator's aim varies a few cm);
    #: backends without a torso (the fake LIPM) have no lever arm and ignore it
    height: float = 0.0

    @property
    def impulse(self) -> float:
        """N*s delivered by the force model."""
        return self.force * self.duration

    def force_vector(self) -> np.ndarray:
        return self.force * push_unit_vector(self.angle_deg)


@dataclass(frozen=True)
class State:
    """One of the 14 detector states: stable, fall, or direction x strength."""

    kind: str  # "stable" | "fall" | "push"
    direction: Direction | None = None
    strength: Strength | None = None

    @property
    def name(self) -> str:
        if self.kind != "push":
            return self.kind
        assert self.direction is not None and self.strength is not None
        return f"{self.direction.label}-{self.strength.label}"

    @classmethod
    def all(cls) -> list[State]:
        """The 14 states in a fixed order (tables and policies index by it)."""
        out = [cls("stable"), cls("fall")]
        out += [cls("push", d, s) for d in Direction for s in Strength]
        return out

    @classmethod
    def parse(cls, name: str) -> State:
        for s in cls.all():
            if s.name == name:
                return s

        raise UnknownNameError("state", name, [s.name for s in cls.all()])


STABLE = State("stable")
FALL = State("fall")


@dataclass(frozen=True)
class PushEvent:
    """What the detector reports when a tick's state changes away from stable."""

    t: float  # s, time of detection
    state: State
    magnitude: float = 0.0  # m/s^2 (accelerometer detector) or m/s (velocity detector)
    angle_deg: float = 0.0  # detected side, thesis convention


# --------------------------------------------------------------------------- walking


@dataclass(frozen=True)
class WalkParams:
    """The nine single-step parameters of thesis Table 3.4, in SI units.

    Ranges are the robot's (robot.toml ``[ranges]``); ``RobotSpec.check_params``
    validates them.
    """

    step_x: float = 0.0  # m, fore/aft step length
    step_y: float = 0.0  # m, lateral step length, + = left
    step_height: float = 0.03  # m, foot lift
    x_offset: float = 0.0  # m, feet vs torso centre along x
    y_offset: float = 0.06  # m, torso centre to each foot along y
    z_offset: float = 0.40  # m, torso origin to ankle, crouch vs upright
    step_pace: float = 0.3  # s, duration of one step
    hip_pitch: float = 0.0  # rad, torso tilt, + = forward
    ankle_pitch: float = 0.0  # rad, + = forward

    @classmethod
    def names(cls) -> list[str]:
        return list(_WALK_PARAM_NAMES)

    def to_array(self) -> np.ndarray:
        return np.array([getattr(self, n) for n in self.names()], dtype=float)

    @classmethod
    def from_array(cls, a: np.ndarray) -> WalkParams:
        return cls(**{n: float(v) for n, v in zip(cls.names(), a, strict=True)})



#: the nine parameters in Table 3.4's order (dataclasses.fields, read once)
_WALK_PARAM_NAMES = tuple(f.name for f in fields(WalkParams))

@dataclass(frozen=True)
class StepPlan:
    """A strategy's answer to a push: the next step(s), and which foot moves first."""

    steps: tuple[WalkParams, ...]
    first_foot: str = "right"  # "left" | "right"
    note: str = ""  # shown on the push timeline
    #: feedback gait only: the first step's foothold (x, y) m from the stance sole in the
    #: level frame, instead of its step_x / step_y; and its touchdown, s from now
    foothold: tuple[float, float] | None = None
    swing_time: float | None = None
    #: feedback gait, a plan arriving in double support that names the other foot: drop
    #: the step in progress and step now (True), or let that step go on and start after
    #: it (False: the table strategies', whose weight shift to the stance foot has begun
    #: and would be reversed; measured in gait.py)
    interrupt: bool = True
    #: the ankle strategy (feedback gait, servos that sag): the centre of pressure
    #: (x, y) m from the stance ankle in the level frame that the loaded foot pushes
    #: through until the next plan, made by the sag feed-forward's ankle torques
    #: (gait.SagCompensation); None: under the ankle, as the walk has it
    cop: tuple[float, float] | None = None


# --------------------------------------------------------------------------- world


@dataclass(frozen=True)
class Surface:
    """Ground contact properties (surfaces.py loads them from TOML)."""

    name: str
    lateral_friction: float = 1.0
    rolling_friction: float = 0.0
    spinning_friction: float = 0.0
    contact_stiffness: float = 0.0  # N/m; 0 = rigid (engine default)
    contact_damping: float = 0.0  # N*s/m
    restitution: float = 0.0
    description: str = ""
    extra: dict[str, float] = field(default_factory=dict)
