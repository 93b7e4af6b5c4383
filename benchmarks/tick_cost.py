"""The whole control tick on one core: estimator + detector + strategy + gait + IK.

    python benchmarks/tick_cost.py [--strategy dcm_step] [--impulse 2.5] [--pushes 8]
        [--gait feedback] [--seed 1] [--json]

Runs ``--pushes`` pushed trials (pybullet, concrete, back pushes of ``--impulse`` N·s at
evenly spaced gait phases) and times, every control tick, the wall time spent in our
code (``ControlLoop.timing.last_control``: the state estimator, the push detector and
the strategy's hook, the walking engine with its IK and sag feed-forward, the clamp;
not the physics) on one pinned core.  Prints the median, p99 and max in µs, over all
ticks and over the ticks after each push (when the strategy re-plans), against the
goal p99 <= 200 µs for a 1 kHz loop on a robot's mini-PC.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import numpy as np  # noqa: E402


def main() -> None:
    from polaris_cli import __version__
    from polaris_cli.calibration_files import load_default_calibration
    from polaris_cli.detectors import make_detector
    from polaris_cli.experiment import TrialSpec
    from polaris_cli.robot import load_robot
    from polaris_cli.trial import _Reactor, build_rig, make_strategy, push_time

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--strategy", default="dcm_step")
    ap.add_argument("--impulse", type=float, default=2.5)
    ap.add_argument("--pushes", type=int, default=8)
    ap.add_argument("--gait", default="feedback")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    with contextlib.suppress(AttributeError, OSError):
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
    robot = load_robot("polaris")
    cal = load_default_calibration(robot, None, warn=False, backend="pybullet",
                                   surface="concrete")
    every, after = [], []
    for k in range(args.pushes):
        spec = TrialSpec(args.strategy, direction="back", impulse_ns=args.impulse,
                         seed=args.seed + k, push_phase=k / args.pushes,
                         options=(("gait", args.gait),))
        strategy = make_strategy(args.strategy)
        strategy.set_surface("concrete")
        strategy.reset(robot, spec.seed)
        reactor = _Reactor(make_detector("accel", cal, trigger=strategy.trigger), strategy,
                           push_time(robot, spec))
        rig = build_rig(spec, robot, [reactor], calibration=cal)
        try:
            for _ in range(round((rig.t_push + 1.5) / rig.backend.dt)):
                obs = rig.loop.tick()
                us = 1e6 * rig.loop.timing.last_control
                every.append(us)
                if obs.t >= rig.t_push:
                    after.append(us)
                if rig.judge.fell:
                    break
        finally:
            rig.close()
    rows = {name: {"n": len(v), "median_us": float(np.median(v)),
                   "p99_us": float(np.percentile(v, 99)), "max_us": float(np.max(v))}
            for name, v in (("all ticks", every), ("after the push", after))}
    if args.json:
        print(json.dumps({"benchmark": "tick_cost", "strategy": args.strategy,
                          "gait": args.gait, "impulse_ns": args.impulse,
                          "pushes": args.pushes, "seed": args.seed, "backend": "pybullet",
                          "surface": "concrete", "robot": "polaris",
                          "version": __version__, "ticks": rows}, indent=2))
        return
    print(f"control tick cost, one core: {args.strategy} on the {args.gait} gait, pybullet, "
          f"concrete, polaris, {args.pushes} back pushes of {args.impulse} N·s, seed "
          f"{args.seed}, polaris {__version__}")
    for name, r in rows.items():
        print(f"{name:>15}: n {r['n']:>5}  median {r['median_us']:6.0f} µs  p99 "
              f"{r['p99_us']:6.0f} µs  max {r['max_us']:6.0f} µs")
    print("goal: p99 <= 200 µs (1 kHz on the robot's mini-PC)")

if __name__ == "__main__":
    main()
