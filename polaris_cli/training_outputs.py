"""What ``polaris train`` leaves behind: the policy files (data only, qlearning's
format), the learning curve, and the summary the command prints.  Read from a
:class:`~polaris_cli.training.Trainer`'s state; training.py drives the run.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

from polaris_cli import __version__
from polaris_cli.qlearning import mirror_foot, mirror_params, plan_entry, write_policy
from polaris_cli.report import _plt, _save
from polaris_cli.stepout import first_foot
from polaris_cli.surfaces import load_surface
from polaris_cli.training_drl import net_summary

if TYPE_CHECKING:
    from polaris_cli.training import Trainer


def policy_plans(tr: Trainer, actions: dict[str, tuple[tuple[int, ...], tuple[int, ...]]],
                 source: str) -> tuple[dict[str, dict[str, Any]],
                                       dict[str, dict[str, dict[str, Any]]]]:
    """All 12 push states, left pushes mirrored from right ones when learned so:
    the general plans and, for per-surface models, each surface's.  The general
    plans of per-surface training are the first surface's (``--surface`` order)."""

    by: dict[str | None, dict[str, dict[str, Any]]] = {}
    for key, (a1, a2) in actions.items():
        surface, state = tr.parts(key)
        src = f"{source}, {surface}" if surface else source
        plans = by.setdefault(surface, {})
        steps = (tr.grid.params(a1), tr.grid.params(a2))
        m = tr.learners[key]
        plans[state] = plan_entry(steps, first_foot(tr.push_state(key), tr.cfg.first_foot),
                                  src,
                                  levels=[list(a1), list(a2)], trained_pushes=m.pushes,
                                  trained_wins=m.wins)
        if tr.cfg.mirror and state.startswith("right-"):
            left = state.replace("right-", "left-")
            plans[left] = plan_entry(tuple(mirror_params(p) for p in steps),
                                     mirror_foot(plans[state]["first_foot"]),
                                     f"{src}, mirrored from {state}")
    if None in by:
        return by[None], {}
    # named as the trial names the declared ground (a surface file's own name)
    surfaces = {load_surface(g).name: by[g] for g in tr.cfg.surfaces}
    return by[tr.cfg.surfaces[0]], surfaces



def training_info(tr: Trainer) -> dict[str, Any]:
    """What a policy file records about the run that made it."""
    return {"config": tr.cfg.to_json(), "pushes": tr.state["pushes"],
            "rounds": tr.state["round"], "wall_s": round(tr.wall_s, 1),
            "polaris": __version__,
            "per_model": {k: {"pushes": m.pushes, "wins": m.wins}
                          for k, m in tr.learners.items()}}

def write_rl_policy(tr: Trainer, path: Path) -> Path:
    """The RL stage's plans and Q tables (``rl.json``; data only)."""
    tables = {k: tr.learners[k].table.to_json() for k in tr.keys}
    info = training_info(tr) | {"grid": {"levels": tr.grid.k,
                                            "lo": tr.grid.lo.tolist(),
                                            "hi": tr.grid.hi.tolist()}}
    plans, surfaces = policy_plans(tr, tr.rl_plans(), "q-learning")
    return write_policy(path, "rl", tr.robot.name, plans, info, tables,
                        surfaces=surfaces)

def write_drl_policy(tr: Trainer, path: Path) -> Path:
    """The verified DRL plans and the reward nets' weights (``drl.json``; data only)."""
    chosen = {k: (tuple(v[0]), tuple(v[1])) for k, v in tr.state["verify"]["chosen"].items()}
    info = training_info(tr) | {"net_accuracy": {k: v for k, v in net_summary(tr.state).items()
                                                    if k != "per_model"},
                                   "verify": tr.state["verify"].get("candidates", {})}
    net = {k: e for k, e in tr.state["net"].items()}
    plans, surfaces = policy_plans(tr, chosen, "drl")
    return write_policy(path, "drl", tr.robot.name, plans, info, net=net,
                        surfaces=surfaces)

def finish(tr: Trainer) -> dict[str, Any]:
    """The policy files, the learning curve and the run's summary for ``polaris train``."""
    files = {"checkpoint": str(tr.checkpoint_path)}
    rl_path = tr.out_dir / "rl.json"
    files["rl"] = str(write_rl_policy(tr, rl_path))
    if tr.cfg.strategy == "drl":
        files["drl"] = str(write_drl_policy(tr, tr.policy_path))
    try:
        files["curve"] = str(learning_curve(tr, tr.curve_path))
    except Exception as exc:  # noqa: BLE001 - a figure must not lose a trained policy
        files["curve_error"] = str(exc)
    info = training_info(tr)
    return {"strategy": tr.cfg.strategy, "files": files,
            "provenance": {k: v for k, v in info.items() if k != "per_model"},
            "pushes": tr.state["pushes"], "wall_s": round(tr.wall_s, 1),
            "pushes_per_s": round(tr.state["pushes"] / tr.wall_s, 2)
            if tr.wall_s > 0 else None,
            "curve": curve_points(tr.state["curve"]), "per_model": info["per_model"],
            "net": net_summary(tr.state) if tr.cfg.strategy == "drl" else None,
            "verify": tr.state["verify"].get("candidates")
            if tr.cfg.strategy == "drl" else None}

def curve_points(curve: list[list[int]], window: int = 200) -> list[dict[str, float]]:
    """Pushes so far -> success rate of the last ``window`` training pushes."""
    pts, hist = [], []
    for pushes, n, k in curve:
        hist.append((n, k))
        tot_n = tot_k = 0
        for nn, kk in reversed(hist):
            tot_n += nn
            tot_k += kk
            if tot_n >= window:
                break
        pts.append({"pushes": pushes, "success_recent": tot_k / max(1, tot_n)})
    return pts

def learning_curve(tr: Trainer, path: Path) -> Path:
    """The curve as a matplotlib figure (png)."""
    plt = _plt()
    pts = curve_points(tr.state["curve"])
    fig, ax = plt.subplots(figsize=(6.4, 3.6))
    ax.plot([p["pushes"] for p in pts], [100 * p["success_recent"] for p in pts], lw=1.5)
    ax.set_xlabel("training pushes")
    ax.set_ylabel("success of the last 200 training pushes (%)")
    ax.set_ylim(0, 100)
    ax.grid(alpha=0.3)
    ax.set_title(f"polaris train --strategy {tr.cfg.strategy}: seed {tr.cfg.seed}, "
                 f"{tr.cfg.backend}, {','.join(tr.cfg.surfaces)}", fontsize=9)
    return _save(fig, path)
