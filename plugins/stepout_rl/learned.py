"""The ``rl`` strategy: look the detected push state up in a trained policy file.

The policy (``polaris train --strategy rl``; format in polaris_cli/qlearning.py and
README.md beside this file) holds a two-step plan for each of the 12 push states.
``react`` answers any push event with its state's plan, whenever it arrives (an early
or false detection gets the plan of the state the detector reported, never an
error); stable and fall events get no plan.  A policy trained per surface holds a
table per surface; the declared surface's (``set_surface``) is played, any other
surface gets the general table.  Steps are clipped into the robot's ranges at
``reset``.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any, ClassVar

from polaris_cli.errors import PolicyError
from polaris_cli.qlearning import load_policy
from polaris_cli.robot import RobotSpec
from polaris_cli.strategy import Strategy
from polaris_cli.types import Observation, PushEvent, StepPlan


class LearnedStep(Strategy):
    """A learned look-up table: push state -> two steps and the first foot."""

    name: ClassVar[str] = "rl"
    description: ClassVar[str] = "Q-learning (thesis 3.4.5.2): two learned steps per push state"

    def __init__(self, policy: str | None = None) -> None:
        if policy is None:
            raise PolicyError(f"{self.name} policy", None,
                              "none given and none trained for this robot",
                              f"run `polaris train --strategy {self.name}` or pass --policy FILE")
        self.policy = load_policy(policy, self.name)
        self.plans: dict[str, StepPlan] = dict(self.policy.plans)
        self.robot: RobotSpec | None = None
        self.surface: str | None = None
        self._clipped_for: tuple[int, str | None] | None = None

    def set_surface(self, surface: str) -> None:
        self.surface = surface

    def reset(self, robot: RobotSpec, seed: int = 0) -> None:
        if self.policy.robot and self.policy.robot != robot.name:
            raise PolicyError(self.policy.path, "robot",
                              f"trained for robot {self.policy.robot!r}, not {robot.name!r}",
                              f"run `polaris train --strategy {self.name} --robot {robot.name}`")
        if self._clipped_for != (id(robot), self.surface):
            self.plans = {k: replace(v, steps=tuple(self._in_range(robot, k, i, p)
                                                    for i, p in enumerate(v.steps)))
                          for k, v in self.policy.plans_for(self.surface).items()}
            self._clipped_for = (id(robot), self.surface)
        self.robot = robot

    def _in_range(self, robot: RobotSpec, state: str, i: int, p: Any) -> Any:
        """A plan step as trained, or a PolicyError: a value outside the robot's Table 3.4
        range means a damaged file or another robot's policy, never something to clamp
        silently (rounding drift of 1e-9 is pulled in)."""
        from polaris_cli.errors import ParameterError

        try:
            robot.check_params(p)
        except ParameterError as exc:
            raise PolicyError(self.policy.path, f"plans.{state}.step{i + 1}", str(exc),
                              f"retrain (`polaris train --strategy {self.name}`) or fix the "
                              "value") from None
        return robot.clip_params(p)

    def react(self, event: PushEvent, obs: Observation) -> StepPlan | None:
        if event.state.kind != "push":
            return None
        return self.plans.get(event.state.name)

    def info(self) -> dict[str, Any]:
        return {"policy": self.policy.path,
                "table": self.surface if self.surface in self.policy.by_surface else "general"}
