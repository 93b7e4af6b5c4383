"""Which Position P Gain Polaris's servos should run at: tracking, oscillation, effort, pushes.

    python benchmarks/servo_gains.py [--gains 850,1275,1700,2550] [--surface concrete]
        [--pushes 4] [--seed 2031] [--workers 2]

For each P (one register value on every joint, the backends' ``p_gain`` option; the
gait's sag feed-forward follows it), in pybullet:

* tracking: 10 s of walking in place, the RMS and the largest leg-joint error
  (the goal sent last tick minus the encoder's angle now), degrees;
* oscillation: 2 s of standing after it: the RMS leg-joint speed, deg/s (a servo that
  rings shows here), and the largest;
* effort: the RMS leg-joint torque while walking (N·m; a servo's current is close to
  proportional to its torque) and the share of servo-ticks at full duty;
* pushes: the thesis protocol's 12 cells at random phase, ``--pushes`` each, dcm_step
  and open_loop (n = 12 x pushes per row, Wilson 95%).

What the simulator cannot say: the real servos' loop runs on a geared motor with
backlash and a bus delay that this model leaves out (it has the torque-speed line,
back-EMF damping, the duty limit and armature), so a gain that rings on the robot may
look calm here.  A high gain is only a candidate until it is tried on a servo.
"""

from __future__ import annotations

import argparse
import math
import os
from typing import Any

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")


def walk_figures(p_gain: float, surface: str, seed: int) -> dict[str, float]:
    """Tracking, oscillation and effort of the unpushed walk at ``p_gain``."""
    import numpy as np

    from polaris_cli.experiment import TrialSpec
    from polaris_cli.robot import load_robot
    from polaris_cli.trial import build_rig

    robot = load_robot("polaris")
    legs = np.array([i for s in ("left", "right") for i in robot.leg_indices(s)])
    spec = TrialSpec("open_loop", surface=surface, direction="front", impulse_ns=0.0,
                     seed=seed, options=(("p_gain", float(p_gain)),))
    rig = build_rig(spec, robot, [])
    err, tau, sat, speed = [], [], [], []
    try:
        be, gait = rig.backend, rig.gait
        goal = np.asarray(be.goal).copy()  # what the servos were driven to this step
        for k in range(round(12.0 / be.dt)):
            if k == round(10.0 / be.dt):
                gait.walking = False  # stop and stand
            obs = rig.loop.tick()
            q, dq = np.asarray(obs.q), np.asarray(obs.dq)
            goal_then, goal = goal, np.asarray(be.goal).copy()
            if obs.t < 1.0:
                continue
            if obs.t <= 10.0:
                err.append(np.degrees(goal_then - q)[legs])
                t = be.servos.torque(goal_then, q, dq)[legs]
                tau.append(t)
                u = np.abs(be.servos.duty_gain * (goal_then - q))[legs]
                sat.append(u >= 1.0)
            elif obs.t >= 10.5:
                speed.append(np.degrees(dq[legs]))
    finally:
        rig.close()
    e, t, v = np.array(err), np.array(tau), np.array(speed)
    return {"track_rms_deg": float(np.sqrt(np.mean(e ** 2))),
            "track_max_deg": float(np.abs(e).max()),
            "stand_speed_rms_deg_s": float(np.sqrt(np.mean(v ** 2))),
            "stand_speed_max_deg_s": float(np.abs(v).max()),
            "torque_rms_nm": float(np.sqrt(np.mean(t ** 2))),
            "full_duty_share": float(np.mean(sat))}


def _one(spec: Any) -> bool:
    from polaris_cli.trial import run_trial

    return bool(run_trial(spec).success)


def main() -> None:
    import numpy as np

    from polaris_cli import __version__
    from polaris_cli.executor import make_executor
    from polaris_cli.experiment import TrialSpec
    from polaris_cli.stats import Rate
    from polaris_cli.types import State

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--gains", default="850,1275,1700,2550")
    ap.add_argument("--surface", default="concrete")
    ap.add_argument("--pushes", type=int, default=4, help="per cell and strategy")
    ap.add_argument("--seed", type=int, default=2031)
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    args = ap.parse_args()
    gains = [float(g) for g in args.gains.split(",")]
    rng = np.random.default_rng(args.seed)
    cells = [s for s in State.all() if s.kind == "push"]
    draws = [(st, int(rng.integers(2**31 - 1)), float(rng.uniform()))
             for st in cells for _ in range(args.pushes)]
    items, keys = [], []
    for g in gains:
        for strategy in ("dcm_step", "open_loop"):
            for st, seed, phase in draws:  # the same pushes at every gain
                items.append(TrialSpec(strategy, surface=args.surface,
                                       direction=st.direction.label,
                                       distance_m=st.strength.value, seed=seed,
                                       push_phase=phase, options=(("p_gain", g),)))
                keys.append((g, strategy))
    wins: dict[tuple[float, str], int] = {}
    with make_executor(args.workers) as ex:
        walks = dict(ex.imap(_walk, [(g, args.surface, args.seed) for g in gains]))
        for i, ok in ex.imap(_one, items):
            wins[keys[i]] = wins.get(keys[i], 0) + int(ok)
    n = len(draws)
    print(f"polaris, pybullet, {args.surface}, seed {args.seed}, polaris {__version__}; "
          f"pushes: thesis protocol cells at random phase, n = {n} per strategy and gain")
    print(f"{'P gain':>7} {'track rms/max deg':>18} {'stand speed rms/max deg/s':>26} "
          f"{'torque rms N·m':>15} {'full duty':>9} {'dcm_step':>18} {'open_loop':>18}")
    for i, g in enumerate(gains):
        w = walks[i]
        cols = []
        for strategy in ("dcm_step", "open_loop"):
            r = Rate(wins.get((g, strategy), 0), n)
            lo, hi = r.ci
            cols.append(f"{100 * r.p:5.1f}% [{100 * lo:.0f}, {100 * hi:.0f}]")
        print(f"{g:>7.0f} {w['track_rms_deg']:>9.2f} / {w['track_max_deg']:<6.2f} "
              f"{w['stand_speed_rms_deg_s']:>13.3f} / {w['stand_speed_max_deg_s']:<10.3f} "
              f"{w['torque_rms_nm']:>15.2f} {100 * w['full_duty_share']:>8.1f}% "
              f"{cols[0]:>18} {cols[1]:>18}")
    if not math.isfinite(sum(w["track_rms_deg"] for w in walks.values())):
        raise SystemExit("a walk gave no figures")


def _walk(item: tuple[float, str, int]) -> dict[str, float]:
    return walk_figures(*item)


if __name__ == "__main__":
    main()
