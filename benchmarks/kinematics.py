"""Kinematics cost of one control tick: leg IK of both legs + FK + CoM (Pinocchio).

Run: ``python benchmarks/kinematics.py [--ticks 20000] [--robot polaris] [--ik numerical]
[--cpu 0] [--json]``

``--ik numerical`` times the damped-least-squares IK that robots without an analytic
leg (robot.toml ``ik = "numerical"``) walk with, on the same robot and targets, beside
the analytic one (``--ik robot``, the default, uses what robot.toml says).

Pinned to one CPU and one BLAS/OpenMP thread, as on the robot's mini-PC where the
control loop shares the CPU with the IMU reader.  Targets follow a walking-like
trajectory inside robot.toml's ranges, so every tick solves a different pose.  Prints
the median and p99 in microseconds for the whole tick and for each part; the goal is
p99 <= 100 us.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import dataclasses  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import platform  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

from polaris_cli.kinematics import Kinematics  # noqa: E402
from polaris_cli.robot import load_robot  # noqa: E402


def _targets(kin: Kinematics, n: int) -> np.ndarray:
    """(n, 8): left ankle xyz, right ankle xyz, left yaw, right yaw, a stepping gait."""
    spec = kin.spec
    t = np.arange(n) / spec.control_hz
    phase = 2 * math.pi * t / (2 * spec.walk.step_pace)
    y, z = spec.walk.y_offset, spec.walk.z_offset
    k = kin.geometry.reach / 0.4  # Polaris's legs are 0.4 m: the same gait, scaled
    out = np.empty((n, 8))
    out[:, 0] = 0.05 * k * np.sin(phase)
    out[:, 1] = y + 0.01 * k * np.sin(phase / 3)
    out[:, 2] = -z + 0.03 * k * np.clip(np.sin(phase), 0, None)
    out[:, 3] = -0.05 * k * np.sin(phase)
    out[:, 4] = -y + 0.01 * k * np.sin(phase / 3)
    out[:, 5] = -z + 0.03 * k * np.clip(-np.sin(phase), 0, None)
    out[:, 6] = math.radians(10) * np.sin(phase / 5)
    out[:, 7] = -out[:, 6]
    return out


def run(robot: str, ticks: int, ik: str = "robot") -> dict[str, object]:
    """Time ``ticks`` ticks; returns the figures in microseconds."""
    spec = load_robot(robot)
    if ik != "robot":
        spec = dataclasses.replace(spec, ik_kind=ik)
    kin = Kinematics(spec)
    tg = _targets(kin, ticks)
    rows = [tuple(float(v) for v in r) for r in tg]  # the gait hands the IK floats
    q = kin.spec.home_q.copy()
    clock = time.perf_counter_ns
    tick, ik, fkcom = (np.empty(ticks) for _ in range(3))
    for r in rows[:500]:  # warm caches and the interpreter
        kin.legs_ik_into(q, r[0:3], r[3:6], r[6], r[7])
        kin.fk_com_fast(q)
    for i, r in enumerate(rows):
        t0 = clock()
        kin.legs_ik_into(q, r[0:3], r[3:6], r[6], r[7])
        t1 = clock()
        com = kin.fk_com_fast(q)
        t2 = clock()
        tick[i], ik[i], fkcom[i] = t2 - t0, t1 - t0, t2 - t1
    assert np.isfinite(com).all()

    def stats(a: np.ndarray) -> dict[str, float]:
        us = a / 1e3
        return {"median_us": round(float(np.median(us)), 2),
                "p99_us": round(float(np.percentile(us, 99)), 2),
                "max_us": round(float(us.max()), 2)}

    return {
        "robot": kin.spec.name, "ik": spec.ik_kind,
        "ik_iterations_mean": round(kin.ik_iterations(), 2), "ticks": ticks,
        "cpu": platform.processor() or platform.machine(),
        "python": platform.python_version(),
        "tick": stats(tick), "ik_both_legs": stats(ik), "fk_com": stats(fkcom),
        "goal_p99_us": 100.0,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ticks", type=int, default=20_000)
    ap.add_argument("--robot", default="polaris")
    ap.add_argument("--ik", default="robot", choices=("robot", "analytic", "numerical"),
                    help="robot: what robot.toml says")
    ap.add_argument("--cpu", type=int, default=None, help="CPU to pin to (default: first)")
    ap.add_argument("--json", action="store_true", help="print one JSON document")
    args = ap.parse_args()
    if hasattr(os, "sched_setaffinity"):
        cpu = args.cpu if args.cpu is not None else min(os.sched_getaffinity(0))
        os.sched_setaffinity(0, {cpu})
    res = run(args.robot, args.ticks, args.ik)
    if args.json:
        print(json.dumps(res, indent=2))
        return
    print(f"{res['robot']}: {res['ticks']} ticks on one thread ({res['cpu']}, "
          f"Python {res['python']}), {res['ik']} IK"
          + (f", {res['ik_iterations_mean']} iterations per leg" if res["ik"] == "numerical"
             else ""))
    for key, label in (("tick", "tick (IK both legs + FK + CoM)"),
                       ("ik_both_legs", f"  {res['ik']} IK, both legs"),
                       ("fk_com", "  FK + CoM")):
        s = res[key]
        print(f"{label:32s} median {s['median_us']:7.2f} us   p99 {s['p99_us']:7.2f} us   "
              f"max {s['max_us']:8.2f} us")
    ok = res["tick"]["p99_us"] <= res["goal_p99_us"]
    print(f"goal p99 <= {res['goal_p99_us']:.0f} us: {'met' if ok else 'NOT met'}")


if __name__ == "__main__":
    main()
