"""The Backend interface: four calls and a close, as upkie's spines.

One control loop serves simulation and hardware (DESIGN.md).  Strategies never touch a
backend, and backends never know which strategy runs.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import TYPE_CHECKING, ClassVar, Protocol, runtime_checkable

import numpy as np

from polaris_cli.types import ImuSample, JointTargets, Observation, Push, Surface

if TYPE_CHECKING:
    from polaris_cli.robot import RobotSpec


class Backend(ABC):
    """A robot to control: simulated (pybullet, fake) or real (serial)."""

    name: ClassVar[str]
    #: short words shown by ``polaris plugins`` and stored with every result
    description: ClassVar[str] = ""
    #: seconds between two ``step()`` calls (the control period)
    dt: float = 0.01

    @abstractmethod
    def reset(self, robot: RobotSpec, surface: Surface, seed: int) -> Observation:
        """Put the robot in its home pose on ``surface`` and return the first reading."""

    @abstractmethod
    def read(self) -> Observation:
        """The latest observation (sim truth only where the backend has it)."""

    @abstractmethod
    def write(self, targets: JointTargets) -> None:
        """Send goal positions; they are clamped to the robot's limits first."""

    @abstractmethod
    def step(self) -> None:
        """Simulation: advance ``dt``.  Hardware: wait for the next tick."""

    def close(self) -> None:  # noqa: B027 - optional for backends with nothing to free
        """Release resources.  Hardware backends always switch torque off here."""

    def __enter__(self) -> Backend:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# ------------------------------------------------------------------ optional features
# What some backends can do beyond the four calls.  Callers check a feature once (an
# ``isinstance`` on these runtime-checkable protocols, or ``issubclass`` on the class
# for the method-only ones) instead of probing attributes one by one.


@runtime_checkable
class Pushable(Protocol):
    """Simulators: push the robot with a force pulse (push trials need it)."""

    def apply_push(self, push: Push) -> None: ...


@runtime_checkable
class PendulumPushable(Protocol):
    """Simulators with a pendulum body (``--push-model pendulum``); after the hit, their
    ``pendulum_impulse`` attribute is what it delivered (N·s; None before)."""

    def apply_pendulum(self, push: Push, distance: float, mass: float | None = None,
                       rope: float | None = None) -> None: ...


@runtime_checkable
class ImuBursts(Protocol):
    """Backends whose IMU runs faster than the control tick: every sample since the
    last tick (the detector and the estimator read them all)."""

    def imu_burst(self) -> tuple[ImuSample, ...]: ...


@runtime_checkable
class LosesTime(Protocol):
    """Real-time backends whose schedule can give up ticks (a host stall): the seconds
    given up since the last call, which the control loop hands on to the gait."""

    def take_lag(self) -> float: ...


@runtime_checkable
class SoleTracking(Protocol):
    """Simulators that know where the soles are (judges measure slip with it)."""

    def sole_positions(self) -> np.ndarray: ...


@runtime_checkable
class HoldsStill(Protocol):
    """Simulators that can hold the robot's body still at an orientation, so the
    stationary IMU calibration (stationary.py) reads their IMU there; their
    ``imu_bias`` (after reset) is the simulated unit's true bias, to check the fit
    against."""

    def hold_still(self, roll: float, pitch: float, n: int) -> list[ImuSample]: ...


def model_label(backend: object, default: str) -> str:
    """The physics model a backend's results come from (``model_label``), else ``default``
    (a real robot's results come from the robot)."""
    label = getattr(backend, "model_label", None)
    return label if isinstance(label, str) else default


def sag_gain(backend: object) -> float | bool | None:
    """What the gait's sag feed-forward should assume for ``backend``'s servos: its
    ``p_gain`` option where one overrides every joint's, True (each joint's own gain,
    robot.toml ``[servo_gains]``) where none does, None where its servos do not sag
    (``servo_sag = False``: the fake backend)."""
    if not getattr(backend, "servo_sag", True):
        return None
    p = getattr(backend, "p_gain", None)
    return True if p is None else float(p)
