"""Sim-to-sim: every strategy's rates in pybullet and MuJoCo on the same pushes.

    python benchmarks/sim_to_sim.py [--strategies open_loop,cmp,dcm_step,rl,drl]
        [--pushes 30] [--seed 2029] [--sweep-pushes 8] [--workers 2] [--out runs/sim_to_sim]

For each engine: the thesis protocol (4 sides x 3 distances x ``--pushes``, concrete and
turf, pushes as an operator releases them: random phase, ±1 cm, ±2 cm) and the survival
sweep on concrete (0.5-6 N·s, 12 levels, ``--sweep-pushes`` per level and side).  Both
engines get the same pushes (same specs but the backend), so the table pairs them push
by push: "pb only" / "mj only" = pushes only that engine's robot recovered, exact
McNemar p; "differ" where p < 0.05.  J50/J90 (N·s) per side from the sweep.  Each engine
uses its own IMU calibration (``robots/polaris/imu_calibration[.mujoco][.turf].json``).
rl and drl play the session-9 policies in ``results/`` (trained in pybullet).

The runs go to ``--out/<engine>/`` with ``--resume``, so an interrupted run goes on
where it stopped; the table is written to ``--out/sim_to_sim.json``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
POLICIES = {"rl": ROOT / "results" / "policy-rl-table-s9.json",
            "drl": ROOT / "results" / "policy-drl-residual-s9.json"}
ENGINES = ("pybullet", "mujoco")


def _run(kind: str, engine: str, args: argparse.Namespace, strategies: list[str]) -> Path:
    from polaris_cli.commands.eval import parse_impulses, run_eval

    out = args.out / engine / kind
    pol = {s: str(p) for s, p in POLICIES.items() if s in strategies}
    t0 = time.perf_counter()
    if kind == "protocol":
        run_eval(strategies, ["concrete", "turf"], args.pushes, args.seed, args.workers, out,
                 backend=engine, policies=pol, resume=(out / "eval.jsonl").is_file(),
                 quiet=True)
    else:
        run_eval(strategies, ["concrete"], args.sweep_pushes, args.seed + 1, args.workers,
                 out, backend=engine, policies=pol, sweep=True,
                 impulses=parse_impulses("0.5:6.0:12"),
                 resume=(out / "sweep.jsonl").is_file(), quiet=True)
    print(f"  {engine} {kind}: {time.perf_counter() - t0:.0f} s", flush=True)
    return out


def _outcomes(folder: Path, name: str) -> dict[tuple[str, str], list[bool]]:
    """(strategy, surface) -> successes in protocol order."""
    from polaris_cli.experiment import load_records

    recs = load_records(folder / f"{name}.jsonl")
    out: dict[tuple[str, str], list[bool]] = {}
    for i in sorted(recs):
        r = recs[i]
        out.setdefault((r.spec.strategy, r.spec.surface), []).append(bool(r.success))
    return out


def _pct(k: int, n: int) -> str:
    from polaris_cli.stats import wilson

    lo, hi = wilson(k, n)
    return f"{100 * k / n:5.1f} [{100 * lo:4.1f}, {100 * hi:5.1f}]"


def _j(v: float) -> str:
    return "  -  " if v is None or not math.isfinite(v) else f"{v:4.2f}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--strategies", default="open_loop,cmp,dcm_step,rl,drl")
    ap.add_argument("--pushes", type=int, default=30)
    ap.add_argument("--sweep-pushes", type=int, default=8)
    ap.add_argument("--seed", type=int, default=2029)
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--out", type=Path, default=Path("runs/sim_to_sim"))
    ap.add_argument("--no-sweep", action="store_true", help="the protocol only")
    args = ap.parse_args()

    from polaris_cli import __version__
    from polaris_cli.output import write_atomic
    from polaris_cli.stats import mcnemar_exact

    strategies = [s for s in args.strategies.split(",") if s]
    kinds = ("protocol",) if args.no_sweep else ("protocol", "sweep")
    folders = {(e, k): _run(k, e, args, strategies) for e in ENGINES for k in kinds}
    doc: dict[str, Any] = {"version": __version__, "robot": "polaris", "seed": args.seed,
                           "pushes_per_cell": args.pushes, "phase": "random",
                           "policies": {s: str(p.relative_to(ROOT)) for s, p in
                                        POLICIES.items() if s in strategies},
                           "protocol": [], "sweep": []}
    pb, mj = (_outcomes(folders[(e, "protocol")], "eval") for e in ENGINES)
    print(f"\nthesis protocol, random phase, seed {args.seed}, n = {12 * args.pushes} per "
          f"strategy and surface, polaris {__version__}; % [Wilson 95%]")
    print(f"{'strategy':10s} {'surface':9s} {'pybullet':>20s} {'mujoco':>20s}  pb only  "
          f"mj only      p")
    for key in pb:
        a, b = pb[key], mj[key]
        only_pb = sum(x and not y for x, y in zip(a, b, strict=True))
        only_mj = sum(y and not x for x, y in zip(a, b, strict=True))
        p = mcnemar_exact(only_pb, only_mj)
        print(f"{key[0]:10s} {key[1]:9s} {_pct(sum(a), len(a)):>20s} {_pct(sum(b), len(b)):>20s}"
              f"  {only_pb:7d}  {only_mj:7d}  {p:5.3f}{'  differ' if p < 0.05 else ''}")
        doc["protocol"].append({"strategy": key[0], "surface": key[1], "n": len(a),
                                "pybullet": sum(a), "mujoco": sum(b), "only_pybullet": only_pb,
                                "only_mujoco": only_mj, "mcnemar_p": p})
    if not args.no_sweep:
        print(f"\nsweep, concrete, {args.sweep_pushes} pushes per level and side, seed "
              f"{args.seed + 1}: J50 / J90 (N·s), pybullet | mujoco")
        curves = {}
        for e in ENGINES:
            d = json.loads((folders[(e, "sweep")] / "sweep.json").read_text())
            for c in d["sweeps"][0]["curves"]:
                curves[(e, c["strategy"], c["direction"])] = (c["J50_ns"], c["J90_ns"])
        for s in strategies:
            cells = []
            for side in ("front", "back", "left", "right"):
                p5, p9 = curves.get(("pybullet", s, side), (None, None))
                m5, m9 = curves.get(("mujoco", s, side), (None, None))
                cells.append(f"{side} {_j(p5)}/{_j(p9)} | {_j(m5)}/{_j(m9)}")
                doc["sweep"].append({"strategy": s, "direction": side,
                                     "pybullet": {"J50_ns": p5, "J90_ns": p9},
                                     "mujoco": {"J50_ns": m5, "J90_ns": m9}})
            print(f"{s:10s} " + "   ".join(cells))
    write_atomic(args.out / "sim_to_sim.json", json.dumps(doc, indent=1) + "\n")
    print(f"\nwritten {args.out / 'sim_to_sim.json'}")


if __name__ == "__main__":
    main()
