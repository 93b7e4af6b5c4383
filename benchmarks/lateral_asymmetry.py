"""Why hits on the left are survived less than hits on the right: the walk's start-up.

    python benchmarks/lateral_asymmetry.py [--strategy open_loop] [--phases 16]
        [--impulses 1.6,2.13,2.7] [--json]

One strategy (default open loop, no reaction), pybullet, concrete: a push on the left
and on the right side at ``--phases`` gait phases per impulse, under three conditions,
one knob at a time:

- ``as protocol``: the engine starts on the left foot and the push comes in the cycle
  after the first two steps (what ``polaris eval`` does);
- ``right foot first``: the same with the walk started on the right foot (the model is
  mirror symmetric, so the counts should swap if the walk's start is the cause);
- ``after 11 cycles``: left foot first, pushed after eleven two-step cycles (7 s), when
  the start-up wobble has died out.

Prints survivals per side and impulse (n = ``--phases`` each) for each condition.
"""

from __future__ import annotations

import argparse
import json
import os

CONDITIONS = {
    "as protocol": (),
    "right foot first": (("first_foot", "right"),),
    "after 11 cycles": (("push_after_cycles", 11),),
}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--strategy", default="open_loop")
    ap.add_argument("--phases", type=int, default=16)
    ap.add_argument("--impulses", default="1.6,2.13,2.7", help="N·s, comma list")
    ap.add_argument("--surface", default="concrete")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()

    from polaris_cli import __version__
    from polaris_cli.executor import make_executor
    from polaris_cli.experiment import TrialSpec, run_specs
    from polaris_cli.trial import run_trial

    impulses = [float(v) for v in args.impulses.split(",")]
    specs, keys = [], []
    for cond, opts in CONDITIONS.items():
        for side in ("left", "right"):
            for j in impulses:
                for k in range(args.phases):
                    specs.append(TrialSpec(args.strategy, surface=args.surface, direction=side,
                                           distance_m=None, impulse_ns=j,
                                           seed=args.seed + k, push_phase=k / args.phases,
                                           options=opts))
                    keys.append((cond, side, j))
    with make_executor(args.workers) as ex:
        results = run_specs(specs, run_trial, ex)
    table: dict[str, dict[str, list[int]]] = {}
    for (cond, side, j), r in zip(keys, results, strict=True):
        row = table.setdefault(cond, {}).setdefault(side, [0] * len(impulses))
        row[impulses.index(j)] += int(r.survived)
    doc = {"version": __version__, "strategy": args.strategy, "backend": "pybullet",
           "robot": "polaris", "surface": args.surface, "seed": args.seed, "phases": args.phases,
           "impulses_ns": impulses, "survived": table, "n_per_cell": args.phases}
    if args.json:
        print(json.dumps(doc, indent=2))
        return
    print(f"{args.strategy} survived of {args.phases} phases, impulses {impulses} N·s, "
          f"{args.surface}, pybullet, seed {args.seed}, polaris {__version__}")
    for cond, sides in table.items():
        print(f"{cond:<18} left {' / '.join(map(str, sides['left'])):<12} "
              f"right {' / '.join(map(str, sides['right']))}")


if __name__ == "__main__":
    main()
