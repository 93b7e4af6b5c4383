"""CMP: the hand-tuned hip/ankle look-up table of thesis section 3.4.2, as a plugin.

The table maps each of the 12 push states to changes of the nine walking parameters
for two steps.  It is data: ``hand.toml`` beside this file is the hand-written start,
``table.toml`` what ``polaris tune-cmp`` made from it in simulation (its ``[meta]``
holds the command), and a team can ship its own (``--policy FILE``, or the table
``polaris tune-cmp`` last wrote to the robot's policy folder).  See README.md here.
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path
from typing import Any, ClassVar

from polaris_cli.errors import ConfigError
from polaris_cli.plugins import Registry, hookimpl
from polaris_cli.robot import PARAM_UNITS, RobotSpec
from polaris_cli.stepout import first_foot
from polaris_cli.strategy import Strategy
from polaris_cli.types import Observation, PushEvent, State, StepPlan, WalkParams

TABLE = Path(__file__).with_name("table.toml")
HAND_TABLE = Path(__file__).with_name("hand.toml")
PUSH_STATES = [s.name for s in State.all() if s.kind == "push"]


def _key_scale(key: str) -> tuple[str, float]:
    """robot.toml-style key ('step_x_m') -> (parameter, factor to SI)."""
    for name, unit in PARAM_UNITS.items():
        if key == f"{name}_{unit}":
            return name, (math.pi / 180 if unit == "deg" else 1.0)
    choices = ", ".join(f"{n}_{u}" for n, u in PARAM_UNITS.items())
    raise KeyError(f"'{key}' is not a parameter key (choose one of: {choices})")


def load_table(path: Path = TABLE) -> dict[str, tuple[dict[str, float], ...]]:
    """state name -> per-step deltas in SI.  A bad file is a ConfigError naming the key."""
    try:
        data = tomllib.loads(Path(path).read_text())
    except FileNotFoundError as exc:
        raise ConfigError(path, None, "file not found", "give a CMP table TOML file") from exc
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ConfigError(path, None, f"malformed TOML ({exc})", "fix the syntax") from exc
    states = data.get("states")
    if not isinstance(states, dict):
        raise ConfigError(path, "states", "missing table", "add [states.<state>] tables")
    out: dict[str, tuple[dict[str, float], ...]] = {}
    for state, entry in states.items():
        if state not in PUSH_STATES:
            raise ConfigError(path, f"states.{state}", "not a push state",
                              f"use one of {', '.join(PUSH_STATES)}")
        steps = []
        for step_key in ("step1", "step2"):
            deltas: dict[str, float] = {}
            for key, value in (entry.get(step_key) or {}).items():
                try:
                    name, scale = _key_scale(key)
                except KeyError as exc:
                    raise ConfigError(path, f"states.{state}.{step_key}.{key}", str(exc.args[0]),
                                      "fix the key") from exc
                if isinstance(value, bool) or not isinstance(value, int | float):
                    raise ConfigError(path, f"states.{state}.{step_key}.{key}",
                                      f"{value!r} is not a number", "give a number")
                deltas[name] = float(value) * scale
            steps.append(deltas)
        out[state] = tuple(steps)
    return out


def apply_deltas(robot: RobotSpec, deltas: dict[str, float]) -> WalkParams:
    """The robot's walk with ``deltas`` added, clipped into its Table 3.4 ranges."""
    base = robot.walk
    changed = {n: getattr(base, n) + deltas.get(n, 0.0) for n in WalkParams.names()}
    return robot.clip_params(WalkParams(**changed))


def cmp_plan(robot: RobotSpec, entry: tuple[dict[str, float], ...], state: State,
             note: str = "") -> StepPlan:
    """A table entry (per-step deltas) as the plan the walking engine takes, first foot
    by the thesis's rule; the strategy, the tuner and the benchmarks all build it here."""
    return StepPlan(tuple(apply_deltas(robot, d) for d in entry), first_foot(state),
                    note=note or f"cmp {state.name}")


class CmpStrategy(Strategy):
    """Look the detected state up; step with the thesis's first foot."""

    name: ClassVar[str] = "cmp"
    description: ClassVar[str] = "hand-tuned look-up table: state -> nine parameter changes"

    def __init__(self, table: Path | str | None = None) -> None:
        self.table_path = Path(table) if table else TABLE
        self.table = load_table(self.table_path)
        self.robot: RobotSpec | None = None

    def reset(self, robot: RobotSpec, seed: int = 0) -> None:
        self.robot = robot

    def react(self, event: PushEvent, obs: Observation) -> StepPlan | None:
        entry = self.table.get(event.state.name)
        if self.robot is None or entry is None:
            return None
        return cmp_plan(self.robot, entry, event.state)

    def info(self) -> dict[str, Any]:
        return {"table": str(self.table_path)}


@hookimpl
def polaris_register(registry: Registry) -> None:
    registry.add_strategy(CmpStrategy)
