"""What every step-out strategy shares: the first-foot rule and sampling inside ranges."""

from __future__ import annotations

import numpy as np

from polaris_cli.robot import RobotSpec
from polaris_cli.types import Direction, State, WalkParams

#: thesis section 3.4.3: right foot first for back, front and right pushes, left for left
THESIS_FIRST_FOOT = {Direction.BACK: "right", Direction.FRONT: "right",
                     Direction.RIGHT: "right", Direction.LEFT: "left"}
#: the first-foot rules :func:`first_foot` knows
FIRST_FOOT_RULES = ("thesis", "lateral")


def first_foot(state: State, rule: str = "thesis") -> str:
    """Which foot takes the first recovery step.

    ``thesis`` is the rule of section 3.4.3.  ``lateral`` steps with the foot on the side
    the robot is pushed toward for side pushes (a hit on the right pushes it left, so the
    left foot steps out), and keeps the thesis's right foot for front and back.
    """
    d = state.direction or Direction.FRONT
    if rule == "thesis":
        return THESIS_FIRST_FOOT[d]
    if rule == "lateral":
        return {Direction.RIGHT: "left", Direction.LEFT: "right"}.get(d, "right")
    raise ValueError(f"unknown first-foot rule {rule!r} ({', '.join(FIRST_FOOT_RULES)})")


def param_bounds(robot: RobotSpec) -> tuple[np.ndarray, np.ndarray]:
    """Table 3.4 ranges of ``robot`` as (low, high) arrays in WalkParams order."""
    lo = np.array([robot.ranges[n][0] for n in WalkParams.names()])
    hi = np.array([robot.ranges[n][1] for n in WalkParams.names()])
    return lo, hi


def sample_params(robot: RobotSpec, rng: np.random.Generator,
                  lo: np.ndarray | None = None, hi: np.ndarray | None = None) -> WalkParams:
    """A uniformly random step inside the robot's ranges (or a narrower box)."""
    rlo, rhi = param_bounds(robot)
    lo = rlo if lo is None else np.maximum(lo, rlo)
    hi = rhi if hi is None else np.minimum(hi, rhi)
    return WalkParams.from_array(rng.uniform(lo, hi))
