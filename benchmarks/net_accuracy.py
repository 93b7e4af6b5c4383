"""Reward-net accuracy on real simulated outcomes: the thesis's settings vs our default.

    python benchmarks/net_accuracy.py [--checkpoint ~/.polaris/polaris/policies/drl.ckpt.json]
        [--nets thesis,default] [--out runs/net_accuracy.json]

Takes the trials a ``polaris train --strategy drl`` run labelled (its checkpoint's
log: every simulated push's action and outcome), trains the reward nets of §3.4.5.3
once per setting on exactly the same 80/20 split the training used, and prints the
held-out accuracy next to the majority class (predicting the commoner outcome), with
the wall time.  Nothing is simulated: only the nets are trained again.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from dataclasses import asdict, replace
from pathlib import Path

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")


def main() -> None:
    from polaris_cli.output import write_atomic
    from polaris_cli.paths import policy_path
    from polaris_cli.reward_net import DEFAULT_NET, THESIS_NET
    from polaris_cli.training import TrainConfig, Trainer
    from polaris_cli.training_drl import net_summary, train_nets

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--checkpoint", type=Path,
                    default=policy_path("polaris", "drl").with_suffix(".ckpt.json"))
    ap.add_argument("--nets", default="thesis,default")
    ap.add_argument("--out", type=Path, default=Path("runs/net_accuracy.json"))
    args = ap.parse_args()
    try:
        state = json.loads(args.checkpoint.expanduser().read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise SystemExit(f"--checkpoint {args.checkpoint}: {exc} (run `polaris train "
                         "--strategy drl` first, or give its .ckpt.json)") from None
    cfg = TrainConfig.from_json(state["config"])
    nets = {"thesis": THESIS_NET, "default": DEFAULT_NET}
    results = {}
    for name in [s.strip() for s in args.nets.split(",") if s.strip()]:
        if name not in nets:
            raise SystemExit(f"--nets {name!r}: choose from {', '.join(nets)}")
        tr = Trainer(replace(cfg, net=asdict(nets[name])), args.checkpoint.parent,
                     json.loads(json.dumps(state)))
        t = time.perf_counter()
        train_nets(tr)
        wall = time.perf_counter() - t
        s = net_summary(tr.state)
        results[name] = {"net": asdict(nets[name]), "held_out_trials": s["held_out_trials"],
                         "accuracy": s["accuracy"],
                         "majority_class_accuracy": s["majority_class_accuracy"],
                         "wall_s": round(wall, 1)}
        print(f"{name:8s} held-out accuracy {100 * s['accuracy']:.1f}% on "
              f"{s['held_out_trials']} trials (majority class "
              f"{100 * s['majority_class_accuracy']:.1f}%), nets trained in {wall:.0f} s",
              flush=True)
    write_atomic(args.out, json.dumps({"checkpoint": str(args.checkpoint),
                                       "train_seed": cfg.seed, "pushes": state["pushes"],
                                       "results": results}, indent=1) + "\n")
    print(f"results in {args.out}")


if __name__ == "__main__":
    main()
