"""Evaluation speed: pushes per second on one core, and one 360-push evaluation on 2 workers.

    python benchmarks/eval_speed.py [--strategy cmp] [--backend pybullet] [--pushes 30]

The 360-push evaluation is the thesis protocol for one strategy on one surface
(4 directions x 3 distances x 30).  Goal: <= 60 s on 2 workers.  Wall time depends on
the machine and on how many pushes end early in a fall, so the strategy is printed.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--strategy", default="cmp")
    ap.add_argument("--backend", default="pybullet")
    ap.add_argument("--surface", default="concrete")
    ap.add_argument("--pushes", type=int, default=30, help="per cell of the 360-push run")
    ap.add_argument("--single", type=int, default=24, help="pushes timed on one core")
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    os.environ.setdefault("OMP_NUM_THREADS", "1")

    from polaris_cli import __version__
    from polaris_cli.commands.eval import run_eval
    from polaris_cli.executor import SerialExecutor
    from polaris_cli.experiment import run_specs, thesis_protocol
    from polaris_cli.trial import run_trial

    specs = thesis_protocol([args.strategy], [args.surface], 2, seed=11,
                            backend=args.backend)[: args.single]
    run_trial(specs[0])  # warm-up: imports, URDF parse
    t0 = time.perf_counter()
    results = run_specs(specs, run_trial, SerialExecutor())
    one_core = len(results) / (time.perf_counter() - t0)
    print(f"polaris {__version__}, backend {args.backend}, surface {args.surface}, "
          f"strategy {args.strategy}")
    print(f"one core: {one_core:.2f} pushes/s over {len(results)} pushes "
          f"({sum(r.survived for r in results)} survived)")
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        doc = run_eval([args.strategy], [args.surface], args.pushes, seed=12,
                       workers=args.workers, out=Path(tmp), backend=args.backend, quiet=True)
        wall = time.perf_counter() - t0
    n = doc["provenance"]["n_trials"]
    print(f"{n}-push evaluation on {args.workers} workers: {wall:.1f} s wall "
          f"({n / wall:.2f} pushes/s; goal <= 60 s)")


if __name__ == "__main__":
    main()
