"""The CMP look-up table format (thesis §3.4.2): push state -> per-step parameter changes.

In the core, not in the cmp plugin, because two of its users are core code:
``polaris train`` warm-starts Q-learning from the table's steps, and the cmp plugin
(its strategy, ``polaris tune-cmp``) and the benchmarks read and apply tables too.  The
table files themselves (``hand.toml``, ``table.toml``) stay with the plugin.

A table is TOML: ``[states.<state>]`` with ``step1`` / ``step2`` inline tables of
changes in the units their keys name (``step_x_m``, ``hip_pitch_deg``, ...), relative
to the robot's ``[walk]`` and clipped to its ``[ranges]`` (plugins/cmp/README.md).
Its ``[meta] robot`` names the robot it was made for: applying it to another robot is
refused (:func:`check_table_robot`), as a learned policy of another robot is; ``polaris
tune-cmp --robot NAME`` writes one for that robot.
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path
from typing import Any

from polaris_cli.errors import ConfigError, PolicyError
from polaris_cli.robot import PARAM_UNITS, RobotSpec
from polaris_cli.stepout import FIRST_FOOT_RULES, first_foot
from polaris_cli.types import State, StepPlan, WalkParams

PUSH_STATES = [s.name for s in State.all() if s.kind == "push"]


def _key_scale(key: str) -> tuple[str, float]:
    """robot.toml-style key ('step_x_m') -> (parameter, factor to SI)."""
    for name, unit in PARAM_UNITS.items():
        if key == f"{name}_{unit}":
            return name, (math.pi / 180 if unit == "deg" else 1.0)
    choices = ", ".join(f"{n}_{u}" for n, u in PARAM_UNITS.items())
    raise KeyError(f"'{key}' is not a parameter key (choose one of: {choices})")


def _read(path: Path) -> dict[str, Any]:
    """The table file's TOML; a missing or malformed file is a ConfigError."""
    try:
        return tomllib.loads(Path(path).read_text())
    except FileNotFoundError as exc:
        raise ConfigError(path, None, "file not found", "give a CMP table TOML file") from exc
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ConfigError(path, None, f"malformed TOML ({exc})", "fix the syntax") from exc


def load_table(path: Path) -> dict[str, tuple[dict[str, float], ...]]:
    """state name -> per-step deltas in SI.  A bad file is a ConfigError naming the key."""
    data = _read(path)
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


def table_robot(path: Path) -> str | None:
    """The robot a table was made for (its ``[meta] robot``), None if it names none."""
    data = _read(path)
    meta = data.get("meta")
    name = meta.get("robot") if isinstance(meta, dict) else None
    if name is not None and not (isinstance(name, str) and name):
        raise ConfigError(path, "meta.robot", f"{name!r} is not a robot name",
                          'set robot = "NAME" (the robot.toml [robot] name)')
    return name


def table_first_foot(path: Path) -> str:
    """The table's first-foot rule (``[meta] first_foot``, :data:`FIRST_FOOT_RULES`).

    ``thesis`` (the default, so older tables play as they were tuned): the right foot
    first for back, front and right hits, the left for left hits (§3.4.3), the foot on
    the side the robot is pushed away from for both side hits.  ``lateral``: for side
    hits the foot on the side the robot is pushed toward, which the feedback gait can
    put out at once (stepping with the other one only narrows the stance)."""
    meta = _read(path).get("meta")
    rule = meta.get("first_foot", "thesis") if isinstance(meta, dict) else "thesis"
    if rule not in FIRST_FOOT_RULES:
        raise ConfigError(path, "meta.first_foot", f"{rule!r} is not a first-foot rule",
                          f"use one of {', '.join(FIRST_FOOT_RULES)}")
    return rule


def check_table_robot(path: Path, robot: RobotSpec, made_for: str | None = None) -> None:
    """Refuse (exit 2, one line) a table whose ``[meta] robot`` is another robot's:
    its step changes were written or tuned for that robot's walk, ranges and mass.
    ``made_for``: the table's robot if already read (else read from ``path``)."""
    name = table_robot(path) if made_for is None else made_for
    if name and name != robot.name:
        raise PolicyError(path, "meta.robot", f"a CMP table for robot {name!r}, not "
                          f"{robot.name!r}", f"run `polaris tune-cmp --robot {robot.name}` "
                          "to write one for this robot (or give --policy FILE with a table "
                          "made for it)")


def apply_deltas(robot: RobotSpec, deltas: dict[str, float]) -> WalkParams:
    """The robot's walk with ``deltas`` added, clipped into its Table 3.4 ranges."""
    base = robot.walk
    changed = {n: getattr(base, n) + deltas.get(n, 0.0) for n in WalkParams.names()}
    return robot.clip_params(WalkParams(**changed))


def cmp_plan(robot: RobotSpec, entry: tuple[dict[str, float], ...], state: State,
             note: str = "", rule: str = "thesis") -> StepPlan:
    """A table entry (per-step deltas) as the plan the walking engine takes, first foot
    by ``rule`` (:func:`table_first_foot`); the strategy, the tuner and the benchmarks
    all build it here."""
    return StepPlan(tuple(apply_deltas(robot, d) for d in entry), first_foot(state, rule),
                    note=note or f"cmp {state.name}", interrupt=False)
