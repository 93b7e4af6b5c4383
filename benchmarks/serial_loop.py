"""Serial backend on the emulated robot: 10 s control loop and the fault soak.

    python benchmarks/serial_loop.py                 # both protocols, 10 s, 100 faults/kind
    python benchmarks/serial_loop.py --protocol 1 --seconds 10 --injections 100 --json
    python benchmarks/serial_loop.py --seconds 60 --injections 0 --drop 0.02   # flaky bus
    python benchmarks/serial_loop.py --seconds 5 --injections 0 --vanish-at 2  # servo lost

The loop runs at robot.toml's rate (Polaris: 100 Hz) through the real dynamixel-sdk
against the pty-emulated bus (20 servos, 2 Mbit/s wire time modelled) and an emulated
MPU-6050 at 1 kHz; tick jitter is the lateness of each tick against its schedule, an
overrun is a tick that starts a whole period late.  The soak injects each fault kind
``--injections`` times (see polaris_cli/emulated/soak.py) and reports how each ended,
and how many goal positions outside robot.toml's limits reached the bus (must be 0).
``--drop`` / ``--corrupt`` / ``--late`` spoil that share of every status reply at random
during the loop (a flaky bus: the loop must not stop); ``--vanish-at S`` silences the last
servo S seconds in for good (the loop must stop, within 100 ms at 100 Hz).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from polaris_cli.emulated.soak import KINDS, control_loop, fault_soak  # noqa: E402
from polaris_cli.robot import load_robot  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--robot", default="polaris")
    ap.add_argument("--protocol", choices=["1", "2", "both"], default="both")
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--injections", type=int, default=100)
    ap.add_argument("--kinds", default=",".join(KINDS))
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--drop", type=float, default=0.0, help="share of replies lost")
    ap.add_argument("--corrupt", type=float, default=0.0, help="share of replies corrupted")
    ap.add_argument("--late", type=float, default=0.0, help="share of replies sent late")
    ap.add_argument("--vanish-at", type=float, default=None, help="s: a servo goes silent")
    ap.add_argument("--json", action="store_true", help="print one JSON document")
    args = ap.parse_args()
    robot = load_robot(args.robot)
    protos = [1.0, 2.0] if args.protocol == "both" else [float(args.protocol)]
    kinds = tuple(k for k in args.kinds.split(",") if k)
    doc: dict = {
        "robot": robot.name,
        "python": platform.python_version(),
        "cpus": os.cpu_count(),
        "runs": [],
    }
    for proto in protos:
        t = time.perf_counter()
        rates = {"drop": args.drop, "corrupt": args.corrupt, "late": args.late}
        loop = control_loop(robot, proto, args.seconds, seed=args.seed,
                            rates={k: v for k, v in rates.items() if v}, vanish_at_s=args.vanish_at)
        soak = None
        if args.injections:
            soak = fault_soak(robot, proto, args.injections, kinds, seed=args.seed)
        doc["runs"].append(
            {
                "protocol": proto,
                "loop": loop,
                "soak": soak,
                "wall_s": round(time.perf_counter() - t, 1),
            }
        )
        if not args.json:
            print(
                f"protocol {proto:g}: {loop['ticks']} ticks at {loop['rate_hz']:g} Hz in "
                f"{loop['seconds']:.2f} s; jitter median {loop['jitter_median_ms']:.3f} ms, "
                f"p99 {loop['jitter_p99_ms']:.3f} ms, max {loop['jitter_max_ms']:.3f} ms; "
                f"overruns {loop['overruns']}; bus I/O per tick median "
                f"{loop['io_median_ms']:.2f} ms, p99 {loop['io_p99_ms']:.2f} ms; stale reads "
                f"{loop['stale_reads']}; out-of-limit goals {loop['out_of_limit_goals']} of "
                f"{loop['goal_writes']}"
            )
            if loop["fault_rates"]:
                print(f"  random faults {loop['fault_rates']}: applied {loop['faults_applied']}")
            stop = loop["safety_stop"]
            after = loop["stop_after_vanish_ms"]
            print(
                f"  safety stop: {stop or 'none'}"
                + (f" at {loop['stopped_at_s']:.3f} s" if stop else "")
                + (f", {after:.1f} ms after the servo went silent" if after is not None else "")
            )
            if soak:
                print(
                    f"  fault soak ({soak['injections_per_kind']} per kind, "
                    f"{soak['seconds']:.1f} s): out-of-limit goals {soak['out_of_limit_goals']}"
                )
                for kind, r in soak["kinds"].items():
                    print(
                        f"    {kind:13s} injected {r['injected']:4d}  survived {r['survived']:4d}"
                        f"  torque-off {r['torque_off']:4d}  failed {r['failed']:4d}"
                    )
                    for m in r["messages"][:2] if r["failed"] else []:
                        print(f"      {m}")
    if args.json:
        print(json.dumps(doc, indent=2))
    bad = any(
        r["loop"]["out_of_limit_goals"]
        or (r["loop"]["safety_stop"] is not None) != (args.vanish_at is not None)
        or (
            r["soak"]
            and (
                r["soak"]["out_of_limit_goals"]
                or any(k["failed"] for k in r["soak"]["kinds"].values())
            )
        )
        for r in doc["runs"]
    )
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
