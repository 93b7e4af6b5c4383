"""Base case 1 (thesis section 3.4.1): open loop, no sensing, the walk goes on unchanged."""

from __future__ import annotations

from typing import ClassVar

from polaris_cli.plugins import Registry, hookimpl
from polaris_cli.strategy import Strategy
from polaris_cli.types import Observation, PushEvent, StepPlan


class OpenLoop(Strategy):
    """Never reacts; the control loop does not even run the detector for it."""

    name: ClassVar[str] = "open_loop"
    description: ClassVar[str] = "base case 1: no sensing, the walk goes on unchanged"
    uses_imu: ClassVar[bool] = False

    def react(self, event: PushEvent, obs: Observation) -> StepPlan | None:
        return None


@hookimpl
def polaris_register(registry: Registry) -> None:
    registry.add_strategy(OpenLoop)
