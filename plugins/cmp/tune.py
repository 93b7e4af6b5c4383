"""``polaris tune-cmp``: the CMP table's hand-tuning, made one reproducible command.

The thesis tuned its table by hand on the robot (§3.4.2): push, watch, change a step
parameter, push again.  This does the same in simulation, as a coordinate search.

Every push state's entry is described by four knobs (values from the robot's ranges):

``step``   step 1's length along the way the push moves the robot (a hit on the front
           moves it back: ``step_x`` < 0; a hit on the right moves it left:
           ``step_y`` > 0), 0 to the range's end in 6 levels;
``pace``   step 1's ``step_pace`` change, from the walk's pace down to the range's
           shortest in 5 levels (a quicker step lands the foot sooner);
``lean``   the posture into the push: ``hip_pitch`` against the travel for front/back
           pushes (0 to the range's end, 4 levels), a wider ``y_offset`` for side
           pushes (the walk's to the range's widest, 3 levels), on both steps;
``step2``  step 2's length as a share of step 1's: 0, 0.5, 1.

Search.  Start from ``hand.toml`` (the hand-written table, snapped to the knob grid)
and score each state's entry on ``pushes`` simulated pushes of that state; an entry
that recovers fewer of them than walking on (every knob 0) is replaced by that.  Then, for
each pass and each knob in the order above, try every other value of that knob for
every state on the *same* pushes (common random numbers, so differences are the
plan's, not the draw's) and keep a value only if it recovers strictly more of them.
Pushes alternate over the surfaces and, with ``random_phase`` (default), land at a
uniformly random phase of the gait cycle, so the table is not tuned to one instant.
The first foot follows ``first_foot`` (default ``lateral``: for side hits the foot the
robot is pushed toward; ``thesis``: §3.4.3's rule), written to the table's ``[meta]``.

Trials run as in ``polaris train``: the plan for the true push state reaches the gait
0.05 s after the push (``run_trial(forced_plan=...)``), so the table is tuned to the
push and not to the detector's calibration.  The tuning score is optimistic (the best
of several candidates on the same few pushes): judge the table with ``polaris eval``
on another seed.  The file written is a function of the flags only (no clock), so
``polaris tune-cmp`` with the flags in its ``[meta]`` reproduces it byte for byte.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from polaris_cli.cmp_table import cmp_plan
from polaris_cli.robot import PARAM_UNITS, RobotSpec
from polaris_cli.stepout import FIRST_FOOT_RULES
from polaris_cli.types import Direction, State

#: the hand-written table the search starts from (``--start`` default)
HAND_TABLE = Path(__file__).with_name("hand.toml")
KNOBS = ("step", "pace", "lean", "step2")
STEP2_SHARES = (0.0, 0.5, 1.0)

#: the way a hit on each side moves the robot: (parameter, sign)
TRAVEL = {Direction.FRONT: ("step_x", -1.0), Direction.BACK: ("step_x", 1.0),
          Direction.RIGHT: ("step_y", 1.0), Direction.LEFT: ("step_y", -1.0)}


def knob_values(robot: RobotSpec, state: State) -> dict[str, tuple[float, ...]]:
    """The values each knob may take for ``state`` on ``robot`` (deltas in SI)."""
    assert state.direction is not None
    param, sign = TRAVEL[state.direction]
    lo, hi = robot.ranges[param]
    reach = max(0.0, hi if sign > 0 else -lo)
    w = robot.walk
    p_lo = robot.ranges["step_pace"][0]
    vals: dict[str, tuple[float, ...]] = {
        "step": tuple(float(v) for v in np.linspace(0.0, reach, 6)),
        "pace": tuple(float(v) for v in np.linspace(0.0, min(0.0, p_lo - w.step_pace), 5)),
        "step2": STEP2_SHARES,
    }
    if param == "step_x":
        h_lo, h_hi = robot.ranges["hip_pitch"]
        # lean against the travel: a push backwards (sign -1) is met leaning forward (+)
        end = (h_hi - w.hip_pitch) if sign < 0 else (h_lo - w.hip_pitch)
        vals["lean"] = tuple(float(v) for v in np.linspace(0.0, end, 4))
    else:
        vals["lean"] = tuple(float(v) for v in np.linspace(
            0.0, max(0.0, robot.ranges["y_offset"][1] - w.y_offset), 3))
    return vals


def knobs_to_entry(robot: RobotSpec, state: State, k: dict[str, float]
                   ) -> tuple[dict[str, float], dict[str, float]]:
    """Knob values -> (step 1 deltas, step 2 deltas), SI, zero changes left out."""
    assert state.direction is not None
    param, sign = TRAVEL[state.direction]
    lean_param = "hip_pitch" if param == "step_x" else "y_offset"
    s1 = {param: sign * k["step"], "step_pace": k["pace"], lean_param: k["lean"]}
    s2 = {param: sign * k["step"] * k["step2"], lean_param: k["lean"]}
    return ({n: v for n, v in s1.items() if abs(v) > 1e-12},
            {n: v for n, v in s2.items() if abs(v) > 1e-12})


def entry_to_knobs(robot: RobotSpec, state: State,
                   entry: tuple[dict[str, float], ...]) -> dict[str, float]:
    """A table entry snapped to the nearest knob values (the search's start)."""
    assert state.direction is not None
    param, sign = TRAVEL[state.direction]
    lean_param = "hip_pitch" if param == "step_x" else "y_offset"
    s1 = entry[0] if entry else {}
    s2 = entry[1] if len(entry) > 1 else {}
    step = sign * s1.get(param, 0.0)
    raw = {"step": step, "pace": s1.get("step_pace", 0.0), "lean": s1.get(lean_param, 0.0),
           "step2": (sign * s2.get(param, 0.0) / step) if abs(step) > 1e-12 else 0.0}
    vals = knob_values(robot, state)
    return {k: min(vals[k], key=lambda v, r=raw[k]: abs(v - r)) for k in KNOBS}


@dataclass
class TuneConfig:
    """Everything that decides the table (``workers`` does not)."""

    robot: str = "polaris"
    backend: str = "pybullet"
    surfaces: tuple[str, ...] = ("concrete", "turf")
    pushes: int = 6  # per candidate and state
    passes: int = 2
    seed: int = 0
    random_phase: bool = True
    start: str = "hand.toml"  # the starting table (a path; "hand.toml" is the shipped one)
    #: which foot steps first (polaris_cli.cmp_table.table_first_foot), written to [meta]
    first_foot: str = "lateral"

    def check(self) -> TuneConfig:
        from polaris_cli.errors import ParameterError

        if self.pushes < 1:
            raise ParameterError(f"--pushes {self.pushes} must be >= 1")
        if self.passes < 1:
            raise ParameterError(f"--passes {self.passes} must be >= 1")
        if not self.surfaces:
            raise ParameterError("--surface is empty: give e.g. concrete,turf")
        if self.first_foot not in FIRST_FOOT_RULES:
            raise ParameterError(f"--first-foot {self.first_foot}: use one of "
                                 f"{', '.join(FIRST_FOOT_RULES)}")
        return self

    def total_pushes(self, robot: RobotSpec) -> int:
        states = push_states()
        per_pass = sum(len(knob_values(robot, s)[k]) - 1 for s in states for k in KNOBS)
        # the start, walking on (every knob 0), then the passes
        return self.pushes * (2 * len(states) + self.passes * per_pass)


@dataclass
class TuneResult:
    knobs: dict[str, dict[str, float]]
    score: dict[str, int]  # state -> pushes recovered by the chosen entry
    start_score: dict[str, int]
    walk_on_score: dict[str, int]  # the entry that changes nothing (every knob 0)
    pushes: int  # simulated in all
    history: list[dict[str, Any]] = field(default_factory=list)


def push_states() -> list[State]:
    return [s for s in State.all() if s.kind == "push"]


def _push_specs(cfg: TuneConfig, index: int, state: State) -> list[Any]:
    """The ``cfg.pushes`` pushes every candidate of ``state`` is scored on."""
    from polaris_cli.experiment import TrialSpec
    from polaris_cli.push import robot_pendulum

    assert state.direction is not None and state.strength is not None
    # the strength's release distance on this robot's pendulum (robot.toml [push]; the
    # thesis's 30 / 40 / 50 cm on Polaris)
    distance = robot_pendulum(cfg.robot).distance(state.strength)
    rng = np.random.default_rng(np.random.SeedSequence([cfg.seed, 7919, index]))
    specs = []
    for k in range(cfg.pushes):
        seed = int(rng.integers(2**31 - 1))
        phase = float(rng.uniform(0.0, 1.0))
        specs.append(TrialSpec(strategy="random", surface=cfg.surfaces[k % len(cfg.surfaces)],
                               robot=cfg.robot, backend=cfg.backend,
                               direction=state.direction.label,
                               distance_m=distance, seed=seed,
                               push_phase=phase if cfg.random_phase else None))
    return specs


def tune(cfg: TuneConfig, executor: Any, start: dict[str, tuple[dict[str, float], ...]],
         on_progress: Callable[[int], None] | None = None) -> TuneResult:
    """Coordinate search of the four knobs per state (module docstring)."""
    from polaris_cli.robot import load_robot
    from polaris_cli.training import train_trial
    from polaris_cli.trial import WINDOW

    robot = load_robot(cfg.robot)
    states = push_states()
    specs = {s.name: _push_specs(cfg, i, s) for i, s in enumerate(states)}
    done = 0

    def score(cands: Sequence[tuple[State, dict[str, float]]]) -> list[int]:
        nonlocal done
        items, owner = [], []
        for c, (state, k) in enumerate(cands):
            plan = cmp_plan(robot, knobs_to_entry(robot, state, k), state, rule=cfg.first_foot)
            steps = [p.to_array().tolist() for p in plan.steps]
            for sp in specs[state.name]:
                items.append((sp, steps, plan.first_foot, WINDOW, 0.05))
                owner.append(c)
        wins = [0] * len(cands)
        for i, ok in executor.imap(train_trial, items):
            wins[owner[i]] += int(ok)
            done += 1
            if on_progress is not None:
                on_progress(done)
        return wins

    knobs = {s.name: entry_to_knobs(robot, s, start.get(s.name, ())) for s in states}
    best = dict(zip([s.name for s in states],
                    score([(s, knobs[s.name]) for s in states]), strict=True))
    start_score = dict(best)
    # the floor: an entry that changes nothing walks on (the first foot aside); a start
    # that recovers fewer tuning pushes than that is replaced by it, so the search never
    # settles on a reaction that does worse than none on the pushes it saw
    zero = {k: 0.0 for k in KNOBS}
    walk_on = dict(zip([s.name for s in states],
                       score([(s, zero) for s in states]), strict=True))
    for s in states:
        if walk_on[s.name] > best[s.name]:
            best[s.name], knobs[s.name] = walk_on[s.name], dict(zero)
    history: list[dict[str, Any]] = []
    for p in range(cfg.passes):
        for knob in KNOBS:
            cands: list[tuple[State, dict[str, float]]] = []
            for s in states:
                for v in knob_values(robot, s)[knob]:
                    if not math.isclose(v, knobs[s.name][knob], abs_tol=1e-12):
                        cands.append((s, {**knobs[s.name], knob: v}))
            wins = score(cands)
            for (s, k), w in zip(cands, wins, strict=True):
                if w > best[s.name]:  # strictly better: ties keep what we have
                    best[s.name], knobs[s.name] = w, k
            history.append({"pass": p + 1, "knob": knob,
                            "score": sum(best.values()), "of": len(states) * cfg.pushes})
    return TuneResult(knobs, best, start_score, walk_on, done, history)


def _fmt(v: float) -> str:
    return f"{round(v, 6):g}"


def _key(name: str) -> str:
    return f"{name}_{PARAM_UNITS[name]}"


def _entry_toml(deltas: dict[str, float]) -> str:
    parts = []
    for name in PARAM_UNITS:  # the WalkParams order, whatever the dict's
        if name in deltas:
            v = math.degrees(deltas[name]) if PARAM_UNITS[name] == "deg" else deltas[name]
            parts.append(f"{_key(name)} = {_fmt(v)}")
    return "{ " + ", ".join(parts) + " }"


def table_toml(cfg: TuneConfig, result: TuneResult, version: str) -> str:
    """The tuned table as TOML that :func:`polaris_cli.cmp_table.load_table` reads back."""
    from polaris_cli.robot import load_robot

    robot = load_robot(cfg.robot)
    n = cfg.pushes
    flags = (f"--robot {cfg.robot} --backend {cfg.backend} --surface {','.join(cfg.surfaces)} "
             f"--pushes {n} --passes {cfg.passes} --seed {cfg.seed}"
             f"{'' if cfg.random_phase else ' --fixed-phase'}"
             f"{'' if cfg.start == 'hand.toml' else f' --start {cfg.start}'}"
             f"{'' if cfg.first_foot == 'lateral' else f' --first-foot {cfg.first_foot}'}")
    total = sum(result.score.values())
    start_total = sum(result.start_score.values())
    lines = [
        "# CMP look-up table (thesis section 3.4.2): detected state -> changes to the nine",
        "# walking parameters for the two recovery steps, relative to the robot's [walk]",
        "# values. Units are in the key names; missing keys mean \"no change\"; results are",
        "# clipped to the robot's Table 3.4 ranges.",
        "#",
        f"# Written by `polaris tune-cmp {flags}`:",
        "# a coordinate search from hand.toml in simulation (plugins/cmp/README.md).",
        f"# Tuning pushes recovered: {total}/{n * len(result.score)} (the start table: "
        f"{start_total}); optimistic, judge it with `polaris eval`.",
        "",
        "[meta]",
        'source = "polaris tune-cmp"',
        f'command = "polaris tune-cmp {flags}"',
        f'version = "{version}"',
        f'robot = "{robot.name}"',  # the name the strategy checks, whatever --robot was
        f'first_foot = "{cfg.first_foot}"',
        f'backend = "{cfg.backend}"',
        f"surfaces = [{', '.join(repr(s).replace(chr(39), chr(34)) for s in cfg.surfaces)}]",
        f"seed = {cfg.seed}",
        f"pushes_per_candidate = {n}",
        f"passes = {cfg.passes}",
        f"random_phase = {'true' if cfg.random_phase else 'false'}",
        f"pushes_simulated = {result.pushes}",
    ]
    for s in push_states():
        s1, s2 = knobs_to_entry(robot, s, result.knobs[s.name])
        lines += ["", f"# recovered {result.score[s.name]}/{n} tuning pushes "
                      f"(start {result.start_score[s.name]}/{n}, walking on "
                      f"{result.walk_on_score[s.name]}/{n})",
                  f"[states.{s.name}]", f"step1 = {_entry_toml(s1)}"]
        if s2:
            lines.append(f"step2 = {_entry_toml(s2)}")
    return "\n".join(lines) + "\n"
