"""Executor throughput: the same evaluation on the local pool and on Ray, 1 and 2 workers.

    python benchmarks/executor_speed.py [--strategy dcm_step] [--pushes 8] [--backend pybullet]

Runs the thesis protocol (one strategy, concrete, ``--pushes`` per cell, seed 41) with
``--executor local`` and ``--executor ray`` (a local Ray instance started for each run)
at 1 and 2 workers; prints wall time, pushes/s, and whether every trial's record equals
the local 2-worker run's (it must: seeds travel with the trials).  Then Ray's own
overhead: tasks/s for an empty task, the ceiling one driver sets on a cluster.  Ray's
start-up (a few seconds) is inside each Ray run's wall time, as a user meets it.
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path


def _records(folder: Path) -> list[dict]:
    rows = [json.loads(line) for line in (folder / "eval.jsonl").read_text().splitlines()]
    for r in rows:
        r.pop("replay")  # names the output folder
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--strategy", default="dcm_step")
    ap.add_argument("--backend", default="pybullet")
    ap.add_argument("--pushes", type=int, default=8, help="per cell (12 cells)")
    ap.add_argument("--runs", default="local:2,ray:2,local:1,ray:1",
                    help="EXECUTOR:WORKERS,... (the first is the reference)")
    args = ap.parse_args()
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    os.environ.pop("RAY_ADDRESS", None)

    from polaris_cli import __version__
    from polaris_cli.commands.eval import run_eval
    from polaris_cli.executor import RayExecutor

    print(f"polaris {__version__}, backend {args.backend}, concrete, strategy {args.strategy}, "
          f"{12 * args.pushes} pushes (seed 41), {os.cpu_count()} cores")
    ref = None
    with tempfile.TemporaryDirectory() as tmp:
        for k, run in enumerate(args.runs.split(",")):
            kind, _, w = run.partition(":")
            out = Path(tmp) / f"{k}"
            t0 = time.perf_counter()
            run_eval([args.strategy], ["concrete"], args.pushes, seed=41, workers=int(w),
                     out=out, backend=args.backend, quiet=True, executor_kind=kind)
            wall = time.perf_counter() - t0
            rows = _records(out)
            ref = rows if ref is None else ref
            ok = sum(r["success"] for r in rows)
            print(f"  --executor {kind:5s} --workers {w}: {wall:6.1f} s, "
                  f"{len(rows) / wall:5.2f} pushes/s, {ok}/{len(rows)} recovered, records "
                  f"{'identical' if rows == ref else 'DIFFERENT'} to the first run")
    with RayExecutor(2, task_s=0.0) as ex:
        list(ex.imap(abs, range(200)))  # warm the workers
        t0 = time.perf_counter()
        n = sum(1 for _ in ex.imap(abs, range(2000)))
        rate = n / (time.perf_counter() - t0)
    print(f"ray overhead: {rate:.0f} empty tasks/s through one driver (2 workers)")


if __name__ == "__main__":
    main()
