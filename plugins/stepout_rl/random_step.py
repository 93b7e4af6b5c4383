"""Base case 2 (thesis section 4.1): the IMU on, a uniformly random step within ranges.

It lives beside the RL plugin because it *is* the RL exploration policy: the same
sampler draws the 500 random explorations per model.
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from polaris_cli.robot import RobotSpec
from polaris_cli.stepout import first_foot, sample_params
from polaris_cli.strategy import Strategy
from polaris_cli.types import Observation, PushEvent, StepPlan


class RandomStep(Strategy):
    """On every detected push: two random steps inside Table 3.4, thesis first foot."""

    name: ClassVar[str] = "random"
    description: ClassVar[str] = "base case 2: IMU on, uniformly random steps within ranges"

    def __init__(self) -> None:
        self.robot: RobotSpec | None = None
        self.rng = np.random.default_rng(0)

    def reset(self, robot: RobotSpec, seed: int = 0) -> None:
        self.robot = robot
        self.rng = np.random.default_rng(seed)

    def react(self, event: PushEvent, obs: Observation) -> StepPlan | None:
        if self.robot is None or event.state.kind != "push":
            return None
        steps = (sample_params(self.robot, self.rng), sample_params(self.robot, self.rng))
        return StepPlan(steps, first_foot(event.state), note="random step")
