"""Training cost: simulated pushes and wall time until the RL policy reaches a target
success on a held-out slice of the thesis protocol, thesis-faithful vs our defaults.

    python benchmarks/train_cost.py [--variants thesis,fast] [--max-pushes 1200]
        [--eval-every 300] [--eval-pushes 2] [--target 0.9] [--workers 2]
        [--time-limit 1500] [--out runs/train_cost.json]

Each variant trains ``polaris train --strategy rl`` settings (presets in
polaris_cli/training.py; ``thesis+box`` (one speed-up added to the thesis settings),
``fast-cmp`` (one removed from the defaults) and ``+mirror`` are ablations) with the
same training seed; every ``--eval-every`` training pushes the current policy is
written and evaluated (``--detection oracle``, the default: the plan of the true push
state at 0.05 s after the push, as in training, so that the figure measures learning
and not the push detector, which false-fires while walking today; ``--detection
detector``: the ordinary path, detector -> ``react`` -> gait) on the thesis grid,
concrete and turf, ``--eval-pushes`` per cell (4 x 3 x 2 surfaces x n), with an
evaluation seed training never uses.  It prints, per variant, the first checkpoint
at or above ``--target`` (pushes, training wall time) or that none reached it, and
every checkpoint's rate with its Wilson interval.  Evaluation pushes are not counted
as training pushes; their wall time is reported apart.  ``--time-limit`` stops a
variant's training (not the running evaluation) after that many wall seconds.

    python benchmarks/train_cost.py --score rl=FILE,drl=FILE --eval-pushes 10 --eval-seed 2027

scores finished policies the same way, without training (``cmp=-`` scores the CMP
table under the same detection).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import tempfile
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")


#: one speed-up each, as the ``fast`` preset sets it: ``thesis+box`` is the thesis
#: settings with only the smaller starting box, ``fast-box`` the defaults without it
SPEEDUPS = {
    "explore": ("q", "n_explore"),  # 16 random explorations per step instead of 500
    "box": ("q", "start_box"),  # explore 30% of each range around the walk first
    "nominal": ("q", "include_nominal"),  # try the unchanged walk early
    "cmp": ("q", "include_cmp"),  # try the CMP table's plan first (warm start)
    "stop": ("q", "early_stop"),  # a step is done after 12 wins in a row
    "widen": ("q", "widen"),  # no win in the box: explore the whole ranges
    "replay": ("q", "replay"),
    "batch": ("", "batch"),  # 4 proposals per model per round
    "share": ("", "step1_share"),
    "surface": ("", "per_surface"),  # a model per (surface, push state)
}


def variant_config(name: str, seed: int, backend: str, budget: int) -> Any:
    """``thesis``, ``fast``, ``fast-X`` (the defaults without speed-up X), ``thesis+X``
    (the thesis settings with only X), ``...+mirror`` (learn right, mirror to left)."""
    from polaris_cli.training import presets

    ps = presets()
    base, *adds = name.split("+")
    minus = base.split("-")
    if minus[0] not in ps:
        raise SystemExit(f"unknown preset {minus[0]!r} (thesis, fast)")
    cfg = replace(ps[minus[0]], strategy="rl", seed=seed, backend=backend, budget=budget)

    def take(cfg: Any, m: str, src: Any, sign: str) -> Any:
        if m == "mirror" and sign == "+":
            return replace(cfg, mirror=True)
        if m not in SPEEDUPS:
            raise SystemExit(f"unknown speed-up {sign}{m} ({', '.join(SPEEDUPS)}, +mirror)")
        part, field = SPEEDUPS[m]
        if part == "q":
            return replace(cfg, q=replace(cfg.q, **{field: getattr(src.q, field)}))
        return replace(cfg, **{field: getattr(src, field)})

    for m in minus[1:]:  # e.g. fast-cmp: the defaults without the CMP warm start
        cfg = take(cfg, m, ps["thesis"], "-")
    for m in adds:  # e.g. thesis+box: the thesis settings with the smaller box only
        cfg = take(cfg, m, ps["fast"], "+")
    return cfg


def evaluate(policy: Path, n: int, seed: int, backend: str, pool: Any,
             detection: str = "oracle", strategy: str = "rl") -> tuple[int, int]:
    """Successes on the thesis grid (concrete, turf, ``n`` per cell) with ``policy``.

    ``detector``: the ordinary path (detector -> react -> gait).  ``oracle``: the
    policy's plan for the *true* push state reaches the gait 0.05 s after the push,
    exactly as in training, so the figure measures what was learned, not the detector.
    """
    from polaris_cli.experiment import thesis_protocol
    from polaris_cli.qlearning import load_policy
    from polaris_cli.training import train_trial
    from polaris_cli.trial import WINDOW, run_trial

    specs = thesis_protocol([strategy], ["concrete", "turf"], n, seed, backend=backend,
                            policy={strategy: str(policy)} if strategy != "cmp" else None)
    if detection == "detector":
        ok = sum(int(r.success) for _, r in pool.imap(run_trial, specs))
        return ok, len(specs)
    if strategy == "cmp":  # the hand-tuned table, for comparison under the same detection
        from polaris_cli.qlearning import PUSH_STATES
        from polaris_cli.robot import load_robot
        from polaris_cli.types import State
        from polaris_plugins.cmp import cmp_plan, load_table

        robot, table = load_robot("polaris"), load_table()
        plans = {s: cmp_plan(robot, table[s], State.parse(s)) for s in PUSH_STATES}
    else:
        pol = load_policy(policy, strategy)
    names = {0.30: "light", 0.40: "medium", 0.50: "strong"}
    items = []
    for sp in specs:
        table = plans if strategy == "cmp" else pol.plans_for(sp.surface)
        plan = table[f"{sp.direction}-{names[round(sp.distance_m, 2)]}"]
        items.append((replace(sp, strategy="random", policy=None),
                      [p.to_array().tolist() for p in plan.steps], plan.first_foot,
                      WINDOW, 0.05))
    ok = sum(int(r) for _, r in pool.imap(train_trial, items))
    return ok, len(items)


def run_variant(name: str, args: argparse.Namespace) -> dict[str, Any]:
    from polaris_cli.executor import make_executor
    from polaris_cli.stats import Rate
    from polaris_cli.training import Trainer
    from polaris_cli.training_outputs import write_rl_policy

    cfg = variant_config(name, args.seed, args.backend, args.max_pushes)
    tmp = Path(tempfile.mkdtemp(prefix=f"train_cost_{name}_"))
    trainer = Trainer(cfg, tmp)
    pool = make_executor(args.workers)
    checkpoints: list[dict[str, Any]] = []
    state = {"next": args.eval_every, "train_wall": 0.0, "eval_wall": 0.0, "t0": time.time(),
             "stop": False}
    reached: dict[str, Any] | None = None

    def on_round(tr: Trainer, n: int, k: int) -> None:
        nonlocal reached
        if tr.state["pushes"] < state["next"] and tr.state["pushes"] < cfg.budget:
            if time.time() - state["t0"] - state["eval_wall"] > args.time_limit:
                state["stop"] = True
                raise KeyboardInterrupt
            return
        state["next"] += args.eval_every
        train_wall = time.time() - state["t0"] - state["eval_wall"]
        path = write_rl_policy(tr, tmp / "rl.json")
        t = time.time()
        ok, tot = evaluate(path, args.eval_pushes, args.eval_seed, args.backend, pool,
                           args.detection)
        state["eval_wall"] += time.time() - t
        r = Rate(ok, tot)
        cp = {"pushes": tr.state["pushes"], "train_wall_s": round(train_wall, 1),
              "success": r.to_dict()}
        checkpoints.append(cp)
        print(f"  {name}: {tr.state['pushes']} pushes, {train_wall:.0f} s: "
              f"{ok}/{tot} = {100 * ok / tot:.0f}%", flush=True)
        if reached is None and ok / tot >= args.target:
            reached = cp
            if not args.keep_going:
                state["stop"] = True
                raise KeyboardInterrupt
        if time.time() - state["t0"] - state["eval_wall"] > args.time_limit:
            state["stop"] = True
            raise KeyboardInterrupt

    from polaris_cli.training import TrainingInterrupted

    try:
        trainer.run(pool, on_round=on_round)
        if not checkpoints or checkpoints[-1]["pushes"] != trainer.state["pushes"]:
            state["next"] = 0  # training ended early (every model stopped): score the end
            with contextlib.suppress(KeyboardInterrupt):
                on_round(trainer, 0, 0)
    except TrainingInterrupted:
        pass
    finally:
        pool.close()
    return {"variant": name, "config": cfg.to_json(), "reached": reached,
            "target": args.target, "checkpoints": checkpoints,
            "train_pushes": trainer.state["pushes"],
            "train_wall_s": round(time.time() - state["t0"] - state["eval_wall"], 1),
            "eval_wall_s": round(state["eval_wall"], 1),
            "stopped_by": "target" if reached else "time limit" if state["stop"] else
                          "max pushes" if trainer.state["pushes"] >= cfg.budget else
                          "training done"}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--variants", default="thesis,fast")
    ap.add_argument("--max-pushes", type=int, default=1200)
    ap.add_argument("--eval-every", type=int, default=300)
    ap.add_argument("--eval-pushes", type=int, default=2, help="per cell and surface")
    ap.add_argument("--target", type=float, default=0.9)
    ap.add_argument("--seed", type=int, default=0, help="training seed")
    ap.add_argument("--eval-seed", type=int, default=9090)
    ap.add_argument("--backend", default="pybullet")
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--time-limit", type=float, default=1500.0,
                    help="training wall s per variant")
    ap.add_argument("--keep-going", action="store_true", help="train on after the target")
    ap.add_argument("--detection", choices=("oracle", "detector"), default="oracle",
                    help="how evaluation pushes reach the policy (see evaluate())")
    ap.add_argument("--score", default=None,
                    help="only score trained policies: STRATEGY=FILE,... (no training)")
    ap.add_argument("--out", type=Path, default=Path("runs/train_cost.json"))
    args = ap.parse_args()
    if args.score:
        from polaris_cli.executor import make_executor
        from polaris_cli.stats import Rate

        pool = make_executor(args.workers)
        scores = {}
        for item in args.score.split(","):
            strat, _, path = item.partition("=")
            t = time.time()
            ok, tot = evaluate(Path(path).expanduser(), args.eval_pushes, args.eval_seed,
                               args.backend, pool, args.detection, strat)
            r = Rate(ok, tot)
            lo, hi = r.ci
            scores[strat] = r.to_dict()
            print(f"{strat}: {ok}/{tot} = {100 * r.p:.1f}% [{100 * lo:.1f}, {100 * hi:.1f}] "
                  f"({args.detection} detection, seed {args.eval_seed}, {time.time() - t:.0f} s)",
                  flush=True)
        pool.close()
        from polaris_cli.output import write_atomic

        write_atomic(args.out, json.dumps({"args": {k: str(v) for k, v in vars(args).items()},
                                           "scores": scores}, indent=1) + "\n")
        return
    results = []
    for v in [s.strip() for s in args.variants.split(",") if s.strip()]:
        print(f"{v}:", flush=True)
        results.append(run_variant(v, args))
    from polaris_cli.output import write_atomic

    doc = {"args": {k: str(v) for k, v in vars(args).items()}, "results": results,
           "cpu": os.cpu_count()}
    write_atomic(args.out, json.dumps(doc, indent=1) + "\n")
    print(f"\n{'variant':<14}{'reached':>10}{'pushes':>9}{'train s':>9}{'last rate':>11}")
    for r in results:
        last = r["checkpoints"][-1]["success"] if r["checkpoints"] else None
        lr = f"{100 * last['rate']:.0f}%" if last else "-"
        if r["reached"]:
            print(f"{r['variant']:<14}{'yes':>10}{r['reached']['pushes']:>9}"
                  f"{r['reached']['train_wall_s']:>9.0f}{lr:>11}")
        else:
            print(f"{r['variant']:<14}{'no':>10}{r['train_pushes']:>9}{r['train_wall_s']:>9.0f}"
                  f"{lr:>11}   ({r['stopped_by']})")
    print(f"results in {args.out}")


if __name__ == "__main__":
    main()
