"""State estimation error against sim truth: attitude, CoM velocity and DCM.

    python benchmarks/estimation.py [--impulse 2.5] [--phases 8] [--surface concrete]
        [--gait feedback] [--seed 1] [--json]

Polaris walks in place (pybullet) and is pushed with ``--impulse`` N·s (0.1 s force) on
each of the four sides at ``--phases`` evenly spaced gait phases, without reacting.  Every
control tick the estimator (polaris_cli/estimation.py, which never reads truth) is
compared with the simulator: torso roll and pitch; horizontal CoM velocity; the DCM
ξ = x + ẋ/ω relative to the stance sole (both with the estimate's ω, so the error is that
of x and ẋ).  Truth is expressed in the same level frame: origin at the estimate's
stance sole, x the torso heading.  Two windows: walking (the 1.3 s before the push) and
the push (its first 0.6 s, or until a fall).  Prints median, p95 and max of each error.
"""

from __future__ import annotations

import argparse
import json
import math
import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import numpy as np  # noqa: E402


def _euler(quat: np.ndarray) -> tuple[float, float, float]:
    x, y, z, w = (float(v) for v in quat)
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw


def run_one(side: str, phase: float, impulse: float, surface: str, gait: str,
            seed: int) -> dict[str, list[float]]:
    """Errors per tick of one pushed walk, split by window."""
    from polaris_cli.calibration_files import resolve_calibration
    from polaris_cli.experiment import TrialSpec
    from polaris_cli.robot import load_robot
    from polaris_cli.surfaces import load_surface
    from polaris_cli.trial import build_rig

    robot = load_robot("polaris")
    spec = TrialSpec("open_loop", surface=surface, direction=side, impulse_ns=impulse,
                     seed=seed, push_phase=phase, options=(("gait", gait),))
    # the IMU calibration a trial's estimator uses (until session 16 this benchmark ran
    # the estimator uncalibrated: the unit's whole offset in its attitude)
    cal, _ = resolve_calibration(robot, None, backend=spec.backend,
                                 surface=load_surface(surface).name)
    rig = build_rig(spec, robot, [], calibration=cal)
    be, loop = rig.backend, rig.loop
    out: dict[str, list[float]] = {f"{w}_{k}": [] for w in ("walk", "push")
                                   for k in ("roll_deg", "pitch_deg", "vel_cm_s", "dcm_cm")}
    try:
        for _ in range(round((rig.t_push + 0.6) / be.dt)):
            obs = loop.tick()
            est = loop.estimator.last
            tr = obs.truth
            if rig.judge.fell:
                break
            t = obs.t
            window = ("walk" if rig.t_push - 1.3 <= t < rig.t_push else
                      "push" if rig.t_push <= t < rig.t_push + 0.6 else None)
            if window is None:
                continue
            roll, pitch, yaw = _euler(tr.base_quat)
            c, s = math.cos(yaw), math.sin(yaw)
            to_level = np.array([[c, s], [-s, c]])  # world xy -> heading frame
            sole = be.sole_positions()[0 if est.stance == "left" else 1]
            com = to_level @ (tr.com[:2] - sole[:2])
            vel = to_level @ tr.com_vel[:2]
            dcm = com + vel / est.omega
            out[f"{window}_roll_deg"].append(abs(math.degrees(est.roll - roll)))
            out[f"{window}_pitch_deg"].append(abs(math.degrees(est.pitch - pitch)))
            out[f"{window}_vel_cm_s"].append(100 * float(np.hypot(*(est.com_vel[:2] - vel))))
            out[f"{window}_dcm_cm"].append(100 * float(np.hypot(*(est.dcm - dcm))))
    finally:
        rig.close()
    return out


def main() -> None:
    from polaris_cli import __version__

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--impulse", type=float, default=2.5)
    ap.add_argument("--phases", type=int, default=8)
    ap.add_argument("--surface", default="concrete")
    ap.add_argument("--gait", default="feedback")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    errs: dict[str, list[float]] = {}
    for side in ("front", "back", "left", "right"):
        for k in range(args.phases):
            one = run_one(side, k / args.phases, args.impulse, args.surface, args.gait,
                          args.seed + k)
            for key, v in one.items():
                errs.setdefault(key, []).extend(v)
    rows = {k: {"n": len(v), "median": float(np.median(v)), "p95": float(np.percentile(v, 95)),
                "max": float(np.max(v))} for k, v in errs.items() if v}
    doc = {"benchmark": "estimation", "impulse_ns": args.impulse, "phases": args.phases,
           "sides": 4, "surface": args.surface, "gait": args.gait, "seed": args.seed,
           "backend": "pybullet", "robot": "polaris", "version": __version__,
           "errors": rows}
    if args.json:
        print(json.dumps(doc, indent=2))
        return
    print(f"estimation error vs sim truth: pybullet, {args.surface}, polaris, gait {args.gait}, "
          f"{args.impulse} N·s pushes, 4 sides x {args.phases} phases, seed {args.seed}, "
          f"polaris {__version__}")
    print(f"{'quantity':>18} {'ticks':>6} {'median':>8} {'p95':>8} {'max':>8}")
    for k, r in rows.items():
        print(f"{k:>18} {r['n']:>6} {r['median']:>8.2f} {r['p95']:>8.2f} {r['max']:>8.2f}")


if __name__ == "__main__":
    main()
