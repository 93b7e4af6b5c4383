"""Why strong pushes are not recovered: the same plans with stronger or stiffer servos.

    python benchmarks/torque_limit.py [--scales 1,1.5,3] [--p-gains 1700,2550]
        [--phases 8] [--surface concrete]
        [--states front-strong,back-strong,left-strong,right-strong] [--policy FILE]
        [--workers 2]

A diagnostic, not a result about Polaris.  Two knobs, one at a time:

* torque: every servo's torque envelope (stall torque and the speed it falls off with)
  multiplied by each ``--scale`` (the randomised world's ``torque_scale``) with the
  position-loop stiffness held: the Position P Gain is divided by the same factor (the
  servo law's stiffness is stall torque x P), so only the most torque it can give grows,
  and the gait's sag feed-forward keeps the stiffness it had (trial option
  ``sag_p_gain``);
* stiffness: the Position P Gain set to each of ``--p-gains`` on every joint at the
  servos' own torque (the gait's sag feed-forward follows the gain).

Strong pushes (50 cm release) are repeated at ``--phases`` evenly spaced gait phases
with two reactions: the CMP table's plan for the true state (or, with ``--policy``, a
trained rl/drl policy's plan for the surface), handed to the gait 0.05 s after the push
as in training, and open loop (no reaction).  Phase 0 is the thesis protocol's push
instant.  If success rises with torque while the plan and the stiffness stay the same,
the servos' torque, not the choice of step, is what stops the recovery.
"""

from __future__ import annotations

import argparse
import os
from dataclasses import replace
from typing import Any

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")


def _one(item: tuple[Any, Any]) -> bool:
    from polaris_cli.trial import run_trial

    spec, plan = item
    return bool(run_trial(spec, forced_plan=plan).success if plan is not None
                else run_trial(spec).success)


def main() -> None:
    from polaris_cli import __version__
    from polaris_cli.cmp_table import table_first_foot
    from polaris_cli.executor import make_executor
    from polaris_cli.experiment import TrialSpec
    from polaris_cli.robot import load_robot
    from polaris_cli.stats import Rate
    from polaris_cli.types import State
    from polaris_plugins.cmp import TABLE, cmp_plan, load_table

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scales", default="1,1.5,3", help="torque envelope factors")
    ap.add_argument("--p-gains", default="1700,2550",
                    help="Position P Gains at the servos' own torque ('' for none)")
    ap.add_argument("--phases", type=int, default=8)
    ap.add_argument("--surface", default="concrete")
    ap.add_argument("--states", default="front-strong,back-strong,left-strong,right-strong")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--policy", default=None, help="an rl/drl policy JSON instead of cmp")
    args = ap.parse_args()
    robot, table, rule = load_robot("polaris"), load_table(), table_first_foot(TABLE)
    p_own = set(robot.position_gains()[0])
    if len(p_own) != 1:
        raise SystemExit("this benchmark holds stiffness with one P gain for every joint; "
                         f"robot {robot.name} has several ({sorted(p_own)})")
    p0 = p_own.pop()
    learned = None
    if args.policy:
        from polaris_cli.qlearning import load_policy
        from polaris_cli.surfaces import load_surface

        learned = load_policy(args.policy).plans_for(load_surface(args.surface).name)
    label = "policy" if learned else "cmp plan"
    scales = [float(s) for s in args.scales.split(",") if s.strip()]
    gains = [float(g) for g in args.p_gains.split(",") if g.strip()]
    states = [State.parse(s.strip()) for s in args.states.split(",") if s.strip()]
    n_servo = len(robot.joints)
    # (row label, trial options): torque with stiffness held, then stiffness alone
    # (the gait's sag feed-forward keeps assuming P0: the stiffness it compensates for)
    conds = [(f"torque x{sc:g}", (("p_gain", p0 / sc), ("sag_p_gain", p0),
                                  ("torque_scale", (sc,) * n_servo))) for sc in scales]
    conds += [(f"P {g:g}", (("p_gain", g),)) for g in gains]
    items, keys = [], []
    for cond, opts in conds:
        for st in states:
            plan = learned[st.name] if learned else cmp_plan(robot, table[st.name], st,
                                                              rule=rule)
            for k in range(args.phases):
                spec = TrialSpec("random", surface=args.surface,
                                 direction=st.direction.label, distance_m=st.strength.value,
                                 seed=args.seed + k, push_phase=k / args.phases, options=opts)
                items += [(spec, plan), (replace(spec, strategy="open_loop"), None)]
                keys += [(cond, st.name, label), (cond, st.name, "open loop")]
    wins: dict[tuple[str, str, str], int] = {}
    with make_executor(args.workers) as ex:
        for i, ok in ex.imap(_one, items):
            wins[keys[i]] = wins.get(keys[i], 0) + int(ok)
    print(f"strong pushes, {args.phases} phases each, pybullet, {args.surface}, polaris, "
          f"seed {args.seed}, polaris {__version__}"
          + (f", plans of {args.policy}" if learned else ""))
    print(f"servo P gain {p0:g} unless the row says; torque rows hold stiffness (P / x)")
    print(f"{'servos':>12} {'reaction':>10} " + " ".join(f"{s.name:>13}" for s in states)
          + "   all, Wilson 95%")
    for cond, _ in conds:
        for reaction in (label, "open loop"):
            row = [wins.get((cond, s.name, reaction), 0) for s in states]
            r = Rate(sum(row), args.phases * len(states))
            lo, hi = r.ci
            print(f"{cond:>12} {reaction:>10} "
                  + " ".join(f"{w:>10}/{args.phases:<2}" for w in row)
                  + f"   {100 * r.p:.0f}% [{100 * lo:.0f}, {100 * hi:.0f}]")


if __name__ == "__main__":
    main()
