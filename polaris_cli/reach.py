"""What the leg and servos deliver: the longest step per direction and the shortest step
time, measured in simulation (``polaris robot reach``), written as robot.toml ``[reach]``.

Table 3.4's ranges stay the thesis presets' learning ranges; ``[reach]`` is what the
walking engine accepts beyond them and what dcm_step plans inside.  One measurement is
one commanded step from walking in place (pybullet, feedback gait, no push): at a gait
phase, the robot is told to put one foot ``length`` m along a direction (forward,
backward, left, right; sideways with the foot on that side) in one step of ``pace`` s
and then to bring the other foot alongside (a foothold from the other sole in the level
frame and a touchdown time, as dcm_step commands them).  A step *lands* when the swing
sole touches down within ``tol`` (default 2 cm) of the commanded offset from the stance
sole (sim truth, heading frame).  Whether the robot then stands is recorded, not
required: a long step from walking in place, with no push to carry the body after it,
tips a robot that the same step saves after a push (dcm_step's case).  The reach in a
direction is the longest length that lands at every phase tried, with every shorter
length landing too; the shortest pace is the shortest step time at which a
``ref_length`` step forward lands; ``swing_speed_m_s`` = ``ref_length`` over that step's
time in the air.  During the measurement the engine's own reach limits are lifted (a
robot cannot be measured through the limits being measured).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from polaris_cli.errors import ParameterError
from polaris_cli.executor import make_executor
from polaris_cli.experiment import TrialSpec
from polaris_cli.robot import load_robot
from polaris_cli.trial import build_rig
from polaris_cli.types import StepPlan

#: direction -> unit step in the robot frame, and the foot that steps (None: the free one)
DIRECTIONS: dict[str, tuple[tuple[float, float], str | None]] = {
    "forward": ((1.0, 0.0), None), "backward": ((-1.0, 0.0), None),
    "left": ((0.0, 1.0), "left"), "right": ((0.0, -1.0), "right")}
LENGTHS = tuple(round(0.05 + 0.025 * i, 3) for i in range(11))  # 5 .. 30 cm
PACES = (0.5, 0.4, 0.325, 0.275, 0.225, 0.175, 0.15, 0.125)
PHASES = (0.0, 0.25, 0.5, 0.75)
#: limits lifted while measuring (the engine must not clip what is being measured)
WIDE = {"step_x": (-0.5, 0.5), "step_y": (-0.5, 0.5), "step_pace": (0.05, 1.0)}
SETTLE_S = 2.5


@dataclass(frozen=True)
class StepJob:
    """One commanded step; picklable for the executor."""

    robot: str
    direction: str
    length: float  # m
    pace: float  # s
    phase: float
    surface: str = "concrete"
    seed: int = 0
    tol: float = 0.02


def _yaw(quat: np.ndarray) -> float:
    x, y, z, w = (float(v) for v in quat)
    return math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


def landing_offset(soles: np.ndarray, swing: str, base_quat: np.ndarray) -> np.ndarray:
    """Swing sole relative to the stance sole, (x, y) m in the torso's heading frame."""
    i, j = (0, 1) if swing == "left" else (1, 0)
    yaw = _yaw(base_quat)
    c, s = math.cos(yaw), math.sin(yaw)
    d = soles[i, :2] - soles[j, :2]
    return np.array([c * d[0] + s * d[1], -s * d[0] + c * d[1]])


def run_step(job: StepJob) -> dict[str, Any]:
    """Command the step, watch where it lands (sim truth), judge it."""
    robot = load_robot(job.robot)
    wide = replace(robot, reach={**robot.reach, **WIDE}, swing_speed=50.0)
    (dx, dy), side_foot = DIRECTIONS[job.direction]
    walk = robot.walk
    spec = TrialSpec("open_loop", surface=job.surface, impulse_ns=0.0, seed=job.seed,
                     push_phase=job.phase, options=(("gait", "feedback"),))
    told: dict[str, Any] = {}

    def hook(obs: Any, _burst: Any) -> StepPlan | None:
        if told or obs.t < rig_t[0]:
            return None
        est = obs.estimate
        # the gait gives a plan's first step to the foot of the step in progress: command
        # a sideways step when that is the foot on its side (at most one step later)
        if side_foot is not None and est.swing not in (None, side_foot):
            return None
        foot = side_foot or est.swing or ("left" if est.stance == "right" else "right")
        told["foot"] = foot
        # the foothold from the other sole (level frame): the walk's stance width, moved
        # by the step; its touchdown one step time from now (as dcm_step commands)
        width = 2 * walk.y_offset * (1.0 if foot == "left" else -1.0)
        hold = (dx * job.length, width + dy * job.length)
        told["hold"] = np.array(hold)
        step = replace(walk, step_pace=job.pace)
        return StepPlan((step, walk), foot, note=f"reach {job.direction} {job.length:.3f} m",
                        foothold=hold, swing_time=job.pace)

    rig_t = [math.inf]
    rig = build_rig(spec, wide, [hook])
    rig_t[0] = rig.t_push
    gait, be = rig.gait, rig.backend
    out: dict[str, Any] = {"direction": job.direction, "length_m": job.length,
                           "pace_s": job.pace, "phase": job.phase, "error_m": None,
                           "fell": False, "double_support": gait.double_support}
    plan_step = measure_at = commanded = swing = None
    try:
        for _ in range(round((rig.t_push + SETTLE_S) / be.dt)):
            obs = rig.loop.tick()
            # the commanded step: the first one the gait sends to the asked foothold (a plan
            # that meets a foot in the air may give that swing to it first)
            st = gait.step
            if (plan_step is None and st is not None and st.held and "hold" in told
                    and float(np.hypot(*(st.land - st.stance)[:2] - told["hold"])) < 1e-3):
                plan_step = st
            if plan_step is not None and gait.step is plan_step:
                commanded = (plan_step.land - plan_step.stance).copy()
                measure_at, swing = plan_step.t0 + plan_step.dur, plan_step.swing
            if measure_at is not None and out["error_m"] is None and obs.t >= measure_at:
                down = obs.truth.foot_contacts[0 if swing == "left" else 1]
                if down or obs.t >= measure_at + 0.05:
                    got = landing_offset(be.sole_positions(), swing, obs.truth.base_quat)
                    out["error_m"] = float(np.hypot(*(got - commanded)))
                    out["achieved_m"] = got.round(4).tolist()
                    out["commanded_m"] = np.asarray(commanded)[:2].round(4).tolist()
            if rig.judge.fell:
                out["fell"] = True
                break
    finally:
        rig.close()
    out["landed"] = out["error_m"] is not None and out["error_m"] <= job.tol
    return out


def _longest(results: dict[float, bool]) -> float:
    """The longest length that lands with every shorter one landing too (0: none)."""
    best = 0.0
    for length in sorted(results):
        if not results[length]:
            break
        best = length
    return best


def measure(robot: str = "polaris", surface: str = "concrete",
            lengths: Sequence[float] = LENGTHS, paces: Sequence[float] = PACES,
            phases: Sequence[float] = PHASES, pace: float | None = None,
            ref_length: float = 0.10, tol: float = 0.02, workers: int = 1,
            on_result: Callable[[dict[str, Any]], None] | None = None) -> dict[str, Any]:
    """Every step of the grid; the reach they give and the TOML table to write."""

    spec = load_robot(robot)
    if not lengths or any(not 0 < x < 1 for x in lengths):
        raise ParameterError(f"--lengths {list(lengths)}: give step lengths in (0, 1) m")
    if not paces or any(not 0 < x < 2 for x in paces):
        raise ParameterError(f"--paces {list(paces)}: give step times in (0, 2) s")
    if not phases or any(not 0 <= x < 1 for x in phases):
        raise ParameterError(f"phases {list(phases)}: give fractions in [0, 1)")
    nominal = spec.walk.step_pace if pace is None else pace
    jobs = [StepJob(str(spec.root), d, float(x), nominal, ph, surface, k, tol)
            for d in DIRECTIONS for x in lengths for k, ph in enumerate(phases)]
    jobs += [StepJob(str(spec.root), "forward", ref_length, float(p), ph, surface, k, tol)
             for p in paces for k, ph in enumerate(phases)]
    results: list[dict[str, Any] | None] = [None] * len(jobs)
    with make_executor(min(workers, len(jobs))) as ex:
        for i, r in ex.imap(run_step, jobs):
            results[i] = r
            if on_result is not None:
                on_result(r)
    done = [r for r in results if r is not None]
    grid = done[:len(DIRECTIONS) * len(lengths) * len(phases)]
    timed = done[len(grid):]
    longest = {}
    for d in DIRECTIONS:
        ok = {x: all(r["landed"] for r in grid if r["direction"] == d and r["length_m"] == x)
              for x in lengths}
        longest[d] = _longest(ok)
    fast = {p: all(r["landed"] for r in timed if r["pace_s"] == p) for p in paces}
    landing = sorted(p for p, ok in fast.items() if ok)
    min_pace = landing[0] if landing else None
    ds = float(done[0]["double_support"])  # the engine's double-support share of a step
    table = {"step_x_m": [-longest["backward"], longest["forward"]],
             "step_y_m": [-longest["right"], longest["left"]],
             "step_pace_s": [min_pace if min_pace is not None else nominal,
                             max(spec.step_range("step_pace")[1], nominal)],
             "swing_speed_m_s": round(ref_length / ((1 - ds) * min_pace), 3)
             if min_pace else spec.swing_speed}
    return {"robot": spec.name, "surface": surface, "tol_m": tol, "pace_s": nominal,
            "ref_length_m": ref_length, "phases": list(phases), "n_steps": len(done),
            "longest_m": longest, "shortest_pace_s": min_pace, "reach": table,
            "steps": done}


def reach_toml(table: dict[str, Any], source: str) -> str:
    """The ``[reach]`` table as robot.toml holds it."""
    lines = ["[reach]", f'source = "{source}"']
    for key, v in table.items():
        if isinstance(v, list):
            lines.append(f"{key} = [{v[0]:.3f}, {v[1]:.3f}]")
        else:
            lines.append(f"{key} = {v}")
    return "\n".join(lines) + "\n"


def replace_reach(text: str, block: str) -> str:
    """robot.toml's text with its ``[reach]`` table replaced by ``block`` (comments above
    the table kept; a robot without one gets it appended)."""
    lines = text.splitlines(keepends=True)
    start = next((i for i, ln in enumerate(lines) if ln.strip().startswith("[reach]")), None)
    if start is None:
        return text.rstrip("\n") + "\n\n" + block
    end = start + 1
    while end < len(lines):
        s = lines[end].strip()
        if s.startswith("["):
            break
        end += 1
    while end > start + 1 and lines[end - 1].strip().startswith("#"):
        end -= 1  # the next table's comments stay with it
    tail = lines[end:]
    sep = "\n" if tail and lines[end - 1].strip() == "" else ""
    return "".join(lines[:start]) + block + sep + "".join(tail)
