"""Training cost of the residual DRL (``polaris train --strategy drl``): protocol success
against the training trials it was fitted on.

    python benchmarks/residual_cost.py --checkpoint DIR/drl.ckpt.json
        [--prefixes 0,250,500,1000] [--pushes 10] [--seed 2027] [--surface concrete,turf]
        [--workers 2] [--out runs/residual_cost.json]

Takes a finished (or partial) training checkpoint, refits the success net on the first
N training pushes' labelled trials for each N of ``--prefixes`` (N = 0: no model, the
analytic ``dcm_step`` plan), and scores each on the thesis protocol at a random gait
phase (``polaris eval``'s pushes, ``--pushes`` per cell, an evaluation seed training
never draws).  Prints, per prefix, training trials and the training wall time they
took (pro rata of the checkpoint's), and the success rate with its Wilson interval;
then the first prefix at or above 95% and 99%, or that none reached it.
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--checkpoint", required=True, type=Path)
    ap.add_argument("--prefixes", default="0,250,500,1000")
    ap.add_argument("--pushes", type=int, default=10)
    ap.add_argument("--seed", type=int, default=2027)
    ap.add_argument("--surface", default="concrete,turf")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", type=Path, default=Path("runs/residual_cost.json"))
    a = ap.parse_args()

    from polaris_cli import __version__
    from polaris_cli.executor import make_executor
    from polaris_cli.experiment import run_specs, thesis_protocol
    from polaris_cli.output import write_atomic
    from polaris_cli.push_learner import ResidualConfig, ResidualTrainer, write_model
    from polaris_cli.stats import wilson
    from polaris_cli.trial import run_trial

    doc = json.loads(a.checkpoint.read_text())
    cfg = ResidualConfig.from_json(doc["config"])
    state = doc["state"]
    surfaces = [s.strip() for s in a.surface.split(",") if s.strip()]
    rows_out = []
    tmp = Path(tempfile.mkdtemp(prefix="residual_cost_"))
    for n in (int(v) for v in a.prefixes.split(",")):
        rows = [r for r in state["rows"] if r[0] < n]
        trials = 2 * min(n, state["pushes"])
        if n == 0:
            strategy, policy = "dcm_step", None
        else:
            model = ResidualTrainer(cfg, tmp).model(rows)
            policy = str(write_model(tmp / f"drl-{n}.json", model, {"prefix_pushes": n}))
            strategy = "drl"
        specs = thesis_protocol([strategy], surfaces, a.pushes, a.seed, robot=cfg.robot,
                                backend=cfg.backend,
                                policy={"drl": policy} if policy else None)
        t0 = time.perf_counter()
        with make_executor(a.workers) as ex:
            results = run_specs(specs, run_trial, ex)
        ok = sum(r.success for r in results)
        rate = ok / len(results)
        lo, hi = wilson(ok, len(results))
        wall = state["wall_s"] * trials / max(1, state["trials"])
        rows_out.append({"prefix_pushes": n, "training_trials": trials,
                         "training_wall_s": wall, "success": ok, "n": len(results),
                         "rate": rate, "ci95": [lo, hi], "eval_wall_s": time.perf_counter() - t0})
        print(f"{n:5d} pushes ({trials:5d} trials, {wall:6.0f} s of training): {strategy} "
              f"{100 * rate:.1f}% [{100 * lo:.1f}, {100 * hi:.1f}] ({ok}/{len(results)})",
              flush=True)
    for target in (0.95, 0.99):
        hit = next((r for r in rows_out if r["rate"] >= target), None)
        print(f"to {100 * target:.0f}%: " + (f"{hit['training_trials']} trials, "
                                              f"{hit['training_wall_s']:.0f} s" if hit else
                                              "not reached"))
    meta = {"benchmark": "residual_cost", "version": __version__, "seed": a.seed,
            "backend": cfg.backend, "robot": cfg.robot, "surfaces": surfaces,
            "pushes_per_cell": a.pushes, "phase": "random", "checkpoint": str(a.checkpoint)}
    write_atomic(a.out, json.dumps({**meta, "rows": rows_out}, indent=1) + "\n")
    print(f"wrote {a.out}")


if __name__ == "__main__":
    main()
