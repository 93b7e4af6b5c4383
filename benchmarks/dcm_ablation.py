"""What each part of DCM stepping buys: timing adaptation, aiming where the DCM will be,
the ankle strategy, and stepping 15% short of the DCM target.

    python benchmarks/dcm_ablation.py [--surface turf] [--sides front,back,left]
        [--impulses 1.6,2.13,2.7] [--phases 12] [--workers 2] [--json]

dcm_step's planner (plugins/dcm_step) with four knobs, one at a time: ``adapt_timing``
(the touchdown re-timed, or left where the walk has it), ``predict`` (the foot aimed
at the DCM the LIPM predicts at touchdown, ``ξ_T = p + (ξ − p) e^{ωT}``, or at the DCM
as it is now), ``ankle`` (for 0.15 s after detection the stance foot's CoP moved to
the sole's edge toward the DCM, or left under the ankle), and ``overstep`` (0.85 of
the way from the nominal foothold to the DCM target, or all of it).  Six variants on
the same pushes: pybullet, force pulses of ``--impulses`` N·s on each of ``--sides`` at
``--phases`` evenly spaced gait phases (seeds 1..phases).  ``dcm_step`` is all four;
``capture_point`` none of them.  Prints survivals per side and impulse (n =
``--phases`` each) and the total.
"""

from __future__ import annotations

import argparse
import json
import os

#: DcmStep knobs per variant (the rest its defaults: ankle 0.15 s, overstep 0.85)
VARIANTS: dict[str, dict[str, float | bool]] = {
    "dcm_step": {},
    "aimed at the target": {"overstep": 1.0},
    "no ankle": {"ankle": 0.0},
    "no ankle, timing, aim now": {"ankle": 0.0, "predict": False},
    "no ankle, walk's timing, aim ahead": {"ankle": 0.0, "adapt_timing": False},
    "capture_point": {"ankle": 0.0, "adapt_timing": False, "predict": False, "overstep": 1.0},
}


def trial(item: tuple) -> bool:
    """Worker: one push with one variant of the planner (top-level: picklable)."""
    from polaris_cli.trial import run_trial
    from polaris_plugins.dcm_step import DcmStep

    spec, knobs = item
    strategy = DcmStep(**knobs)
    return bool(run_trial(spec, strategy=strategy).success)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--surface", default="turf")
    ap.add_argument("--sides", default="front,back,left")
    ap.add_argument("--impulses", default="1.6,2.13,2.7", help="N·s, comma list")
    ap.add_argument("--phases", type=int, default=12)
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()

    from polaris_cli import __version__
    from polaris_cli.executor import make_executor
    from polaris_cli.experiment import TrialSpec

    sides = [s.strip() for s in args.sides.split(",") if s.strip()]
    impulses = [float(v) for v in args.impulses.split(",")]
    items, keys = [], []
    for name, knobs in VARIANTS.items():
        for side in sides:
            for j in impulses:
                for k in range(args.phases):
                    spec = TrialSpec("dcm_step", surface=args.surface, direction=side,
                                     distance_m=None, impulse_ns=j, seed=1 + k,
                                     push_phase=k / args.phases)
                    items.append((spec, knobs))
                    keys.append((name, side, j))
    won: dict[tuple, int] = dict.fromkeys(keys, 0)
    with make_executor(args.workers) as ex:
        for i, ok in ex.imap(trial, items):
            won[keys[i]] += int(ok)
    table = {name: {side: [won[(name, side, j)] for j in impulses] for side in sides}
             for name in VARIANTS}
    if args.json:
        print(json.dumps({"benchmark": "dcm_ablation", "backend": "pybullet",
                          "surface": args.surface, "robot": "polaris", "phases": args.phases,
                          "impulses_ns": impulses, "variants": VARIANTS,
                          "survived": table, "version": __version__}, indent=2))
        return
    print(f"DCM stepping ablation: pybullet, {args.surface}, polaris {__version__}, force "
          f"pulses {', '.join(f'{j:g}' for j in impulses)} N·s, {args.phases} gait phases "
          f"(seeds 1-{args.phases}) per cell; survived of {args.phases}")
    for name in VARIANTS:
        row = "  ".join(f"{side} " + " / ".join(str(v) for v in table[name][side])
                        for side in sides)
        total = sum(sum(v) for v in table[name].values())
        print(f"{name:>34}: {row}   total {total}")


if __name__ == "__main__":
    main()
