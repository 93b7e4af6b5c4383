"""Simulation speed: simulated seconds per wall second for walking, on one core.

    python benchmarks/sim_speed.py [--backend pybullet mujoco] [--seconds 20]
                                   [--physics-hz 500 1000] [--repeat 3]

Walks open loop at step-x 3 cm (the single-step engine, no display, no video) and
prints, for each physics engine (``--backend``: pybullet and mujoco by default; mujoco
is left out with a note where it is not installed) and physics rate, the fastest of
``--repeat`` runs: the speed (simulated s / wall s), the share of wall time spent in
our control code (gait, IK, sag feed-forward, clamp; the rest is the backend: physics,
servo model, IMU, sim truth), and the same without sim truth; also per CPU second of
this process, which other load on the machine does not inflate the way it does wall
time; the backend alone (simulated s per second spent in the backend's read and
step); and the physics alone (per second inside the engine's own step calls:
``stepSimulation``, ``mj_step1`` + ``mj_step2``; a separate run, the ceiling no Python
of ours can lift).  Threads are pinned to one (OMP/OPENBLAS/MKL = 1) and the process to one CPU
where the OS allows.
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


def backend_class(name: str):  # noqa: ANN201 - a Backend class
    from polaris_cli.plugins import get_registry

    return get_registry().get("backend", name)


#: the engine's own step functions, timed for the "physics alone" column
ENGINE_STEPS = {"pybullet": ("p", ("stepSimulation",)),
                "mujoco": ("mj", ("mj_step1", "mj_step2"))}


class _TimedEngine:
    """The engine module as the backend sees it, with its step functions timed: the
    wall time the engine's own stepping takes, apart from our Python around it."""

    def __init__(self, module: object, names: tuple[str, ...]) -> None:
        self._module, self.seconds = module, 0.0
        for name in names:
            setattr(self, name, self._timed(getattr(module, name)))

    def _timed(self, fn):  # noqa: ANN001, ANN202 - any engine callable
        clock = time.perf_counter

        def call(*a, **k):  # noqa: ANN002, ANN003, ANN202
            t0 = clock()
            try:
                return fn(*a, **k)
            finally:
                self.seconds += clock() - t0
        return call

    def __getattr__(self, name: str) -> object:
        return getattr(self._module, name)


def measure(backend: str, physics_hz: float, seconds: float, surface: str,
            truth: bool, physics_only: bool = False) -> dict:
    """One walk; with ``physics_only`` the engine's step functions are timed (which
    slows the walk a little: only that column is read from such a run)."""
    from polaris_cli.control import ControlLoop, WalkJudge
    from polaris_cli.gait import SingleStepEngine
    from polaris_cli.robot import load_robot
    from polaris_cli.surfaces import load_surface

    spec = load_robot("polaris")
    be = backend_class(backend)(physics_hz=physics_hz, truth=truth)
    be.reset(spec, load_surface(surface), 0)
    gait = SingleStepEngine(spec, default=replace(spec.walk, step_x=0.03))
    judges = [WalkJudge(spec.fall_tilt)] if truth else []
    loop = ControlLoop(be, spec, gait, judges=judges)
    timed = None
    if physics_only and backend in ENGINE_STEPS:
        attr, names = ENGINE_STEPS[backend]
        timed = _TimedEngine(getattr(be, attr), names)
        setattr(be, attr, timed)
    t0, c0 = time.perf_counter(), time.process_time()
    n = loop.run(seconds)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    if timed is not None:
        be.close()
        return {"physics_speed": n * be.dt / timed.seconds,
                "physics_ms_per_tick": 1e3 * timed.seconds / n}
    out = {
        "backend": backend, "physics_hz": physics_hz, "truth": truth, "sim_s": n * be.dt,
        "wall_s": wall,
        "speed": n * be.dt / wall, "cpu_speed": n * be.dt / cpu,
        "control_share": loop.timing.control_share,
        "control_ms_per_tick": 1e3 * loop.timing.control / n,
        "backend_ms_per_tick": 1e3 * loop.timing.backend / n,
        "backend_speed": n * be.dt / loop.timing.backend,
    }
    if judges:
        out["fell"] = judges[0].fell
    be.close()
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--backend", nargs="+", default=["pybullet", "mujoco"],
                    help="physics engines to measure (default: both)")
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
    rows, notes = [], []
    for name in args.backend:
        try:
            backend_class(name)()  # a missing optional engine: a note, not a failure
        except Exception as exc:  # noqa: BLE001 - PolarisError (mujoco not installed)
            notes.append(f"{name}: not measured ({exc})")
            continue
        for hz in args.physics_hz:
            for truth in (True, False):
                runs = [measure(name, hz, args.seconds, args.surface, truth)
                        for _ in range(max(1, args.repeat))]
                row = max(runs, key=lambda r: r["speed"])
                if name in ENGINE_STEPS:
                    row.update(max((measure(name, hz, args.seconds, args.surface, truth,
                                            physics_only=True)
                                    for _ in range(max(1, args.repeat))),
                                   key=lambda r: r["physics_speed"]))
                rows.append(row)
    if args.json:
        print(json.dumps({"cpu": platform.processor() or platform.machine(), "rows": rows,
                          "notes": notes}, indent=2))
        return
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"walking at step-x 3 cm on {args.surface}, {args.seconds:g} simulated s, one core "
          f"({platform.machine()}, load average {load:.2f}), best of {args.repeat}")
    print(f"{'engine':>8} {'physics':>8} {'truth':>6} {'sim s / wall s':>15} "
          f"{'sim s / CPU s':>14} {'backend alone':>14} {'control share':>14} "
          f"{'control ms/tick':>16} {'backend ms/tick':>16} {'physics alone':>14}")
    for r in rows:
        print(f"{r['backend']:>8} {r['physics_hz']:>6.0f}Hz {('yes' if r['truth'] else 'no'):>6} "
              f"{r['speed']:>14.1f}x {r['cpu_speed']:>13.1f}x {r['backend_speed']:>13.1f}x "
              f"{100 * r['control_share']:>13.1f}% "
              f"{r['control_ms_per_tick']:>16.3f} {r['backend_ms_per_tick']:>16.3f} "
              + (f"{r['physics_speed']:>13.1f}x" if "physics_speed" in r else f"{'-':>14}"))
    for note in notes:
        print(note)
    print("(CPU-time speed: what one core gives this process; wall-time speed drops when "
          "other work shares the core)")
    print("(physics alone: the engine's own step calls while walking, none of our Python: "
          "the ceiling for that engine, model and rate)")
    print("goals: >= 20x real time walking (pybullet); >= 100x (mujoco, issue 19)")


if __name__ == "__main__":
    main()
