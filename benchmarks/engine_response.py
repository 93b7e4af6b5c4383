"""Why pybullet and MuJoCo disagree: the unpushed walk, and the body's response to a push.

    python benchmarks/engine_response.py [--records results] [--n 16]

Reads the sim-to-sim records (``benchmarks/sim_to_sim.py``'s, shipped as
``results/sim-to-sim-{pybullet,mujoco}-s10.jsonl.gz``), takes the first ``--n``
open_loop front/left pushes that only pybullet's robot survives, and re-runs each in
both engines with the simulator's truth logged: the CoM's velocity change over the
push (is it the same push?), the peak torso rotation rate and the max tilt in the
0.5 s after it, the CoM's distance from the feet's midpoint 0.3 s after it, and how
many of the pushes the robot survives.  A third row runs MuJoCo with pybullet's
armature approximation (backend option ``armature="link"``: the rotor inertia on the
child links, see backends/mujoco.py), one knob changed, and a fourth pybullet with only
the rotor inertia its explicit servo law needs on the links (``armature="stable"``).
Then each variant's stride
walking forward at 2 cm a step (Polaris and the kid robot of tests/robots/kid, whose
steps fall short in pybullet), and 4 unpushed walks per engine (2-8 s): mean torso
pitch, CoM ahead of the feet, sway.
"""

from __future__ import annotations

import argparse
import gzip
import math
import shutil
import tempfile
from dataclasses import replace
from pathlib import Path

import numpy as np

ENGINES = ("pybullet", "mujoco")
#: (label, backend, extra trial options): the engines, and MuJoCo with pybullet's armature
VARIANTS = (("pybullet", "pybullet", ()), ("mujoco", "mujoco", ()),
            ("mujoco, link armature", "mujoco", (("armature", "link"),)),
            ("pybullet, stable armature", "pybullet", (("armature", "stable"),)))


def _pitch_roll(q: np.ndarray) -> tuple[float, float]:
    x, y, z, w = q
    roll = math.degrees(math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y)))
    pitch = math.degrees(math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x)))))
    return pitch, roll


def _feet_mid(backend) -> np.ndarray:  # noqa: ANN001
    return np.asarray(backend.sole_positions()).reshape(2, -1).mean(axis=0)


def push_response(spec, robot) -> tuple[float, float, float, float]:  # noqa: ANN001
    from polaris_cli.trial import build_rig

    rig = build_rig(spec, robot, [])
    v0, dv, rate, tilt, away = None, 0.0, 0.0, 0.0, math.nan
    try:
        for _ in range(round((rig.t_push + 0.5) / rig.backend.dt)):
            obs = rig.loop.tick()
            tr = obs.truth
            if obs.t < rig.t_push - 1e-9:
                continue
            if v0 is None:
                v0 = tr.com_vel[:2].copy()
            if obs.t <= rig.t_push + 0.12:  # the 0.1 s pulse and a tick
                dv = float(np.linalg.norm(tr.com_vel[:2] - v0))
            rate = max(rate, float(np.linalg.norm(tr.base_ang_vel[:2])))
            tilt = max(tilt, math.hypot(*_pitch_roll(tr.base_quat)))
            if math.isnan(away) and obs.t >= rig.t_push + 0.3:
                away = 100 * float(np.linalg.norm(tr.com[:2] - _feet_mid(rig.backend)[:2]))
    finally:
        rig.close()
    return dv, rate, tilt, away


def walk_posture(engine: str, seed: int, robot) -> tuple[float, float, float]:  # noqa: ANN001
    from polaris_cli.experiment import TrialSpec
    from polaris_cli.trial import build_rig

    spec = TrialSpec("open_loop", backend=engine, direction="front", impulse_ns=0.0, seed=seed)
    rig = build_rig(spec, robot, [])
    pitch, ahead, side = [], [], []
    try:
        for _ in range(round(8.0 / rig.backend.dt)):
            obs = rig.loop.tick()
            if obs.t < 2.0:
                continue
            pitch.append(_pitch_roll(obs.truth.base_quat)[0])
            d = obs.truth.com[:2] - _feet_mid(rig.backend)[:2]
            ahead.append(100 * d[0])
            side.append(100 * d[1])
    finally:
        rig.close()
    return float(np.mean(pitch)), float(np.mean(ahead)), float(np.std(side))


def stride(name: str, engine: str, extra: tuple, step_x: float = 0.02,
           seconds: float = 10.0) -> float:
    """CoM advance per step (m) of robot ``name`` (or folder) walking forward ``step_x``
    a step, from 2 s to the end."""
    from polaris_cli.experiment import TrialSpec
    from polaris_cli.robot import load_robot
    from polaris_cli.trial import build_rig

    robot = load_robot(name)
    spec = TrialSpec("open_loop", robot=name, backend=engine, seed=0, options=extra)
    rig = build_rig(spec, robot, [], push=False, walk=replace(robot.walk, step_x=step_x))
    x0, steps0 = None, 0
    try:
        for _ in range(round(seconds / rig.backend.dt)):
            obs = rig.loop.tick()
            if x0 is None and obs.t >= 2.0:
                x0, steps0 = float(obs.truth.com[0]), rig.gait.steps_taken
        x1, steps = float(rig.loop.obs.truth.com[0]), rig.gait.steps_taken - steps0
    finally:
        rig.close()
    return (x1 - x0) / max(steps, 1)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--records", type=Path, default=Path(__file__).resolve().parents[1] / "results")
    ap.add_argument("--n", type=int, default=16)
    args = ap.parse_args()

    from polaris_cli import __version__
    from polaris_cli.experiment import load_records
    from polaris_cli.push import robot_mass
    from polaris_cli.robot import load_robot

    robot = load_robot("polaris")
    recs = {}
    with tempfile.TemporaryDirectory() as tmp:
        for e in ENGINES:
            src = args.records / f"sim-to-sim-{e}-s10.jsonl.gz"
            dst = Path(tmp) / f"{e}.jsonl"
            with gzip.open(src, "rb") as f, dst.open("wb") as g:
                shutil.copyfileobj(f, g)
            recs[e] = load_records(dst)
    pb, mj = recs["pybullet"], recs["mujoco"]
    picked = [i for i in sorted(pb) if pb[i].spec.strategy == "open_loop" and pb[i].success
              and not mj[i].success and pb[i].spec.direction in ("front", "left")][: args.n]
    mean_j = float(np.mean([pb[i].impulse_ns for i in picked]))
    print(f"polaris {__version__}, concrete and turf, open_loop; {len(picked)} front/left pushes "
          f"only pybullet survives (mean {mean_j:.2f} N·s, J/m "
          f"{mean_j / robot_mass(robot):.3f} m/s)")
    from polaris_cli.trial import run_trial

    for label, engine, extra in VARIANTS:
        specs = [replace(pb[i].spec, backend=engine, options=(*pb[i].spec.options, *extra))
                 for i in picked]
        r = np.array([push_response(s, robot) for s in specs])
        won = sum(run_trial(s).success for s in specs)
        print(f"  {label:26s} CoM dv over the push {r[:, 0].mean():.3f} m/s; peak torso rate "
              f"{r[:, 1].mean():.2f} rad/s; max tilt in 0.5 s {r[:, 2].mean():.1f} deg; CoM "
              f"{r[:, 3].mean():.1f} cm from the feet's midpoint at +0.3 s; survived "
              f"{won}/{len(specs)}")
    print("walking forward, 2 cm steps commanded, CoM advance per step (2-10 s):")
    for name in ("polaris", str(Path(__file__).resolve().parents[1] / "tests" / "robots" / "kid")):
        row = ", ".join(f"{label} {100 * stride(name, engine, extra):.2f}"
                        for label, engine, extra in VARIANTS)
        print(f"  {load_robot(name).name}: {row} cm")
    print("unpushed walk, concrete, seeds 0-3, 2-8 s:")
    for e in ENGINES:
        r = np.array([walk_posture(e, s, robot) for s in range(4)])
        print(f"  {e:9s} torso pitch {r[:, 0].mean():+.2f} deg; CoM {r[:, 1].mean():+.2f} cm "
              f"ahead of the feet's midpoint; lateral sway sd {r[:, 2].mean():.2f} cm")


if __name__ == "__main__":
    main()
