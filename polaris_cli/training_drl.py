"""The DRL stages of ``polaris train --strategy drl`` (thesis §3.4.5): a reward network
per (model, step) fitted to the RL stage's labelled trials (``net``), then Q-learning
from scratch with the network as the reward and the best plans re-tested with real
pushes (``verify``).  The stage driver, checkpoints and the RL stage are training.py's.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np

from polaris_cli import reward_net as netmod
from polaris_cli.qlearning import Grid, iteration_rng, q_learn_offline
from polaris_cli.stats import wilson

if TYPE_CHECKING:
    from polaris_cli.training import Trainer


def dataset(tr: Trainer, key: str, row: int) -> tuple[np.ndarray, np.ndarray]:
    rows = [e for e in tr.state["log"][key] if row == 0 or e[0] == 1]
    x = np.array([tr.grid.normalised(e[1] if row == 0 else e[2]) for e in rows])
    y = np.array([e[3] for e in rows], dtype=float)
    return x.reshape(-1, 9), y

def train_nets(tr: Trainer) -> None:
    """Stage ``net``: the reward network per (model, step) on that model's trials, a
    deterministic share held out to measure accuracy on real outcomes."""
    cfg = netmod.NetConfig(**tr.cfg.net)
    nets: dict[str, Any] = {}
    timing: dict[str, float] = {}  # not in the policy: wall time differs run to run
    for k in tr.keys:
        m = tr.learners[k]
        for row in (0, 1):
            x, y = dataset(tr, k, row)
            rng = iteration_rng(tr.cfg.seed, m.index, row, 0, 7)
            test = rng.random(len(y)) < tr.cfg.holdout
            xtr, ytr, xte, yte = x[~test], y[~test], x[test], y[test]
            entry: dict[str, Any] = {"n_train": int(len(ytr)), "n_test": int(len(yte)),
                                     "train_pos": int(ytr.sum())}
            if len(ytr) == 0 or ytr.min() == ytr.max():
                # one class only: the net would learn a constant; store the prior
                entry["constant"] = float(ytr.mean()) if len(ytr) else 0.0
                p_te = np.full(len(yte), entry["constant"])
            else:
                t0 = time.perf_counter()
                net, losses = netmod.train(xtr, ytr, cfg, tr.cfg.seed * 1000 + m.index
                                           * 10 + row)
                entry["weights"] = netmod.weights_to_json(net, cfg)
                entry["final_loss"] = losses[-1] if losses else None
                timing[f"{k}/{row}"] = round(time.perf_counter() - t0, 2)
                p_te = netmod.forward_np(entry["weights"], xte) if len(yte) else np.zeros(0)
                p_tr = netmod.forward_np(entry["weights"], xtr)
                entry["train_accuracy"] = float(((p_tr >= 0.5) == (ytr > 0.5)).mean())
            if len(yte):
                entry["test_accuracy"] = float(((p_te >= 0.5) == (yte > 0.5)).mean())
                prior = float(ytr.mean()) if len(ytr) else 0.0
                entry["test_majority_accuracy"] = float(((prior >= 0.5) == (yte > 0.5))
                                                        .mean())
                entry["test_pos"] = int(yte.sum())
            nets[f"{k}/{row}"] = entry
    tr.state["net"] = nets
    tr.state["net_train_s"] = timing

def net_summary(state: dict[str, Any]) -> dict[str, Any]:
    """Held-out accuracy of the nets beside the majority class's, over all models."""
    nets = state.get("net") or {}
    n = sum(e.get("n_test", 0) for e in nets.values())
    if not n:
        return {}
    acc = sum(e.get("test_accuracy", 0) * e.get("n_test", 0) for e in nets.values()) / n
    maj = sum(e.get("test_majority_accuracy", 0) * e.get("n_test", 0)
              for e in nets.values()) / n
    return {"held_out_trials": n, "accuracy": acc, "majority_class_accuracy": maj,
            "per_model": {k: {kk: v for kk, v in e.items() if kk != "weights"}
                          for k, e in nets.items()}}

def success_model(tr: Trainer, key: str, row: int) -> Callable[[tuple[int, ...]], float]:
    e = tr.state["net"][f"{key}/{row}"]
    cache: dict[tuple[int, ...], float] = {}

    def p(a: tuple[int, ...]) -> float:
        if a not in cache:
            cache[a] = (e["constant"] if "constant" in e else float(
                netmod.forward_np(e["weights"], tr.grid.normalised(a)[None])[0]))
        return cache[a]

    return p

def drl_candidates(tr: Trainer) -> dict[str, list[tuple[tuple[int, ...], tuple[int, ...]]]]:
    """Per model: net-rewarded Q-learning from scratch; ranked two-step plans."""
    # the same levels as the RL grid (the nets read those), the DRL's own start box
    drl_grid = Grid.for_robot(tr.robot, tr.cfg.q.levels, tr.cfg.drl_q.start_box)
    out = {}
    for k in tr.keys:
        m = tr.learners[k]
        rows = []
        for row in (0, 1):
            p = success_model(tr, k, row)
            t = q_learn_offline(lambda a, p=p: p(a) >= tr.cfg.drl_threshold, drl_grid,
                                tr.cfg.drl_q, tr.cfg.drl_iterations, tr.cfg.seed,
                                m.index, row)
            order = sorted((j for j in range(len(t.actions)) if t.visits[0][j]),
                           key=lambda j: (-t.q[0][j], -t.visits[0][j], j))
            rows.append([t.actions[j] for j in order])
        seconds = rows[1][:1] or [tuple(int(v) for v in tr.grid.nominal)]
        firsts = rows[0][:max(1, tr.cfg.verify_candidates)] or [seconds[0]]
        out[k] = [(a, seconds[0]) for a in firsts]
    return out

def verify(tr: Trainer, executor: Any, on_round: Any) -> None:
    """Stage ``verify``: the nets' candidates and the RL plan re-tested with real pushes;
    per model the plan with the highest Wilson lower bound is kept."""
    cands = drl_candidates(tr)
    rl = tr.rl_plans()
    v = tr.state["verify"]
    if tr.cfg.verify_share <= 0:
        v["chosen"] = {k: [list(c[0][0]), list(c[0][1])] for k, c in cands.items()}
        return
    plans = {k: c + [rl[k]] for k, c in cands.items()}
    n_plans = sum(len(c) for c in plans.values())
    per = max(1, (tr.cfg.budget - tr.state["pushes"]) // max(1, n_plans))
    items, where = [], []
    for k in tr.keys:
        for ci, (a1, a2) in enumerate(plans[k]):
            for i in range(per):
                items.append(tr.item(k, 2 + ci, i, a1, a2, stream=1))
                where.append((k, ci))
    outcomes = tr.run_items(executor, items) if items else []
    wins: dict[tuple[str, int], int] = {}
    for w, ok in zip(where, outcomes, strict=True):
        wins[w] = wins.get(w, 0) + int(ok)
    tr.state["pushes"] += len(items)
    tr.state["curve"].append([tr.state["pushes"], len(items), int(sum(outcomes))])
    chosen, table = {}, {}
    for k in tr.keys:
        scored = [(wilson(wins.get((k, ci), 0), per)[0], -ci, ci)
                  for ci in range(len(plans[k]))]
        best = max(scored)[2]
        chosen[k] = [list(plans[k][best][0]), list(plans[k][best][1])]
        table[k] = [{"plan": [list(a) for a in plans[k][ci]], "wins": wins.get((k, ci), 0),
                     "n": per, "source": "rl" if ci == len(plans[k]) - 1 else f"net#{ci}"}
                    for ci in range(len(plans[k]))]
    v["chosen"], v["candidates"] = chosen, table
    if on_round:
        on_round(tr, len(items), int(sum(outcomes)))
