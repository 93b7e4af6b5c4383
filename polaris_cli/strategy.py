"""The Strategy interface that recovery plugins implement."""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence
from typing import TYPE_CHECKING, ClassVar

from polaris_cli.types import ImuSample, Observation, PushEvent, StepPlan

if TYPE_CHECKING:
    from polaris_cli.robot import RobotSpec


class Strategy(ABC):
    """Turns a detected push into the next step(s).  Sees no simulator truth."""

    name: ClassVar[str]
    description: ClassVar[str] = ""
    #: False for base case 1: the control loop then never runs the detector for it
    uses_imu: ClassVar[bool] = True
    #: which detector event :meth:`react` gets: "classified", after the detector's
    #: window has named the push's side and strength (the thesis's strategies play a
    #: plan per class); "onset", the sample the push's feature crosses its onset
    #: (strategies that read the state estimate, not the class: 40 ms sooner with the
    #: shipped calibration, its class a guess).  ``--trigger`` overrides it per run.
    trigger: ClassVar[str] = "classified"

    def reset(self, robot: RobotSpec, seed: int = 0) -> None:  # noqa: B027 - optional hook
        """Called before each trial with the robot and a seed for any randomness."""

    def set_surface(self, surface: str) -> None:  # noqa: B027 - optional hook
        """The ground the operator declared (``--surface``), told before ``reset``, for
        strategies that keep plans per surface.  A declaration, as for the IMU
        calibration, not simulator truth: a real robot's operator names it the same way."""

    def observe(self, obs: Observation, samples: Sequence[ImuSample]) -> None:  # noqa: B027
        """Called every control tick with the observation (no truth) and the tick's IMU
        samples, for strategies that keep their own estimates (e.g. CoM velocity)."""

    @abstractmethod
    def react(self, event: PushEvent, obs: Observation) -> StepPlan | None:
        """The step plan for ``event``, or None to keep walking unchanged."""

    def replan(self, obs: Observation) -> StepPlan | None:
        """Called every control tick after the first push event (``obs.estimate`` holds
        the state estimate): a new plan re-targets the step in progress on the feedback
        gait, None keeps the current one.  The default never re-plans (the thesis's
        strategies act once)."""
        return None
