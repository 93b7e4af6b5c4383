"""The Backend interface: four calls and a close, as upkie's spines.

One control loop serves simulation and hardware (DESIGN.md).  Strategies never touch a
backend, and backends never know which strategy runs.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import TYPE_CHECKING, ClassVar, Protocol, runtime_checkable

from polaris_cli.types import JointTargets, Observation, Push, Surface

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


@runtime_checkable
class Pushable(Protocol):
    """Backends that can push the robot (simulators)."""

    def apply_push(self, push: Push) -> None: ...
