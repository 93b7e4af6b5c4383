"""Do steps land where they are told?  Commanded vs achieved footholds after a push.

    python benchmarks/step_tracking.py [--impulse 2.5] [--lengths 5,10,15] [--phases 8]
        [--pace 0.3] [--gait feedback] [--surface concrete] [--seed 1]
        [--trigger onset|classified] [--json]

Polaris walks in place (pybullet) and is pushed with ``--impulse`` N·s (0.1 s force) on
each side at ``--phases`` evenly spaced gait phases.  The push detector (the gait's IMU
calibration, as in ``polaris push``) sees it; on its first event (``--trigger``: the onset
crossing by default, as dcm_step gets it; ``classified`` waits for the window that names
the push) the robot is told to
step ``L`` cm along the push's travel (back push: forward, right side hit: to the left),
then to bring the other foot alongside.  The first foot: for front/back pushes the foot
that is free now (the swing foot, from the gait's own plan), for side pushes the foot on
the side the robot is pushed toward.

Per push, from sim truth: the landing error (the swing sole relative to the stance sole
at the first tick from the commanded touchdown on in which the foot touches the ground,
0.05 s after it at the latest, against the commanded offset, heading frame), the
time from the push's start to the moment the plan took effect in the gait, the detection
latency, and whether the robot fell within 3 s.  Prints median and p95 per step length,
for sagittal and lateral pushes.  ``--gait thesis`` measures the thesis's open-loop engine.
"""

from __future__ import annotations

import argparse
import json
import math
import os
from dataclasses import replace

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import numpy as np  # noqa: E402

#: push side -> (step direction in the robot frame, foot that steps for side pushes)
TRAVEL = {"back": ((1.0, 0.0), None), "front": ((-1.0, 0.0), None),
          "right": ((0.0, 1.0), "left"), "left": ((0.0, -1.0), "right")}


def _yaw(quat: np.ndarray) -> float:
    x, y, z, w = (float(v) for v in quat)
    return math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


def run_one(side: str, phase: float, length: float, args: argparse.Namespace,
            seed: int) -> dict:
    from polaris_cli.calibration_files import load_default_calibration
    from polaris_cli.detectors import make_detector
    from polaris_cli.experiment import TrialSpec
    from polaris_cli.robot import load_robot
    from polaris_cli.trial import build_rig
    from polaris_cli.types import StepPlan

    robot = load_robot("polaris")
    spec = TrialSpec("cmp", surface=args.surface, direction=side, impulse_ns=args.impulse,
                     seed=seed, push_phase=phase, options=(("gait", args.gait),))
    cal = load_default_calibration(robot, None, warn=False, backend="pybullet",
                                   surface=args.surface)
    det = make_detector("accel", cal, trigger=args.trigger)
    (dx, dy), lateral_foot = TRAVEL[side]
    walk = robot.walk
    state: dict = {"event": None}

    def hook(obs, samples):  # noqa: ANN001, ANN202 - the control loop's tick hook
        if state["event"] is not None:
            return None
        for s in samples:
            ev = det.update(s)
            if ev is None:
                continue
            state["event"] = ev
            est = obs.estimate
            foot = lateral_foot or ("left" if est.stance == "right" else "right")
            step1 = replace(walk, step_x=dx * length, step_y=dy * length,
                            step_pace=args.pace)
            return StepPlan((step1, walk), foot, note=f"step {length * 100:.0f} cm")
        return None

    rig = build_rig(spec, robot, [hook], calibration=cal)
    gait, be = rig.gait, rig.backend
    out = {"side": side, "phase": phase, "length_cm": 100 * length, "seed": seed,
           "detected_s": None, "plan_start_s": None, "plan_kind": None, "error_cm": None,
           "commanded_cm": None, "achieved_cm": None, "fell": False, "false_detection": False}
    plan_step = None
    measure_at = None
    commanded = None
    try:
        for _ in range(round((rig.t_push + 3.0) / be.dt)):
            obs = rig.loop.tick()
            ev = state["event"]
            if ev is not None and out["detected_s"] is None:
                out["detected_s"] = ev.t - rig.t_push
                out["false_detection"] = ev.t < rig.t_push
            if plan_step is None and gait.plan_started_at is not None:
                plan_step = gait.step
                out["plan_start_s"] = gait.plan_started_at - rig.t_push
                out["plan_kind"] = gait.plan_start_kind
            if plan_step is not None and gait.step is plan_step:
                commanded = (plan_step.land - plan_step.stance).copy()
                measure_at = plan_step.t0 + plan_step.dur
                swing = plan_step.swing
            down = obs.truth.foot_contacts[0 if swing == "left" else 1] if measure_at else False
            if (measure_at is not None and out["error_cm"] is None and obs.t >= measure_at
                    and (down or obs.t >= measure_at + 0.05)):
                soles = be.sole_positions()
                i, j = (0, 1) if swing == "left" else (1, 0)
                yaw = _yaw(obs.truth.base_quat)
                c, s = math.cos(yaw), math.sin(yaw)
                d = soles[i, :2] - soles[j, :2]
                got = np.array([c * d[0] + s * d[1], -s * d[0] + c * d[1]])
                out["commanded_cm"] = (100 * commanded).round(2).tolist()
                out["achieved_cm"] = (100 * got).round(2).tolist()
                out["error_cm"] = float(100 * np.hypot(*(got - commanded)))
            if rig.judge.fell:
                out["fell"] = True
                break
    finally:
        rig.close()
    return out


def _stats(v: list[float]) -> str:
    if not v:
        return f"{'-':>7} {'-':>7}"
    return f"{np.median(v):>7.2f} {np.percentile(v, 95):>7.2f}"


def main() -> None:
    from polaris_cli import __version__

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--impulse", type=float, default=2.5)
    ap.add_argument("--lengths", default="5,10,15", help="step lengths, cm")
    ap.add_argument("--phases", type=int, default=8)
    ap.add_argument("--pace", type=float, default=0.3, help="recovery step time, s")
    ap.add_argument("--gait", default="feedback")
    ap.add_argument("--surface", default="concrete")
    ap.add_argument("--sides", default="front,back,left,right")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--trigger", default="onset", choices=("onset", "classified"),
                    help="the detector event the step starts on: onset (default: the plan "
                         "reads no class) | classified (after the detector's window)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    lengths = [float(x) / 100 for x in args.lengths.split(",")]
    sides = [s.strip() for s in args.sides.split(",")]
    rows = [run_one(side, k / args.phases, L, args, args.seed + k)
            for L in lengths for side in sides for k in range(args.phases)]
    doc = {"benchmark": "step_tracking", "impulse_ns": args.impulse, "pace_s": args.pace,
           "trigger": args.trigger,
           "phases": args.phases, "surface": args.surface, "gait": args.gait,
           "seed": args.seed, "backend": "pybullet", "robot": "polaris",
           "version": __version__, "pushes": rows}
    if args.json:
        print(json.dumps(doc, indent=2))
        return
    print(f"step tracking: pybullet, {args.surface}, polaris, gait {args.gait}, "
          f"{args.impulse} N·s pushes, {args.phases} phases per side, recovery step "
          f"{args.pace} s on the detector's {args.trigger} event, seed {args.seed}, "
          f"polaris {__version__}")
    print(f"{'length':>6} {'pushes':>10} {'n':>3} {'err med':>7} {'err p95':>7} "
          f"{'start med':>9} {'start p95':>9} {'det med':>7} {'falls':>5} {'false det':>9}"
          f"   {'up med':>7} {'up p95':>7}")
    for L in lengths:
        for group, members in (("sagittal", ("front", "back")), ("lateral", ("left", "right"))):
            rs = [r for r in rows if r["length_cm"] == 100 * L and r["side"] in members]
            if not rs:
                continue
            err = [r["error_cm"] for r in rs if r["error_cm"] is not None]
            err_up = [r["error_cm"] for r in rs if r["error_cm"] is not None and not r["fell"]]
            start = [1000 * r["plan_start_s"] for r in rs if r["plan_start_s"] is not None]
            det = [1000 * r["detected_s"] for r in rs if r["detected_s"] is not None]
            print(f"{100 * L:>4.0f}cm {group:>10} {len(rs):>3} {_stats(err)} "
                  f"{_stats(start).replace('  ', '    ', 1)} "
                  f"{(np.median(det) if det else float('nan')):>7.0f} "
                  f"{sum(r['fell'] for r in rs):>5} {sum(r['false_detection'] for r in rs):>9}"
                  f"   {_stats(err_up)}")
    print("(errors in cm, the last two columns over pushes survived; start = push start -> "
          "plan in effect, ms; det = detection, ms)")


if __name__ == "__main__":
    main()
