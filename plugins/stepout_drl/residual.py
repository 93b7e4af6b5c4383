"""The residual DRL strategy: ``dcm_step`` with per-push knobs chosen by a success model.

At the first push event it reads the push (polaris_cli/push_learner.py ``features``:
the detector's direction and size, the estimated DCM and CoM velocity, attitude, which
foot stands and the step's phase), asks the model which (overstep, swing) recovers
best on the declared surface, sets those knobs and plans as ``dcm_step`` does every
tick until captured.  With no model and no forced action it is ``dcm_step``.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any, ClassVar

import numpy as np

from polaris_cli.push_learner import ACTION_KNOBS, ACTIONS, DEFAULT, ResidualModel, features
from polaris_cli.robot import RobotSpec
from polaris_cli.types import Observation, PushEvent, StepPlan
from polaris_plugins.dcm_step import DcmStep


class ResidualDcm(DcmStep):
    """DCM stepping whose overstep / swing a learned model picks for each push."""

    name: ClassVar[str] = "drl"
    description: ClassVar[str] = "dcm_step with learned per-push corrections"
    #: its features read the event's side and size (polaris_cli/push_learner.py), as the
    #: policies were trained: the classified event, not dcm_step's onset
    trigger: ClassVar[str] = "classified"

    def __init__(self, model: ResidualModel | None = None,
                 forced_action: int | None = None) -> None:
        super().__init__()
        if model is not None and forced_action is None:
            for knob, v in model.base_knobs.items():  # the base as the model was trained on
                setattr(self, knob, v)
        #: the base's own knob values: an action scales them
        self.base = {k: float(getattr(self, k)) for k in ACTION_KNOBS}
        self.model = model
        self.forced_action = forced_action
        # the action table its indices refer to: the model's, or ours for a forced action
        self.actions = model.actions if model is not None and forced_action is None \
            else ACTIONS
        self.surface: str | None = None
        self.seen: np.ndarray | None = None  # the features at detection
        self.action = DEFAULT
        self._tag = ""  # the correction's words on every plan's note (set at detection)

    def set_surface(self, surface: str) -> None:
        self.surface = surface

    def reset(self, robot: RobotSpec, seed: int = 0) -> None:
        if self.model is not None and self.model.robot and self.model.robot != robot.name:
            from polaris_cli.errors import PolicyError

            raise PolicyError(self.model.path, "robot",
                              f"trained for robot {self.model.robot!r}, not {robot.name!r}",
                              f"run `polaris train --strategy drl --robot {robot.name}`")
        super().reset(robot, seed)
        self._set(ACTIONS[DEFAULT])
        self.seen, self.action, self._tag = None, DEFAULT, ""

    def react(self, event: PushEvent, obs: Observation) -> StepPlan | None:
        if self.seen is None and obs.estimate is not None and self.robot is not None:
            self.seen = features(event, obs.estimate, self.robot.walk.step_pace)
            if self.forced_action is not None:
                self.action = self.forced_action
            elif self.model is not None:
                self.action = self.model.choose(self.seen, self.surface)
            self._set(self.actions[self.action])
            if self.action != DEFAULT:
                knobs = ", ".join(f"{k} {getattr(self, k):g}" for k in ACTION_KNOBS)
                self._tag = f" [drl: {knobs}]"
        return super().react(event, obs)

    def _plan(self, obs: Observation) -> StepPlan | None:
        """dcm_step's plan; the note names the learned correction (it reaches the
        trial's timeline and records)."""
        plan = super()._plan(obs)
        return plan if plan is None or not self._tag else replace(plan,
                                                                  note=plan.note + self._tag)

    def _set(self, values: tuple[float, ...]) -> None:
        for knob, v in zip(ACTION_KNOBS, values, strict=True):
            setattr(self, knob, self.base[knob] * v)

    def info(self) -> dict[str, Any]:
        return {"policy": None if self.model is None else self.model.path,
                "action": list(self.actions[self.action])}
