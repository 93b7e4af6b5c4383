"""Simulation speed: simulated seconds per wall second for walking, on one core.

    python benchmarks/sim_speed.py [--seconds 20] [--physics-hz 500 1000] [--repeat 3]

Walks open loop at step-x 3 cm (the single-step engine, DIRECT mode, no video) and
prints, for each physics rate, the fastest of ``--repeat`` runs: the speed (simulated
s / wall s), the share of wall time spent in our control code (gait, IK, sag
feed-forward, clamp; the rest is the backend: physics, servo model, IMU, sim truth),
and the same without sim truth; also per CPU second of this process, which other
load on the machine does not inflate the way it does wall time.  Threads are pinned
to one (OMP/OPENBLAS/MKL = 1) and the process to one CPU where the OS allows.
"""

from __future__ import annotations

import argparse
import contextlib
import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import json  # noqa: E402
import platform  # noqa: E402
import time  # noqa: E402
from dataclasses import replace  # noqa: E402


def measure(physics_hz: float, seconds: float, surface: str, truth: bool) -> dict:
    from polaris_cli.backends.pybullet import PybulletBackend
    from polaris_cli.control import ControlLoop, WalkJudge
    from polaris_cli.gait import SingleStepEngine
    from polaris_cli.robot import load_robot
    from polaris_cli.surfaces import load_surface

    spec = load_robot("polaris")
    be = PybulletBackend(physics_hz=physics_hz, truth=truth)
    be.reset(spec, load_surface(surface), 0)
    gait = SingleStepEngine(spec, default=replace(spec.walk, step_x=0.03))
    judges = [WalkJudge(spec.fall_tilt)] if truth else []
    loop = ControlLoop(be, spec, gait, judges=judges)
    t0, c0 = time.perf_counter(), time.process_time()
    n = loop.run(seconds)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    out = {
        "physics_hz": physics_hz, "truth": truth, "sim_s": n * be.dt, "wall_s": wall,
        "speed": n * be.dt / wall, "cpu_speed": n * be.dt / cpu,
        "control_share": loop.timing.control_share,
        "control_ms_per_tick": 1e3 * loop.timing.control / n,
        "backend_ms_per_tick": 1e3 * loop.timing.backend / n,
    }
    if judges:
        out["fell"] = judges[0].fell
    be.close()
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--physics-hz", type=float, nargs="+", default=[500.0, 1000.0])
    ap.add_argument("--surface", default="concrete")
    ap.add_argument("--repeat", type=int, default=3,
                    help="runs per row; the fastest is shown (the machine's other load "
                         "only ever slows a run down)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    if hasattr(os, "sched_setaffinity"):
        with contextlib.suppress(OSError):
            os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
    rows = []
    for hz in args.physics_hz:
        for truth in (True, False):
            runs = [measure(hz, args.seconds, args.surface, truth)
                    for _ in range(max(1, args.repeat))]
            rows.append(max(runs, key=lambda r: r["speed"]))
    if args.json:
        print(json.dumps({"cpu": platform.processor() or platform.machine(), "rows": rows},
                         indent=2))
        return
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"walking at step-x 3 cm on {args.surface}, {args.seconds:g} simulated s, one core "
          f"({platform.machine()}, load average {load:.2f}), best of {args.repeat}")
    print(f"{'physics':>8} {'truth':>6} {'sim s / wall s':>15} {'sim s / CPU s':>14} "
          f"{'control share':>14} {'control ms/tick':>16} {'backend ms/tick':>16}")
    for r in rows:
        print(f"{r['physics_hz']:>6.0f}Hz {('yes' if r['truth'] else 'no'):>6} "
              f"{r['speed']:>14.1f}x {r['cpu_speed']:>13.1f}x "
              f"{100 * r['control_share']:>13.1f}% "
              f"{r['control_ms_per_tick']:>16.3f} {r['backend_ms_per_tick']:>16.3f}")
    print("(CPU-time speed: what one core gives this process; wall-time speed drops when "
          "other work shares the core)")
    print("goal: >= 20x real time")


if __name__ == "__main__":
    main()
