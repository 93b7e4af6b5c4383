"""Push recovery through real packets: `polaris push --backend serial` against serve-sim.

    python benchmarks/serial_push.py                       # 10 pushes per protocol, cmp
    python benchmarks/serial_push.py --n 20 --strategy dcm_step --dir back --dist 40 --json

Each push is one fresh `polaris serve-sim --catch` (the pybullet robot in real time behind
the emulated Dynamixel bus and MPU-6050) and one `polaris push --backend serial` whose
operator lines a scripted person follows (polaris_cli.emulated.operator): stand the robot
up, push it where told.  First one `calibrate-imu --backend serial` on the same bus
(short: 600 still readings, 8 s walks, ``--cal-pushes`` prompted pushes per side and
distance to fit the strength cuts on this IMU; 0 keeps the simulator's), as a user
would.  Reported per protocol: recoveries with the Wilson 95%
interval, how often the IMU's verdict matched the simulator's truth, the detected state.
The push meets the gait at whatever phase real time gives it, so runs do not repeat.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from polaris_cli import __version__  # noqa: E402
from polaris_cli.emulated.operator import SimSession, follow  # noqa: E402
from polaris_cli.stats import Rate  # noqa: E402


def calibrate(home: Path, surface: str, pushes: int) -> dict:
    out = home / "polaris" / f"imu_calibration.{surface}.json"
    with SimSession(["--protocol", "1", "--surface", surface]) as sim:
        res = follow(["calibrate-imu", "--backend", "serial", "--imu", "mpu6050", "--surface",
                      surface, "--samples", "600", "--pushes", str(pushes), "--walk-seconds",
                      "8", "--fp-seconds", "8", "--out", str(out), "--json", *sim.flags()],
                     sim, timeout_s=1800)
    if res.rc != 0:
        raise SystemExit(f"calibrate-imu failed: {res.stderr[-1000:]}")
    doc = json.loads(res.stdout)
    return {k: doc.get("pushes", {}).get(k) for k in ("n_total", "detected",
                                                     "direction_accuracy",
                                                     "strength_accuracy")}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=10, help="pushes per protocol")
    ap.add_argument("--protocol", choices=["1", "2", "both"], default="both")
    ap.add_argument("--strategy", default="cmp")
    ap.add_argument("--dir", default="front")
    ap.add_argument("--dist", default="40")
    ap.add_argument("--surface", default="concrete")
    ap.add_argument("--gait", default="feedback", help="feedback | thesis")
    ap.add_argument("--cal-pushes", type=int, default=3,
                    help="pushes per side x distance in the calibration on the bus (0: the "
                         "simulator's strength cuts)")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    protocols = ["1", "2"] if a.protocol == "both" else [a.protocol]
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="polaris-serial-push-") as tmp:
        home = Path(tmp)
        os.environ["POLARIS_HOME"] = str(home)
        cal = calibrate(home, a.surface, a.cal_pushes)
        rows = []
        for proto in protocols:
            for i in range(a.n):
                with SimSession(["--protocol", proto, "--surface", a.surface]) as sim:
                    res = follow(["push", "--backend", "serial", "--imu", "mpu6050",
                                  "--surface", a.surface, "--dir", a.dir, "--dist", a.dist,
                                  "--strategy", a.strategy, "--gait", a.gait, "--json",
                                  *sim.flags()], sim)
                    fell = any(e.get("event") == "fell" for e in sim.events)
                row = {"protocol": proto, "i": i, "rc": res.rc, "sim_fell": fell}
                if res.rc == 0:
                    doc = json.loads(res.stdout)
                    row.update(success=doc["success"], survived=doc["survived"],
                               detected=doc["detected"],
                               stopped=any("safety stop" in e["event"] for e in doc["timeline"]))
                else:
                    row.update(success=False, survived=None, detected=None,
                               error=res.stderr.strip().splitlines()[-1:])
                rows.append(row)
                if not a.json:
                    print(json.dumps(row), flush=True)
    summary = {}
    for proto in protocols:
        mine = [r for r in rows if r["protocol"] == proto]
        ok = sum(bool(r["success"]) for r in mine)
        agree = sum(r["survived"] is not None and r["survived"] == (not r["sim_fell"])
                    for r in mine)
        summary[proto] = {"recovered": Rate(ok, len(mine)).to_dict(),
                          "imu_agrees_with_truth": Rate(agree, len(mine)).to_dict(),
                          "safety_stops": sum(bool(r.get("stopped")) for r in mine),
                          "detected": sorted({str(r["detected"]) for r in mine})}
    doc = {"benchmark": "serial_push", "strategy": a.strategy, "gait": a.gait, "dir": a.dir,
           "dist_cm": float(a.dist), "surface": a.surface, "n_per_protocol": a.n,
           "backend": "serial against serve-sim (pybullet)", "robot": "polaris",
           "version": __version__, "python": platform.python_version(),
           "cpus": os.cpu_count(), "wall_s": time.perf_counter() - t0, "protocols": summary,
           "calibration": {"pushes_per_cell": a.cal_pushes, **cal},
           "runs": rows}
    if a.json:
        print(json.dumps(doc, indent=2))
    else:
        for proto, s in summary.items():
            r, g = s["recovered"], s["imu_agrees_with_truth"]
            print(f"protocol {proto}: recovered {r['successes']}/{r['n']} "
                  f"({100 * r['rate']:.0f}% [{100 * r['ci95_low']:.0f}, "
                  f"{100 * r['ci95_high']:.0f}]); IMU verdict = truth {g['successes']}/{g['n']}; "
                  f"safety stops {s['safety_stops']}; detected {', '.join(s['detected'])}")
        print(f"wall {doc['wall_s']:.0f} s, {a.strategy} {a.dir} {a.dist} cm on {a.surface}, "
              f"polaris {__version__}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
