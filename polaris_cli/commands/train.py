"""``polaris train``: learn the rl / drl step-out policies (thesis §3.4.5) in simulation.

Writes ``<out>/<strategy>.json`` (the policy), ``<out>/<strategy>.ckpt.json`` (the
checkpoint, after every round) and ``<out>/<strategy>.curve.png``; ``--strategy drl``
also writes the RL stage's policy as ``<out>/rl.json``.  The default ``--out`` is the
robot's policy folder, where ``polaris push`` and ``polaris eval`` look first.  With
``--per-surface`` (preset fast) the policy holds a table per surface, and a trial plays
the table of the surface it declares.
"""

from __future__ import annotations

import os
import time
from dataclasses import asdict, replace
from pathlib import Path
from typing import Any

import typer

from polaris_cli.commands import options
from polaris_cli.commands.robot import ROBOT_HELP
from polaris_cli.errors import ParameterError
from polaris_cli.executor import make_executor
from polaris_cli.output import check_out_dir, console, print_json, write_atomic
from polaris_cli.paths import policy_path
from polaris_cli.plugins import get_registry
from polaris_cli.push_learner import ResidualTrainer, config_from
from polaris_cli.reward_net import NetConfig
from polaris_cli.robot import load_robot
from polaris_cli.surfaces import load_surface
from polaris_cli.training import Trainer, check_config, presets


def build_config(strategy: str, preset: str, overrides: dict[str, Any]) -> Any:
    """The preset with every flag the user gave (None = keep the preset's)."""

    ps = presets()
    if preset not in ps:
        raise ParameterError(f"--preset {preset!r}: choose one of {', '.join(ps)}")
    cfg = replace(ps[preset], strategy=strategy)
    q_keys = {"levels", "n_explore", "alpha", "gamma", "reward", "epsilon", "replay",
              "start_box", "early_stop"}
    q = {k: v for k, v in overrides.items() if k in q_keys and v is not None}
    net = {k[4:]: v for k, v in overrides.items() if k.startswith("net_") and v is not None}
    top = {k: v for k, v in overrides.items()
           if k not in q_keys and not k.startswith("net_") and v is not None}
    cfg = replace(cfg, q=replace(cfg.q, **q), **top)
    if "levels" in q:
        cfg = replace(cfg, drl_q=replace(cfg.drl_q, levels=q["levels"]))
    if net:
        cfg = replace(cfg, net=asdict(replace(_net_cfg(cfg.net), **net)))
    return check_config(cfg)


#: the flags the residual preset takes; every other one belongs to the table presets
RESIDUAL_FLAGS = ("robot", "backend", "budget", "seed", "surfaces")


def residual_config(strategy: str, overrides: dict[str, Any]) -> Any:
    """The residual learner's config, or exit 2 naming a flag it does not take."""

    if strategy != "drl":
        raise ParameterError(f"--preset residual trains drl only (a residual over dcm_step); "
                             f"for --strategy {strategy} choose --preset fast or thesis")
    extra = sorted(k for k, v in overrides.items() if v is not None and k not in RESIDUAL_FLAGS)
    if extra:
        flags = ", ".join("--" + k.replace("_", "-") for k in extra)
        raise ParameterError(f"{flags}: not a setting of --preset residual (drl's default); "
                             "they belong to --preset fast or thesis")
    return config_from({k: overrides.get(k) for k in RESIDUAL_FLAGS})


def run_residual(cfg: Any, out: Path, workers: int, resume: bool,
                 quiet: bool = False, executor_kind: str | None = None,
                 address: str | None = None) -> dict[str, Any]:
    """Train the residual drl model with a progress bar; print what it learned."""

    trainer = ResidualTrainer.resume(cfg, out) if resume else ResidualTrainer(cfg, out)

    def rate(tr: Any) -> tuple[int, str]:
        rows = tr.state["rows"]
        return tr.state["trials"], f"{100 * sum(r[3] for r in rows) / max(1, len(rows)):.0f}% " \
                                   "recovered"

    result = _run_with_bar(trainer, cfg, (workers, executor_kind, address), quiet,
                           "train drl (residual)", rate)
    if not quiet:
        net = result["net"]
        console.print(f"polaris train --strategy drl (residual over dcm_step): "
                      f"{result['pushes']} pushes, {result['trials']} trials "
                      f"({result['labelled_trials']} detected) in {result['wall_s']:.0f} s")
        if "accuracy" in net:
            console.print(f"success net on {net['held_out_trials']} held-out trials: accuracy "
                          f"{100 * net['accuracy']:.1f}% (majority class "
                          f"{100 * net['majority_class_accuracy']:.1f}%), Brier "
                          f"{net['brier']:.4f} (class prior {net['brier_prior']:.4f})")
        pr = result["pairs"]
        console.print(f"same push, dcm_step's plan vs another: only dcm_step recovered "
                      f"{pr['only_default']}, only the other {pr['only_other']}, both "
                      f"{pr['both']}, neither {pr['neither']}")
        for k, v in result["files"].items():
            console.print(f"{k}: {v}")
    return result


def _net_cfg(d: dict[str, Any]) -> Any:

    return NetConfig(**d)


def _run_with_bar(trainer: Any, cfg: Any, where: tuple[int, str | None, str | None],
                  quiet: bool, title: str, progress: Any) -> dict[str, Any]:
    """Check the backend and surface names, run ``trainer`` on the executor ``where``
    names (workers, --executor, --address) under a progress bar (``progress(trainer) ->
    (done, rate text)`` after each round), and close it however the run ends."""
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )


    get_registry().get("backend", cfg.backend)
    for s in cfg.surfaces:
        load_surface(s)
    executor = make_executor(*where)
    with executor, Progress(TextColumn("{task.description}"), BarColumn(bar_width=24),
                  MofNCompleteColumn(), TimeElapsedColumn(), TextColumn("eta"),
                  TimeRemainingColumn(), TextColumn("{task.fields[rate]}"),
                  console=console, transient=True, disable=quiet) as bar:
        done, text = progress(trainer)
        task = bar.add_task(title, total=cfg.budget, completed=done, rate=text)

        def on_round(tr: Any, *_: Any) -> None:
            done, text = progress(tr)
            bar.update(task, completed=done, rate=text)

        return trainer.run(executor, on_round=on_round)


def run_train(cfg: Any, out: Path, workers: int, resume: bool,
              quiet: bool = False, executor_kind: str | None = None,
              address: str | None = None) -> dict[str, Any]:

    trainer = Trainer.resume(cfg, out) if resume else Trainer(cfg, out)
    t0 = time.perf_counter()
    p0 = trainer.state["pushes"]

    def rate(tr: Trainer) -> tuple[int, str]:
        if tr.state["pushes"] == p0:
            return p0, f"first round: {sum(1 for _ in tr.learners)} models"
        el = time.perf_counter() - t0
        wins = sum(m.wins for m in tr.learners.values())
        tried = max(1, sum(m.pushes for m in tr.learners.values()))
        return tr.state["pushes"], (f"{(tr.state['pushes'] - p0) / max(el, 1e-9):.1f}/s, "
                                    f"{100 * wins / tried:.0f}% recovered")

    result = _run_with_bar(trainer, cfg, (workers, executor_kind, address), quiet,
                           f"train {cfg.strategy}", rate)
    if not quiet:
        from rich.table import Table

        t = Table(title=f"polaris train --strategy {cfg.strategy}: {result['pushes']} pushes "
                        f"in {result['wall_s']:.0f} s")
        for c in ("condition", "training pushes", "recovered", "plan: step 1 (levels)"):
            t.add_column(c)
        plans = trainer.rl_plans()
        for key, m in trainer.learners.items():
            t.add_row(key, str(m.pushes), f"{m.wins}", " ".join(map(str, plans[key][0])))
        console.print(t)
        net = result.get("net")
        if net:
            console.print(f"reward net: held-out accuracy {100 * net['accuracy']:.1f}% on "
                          f"{net['held_out_trials']} real trials (majority class "
                          f"{100 * net['majority_class_accuracy']:.1f}%)")
        for k, v in result["files"].items():
            console.print(f"{k}: {v}")
    return result


def protect_previous_run(folder: Path, strategy: str, force: bool,
                         writes_rl: bool = True) -> list[Path]:
    """Refuse (exit 2) to train over a policy or checkpoint of ``strategy`` in ``folder``
    unless ``force``; with it, copy each to FILE.bak first.  The default folder is the
    live policy folder that push and eval read, so a new run must not replace a good
    policy by accident."""

    names = [f"{strategy}.json", f"{strategy}.ckpt.json"] + (
        ["rl.json"] if strategy == "drl" and writes_rl else [])
    found = [folder / n for n in names if (folder / n).is_file()]
    if found and not force:
        raise ParameterError(f"--out {folder} holds {', '.join(p.name for p in found)} from an "
                             "earlier run: --resume to continue it, --force to start over "
                             "(each kept as FILE.bak), or another --out")
    return [write_atomic(p.with_name(p.name + ".bak"), p.read_bytes()) for p in found]


def register(app: typer.Typer) -> None:
    @app.command("train")
    def train_cmd(
        strategy: str = typer.Option("drl", "--strategy", help="rl | drl"),
        surface: str = typer.Option("concrete,turf", "--surface",
                                    help="Comma-separated surfaces pushes are drawn from."),
        robot: str = typer.Option("polaris", "--robot", help=ROBOT_HELP),
        backend: str = typer.Option("pybullet", "--backend", help="pybullet | fake | ..."),
        preset: str | None = typer.Option(None, "--preset",
                                          help="residual (drl's default: a success model "
                                               "over the push and corrections to dcm_step) | "
                                               "fast (rl's default: the 12-state table) | "
                                               "thesis (§3.4.5 as written)."),
        iterations: int | None = typer.Option(None, "--iterations",
                                              help="Iterations per model, both steps "
                                                   "(default: budget / models; thesis 10,000)."),
        budget: int | None = typer.Option(None, "--budget",
                                          help="Simulated pushes in all (preset fast: 3600, "
                                               "~11 min on 2 cores, pybullet)."),
        seed: int = typer.Option(0, "--seed", min=0, help="Training seed."),
        workers: int = typer.Option(os.cpu_count() or 1, "--workers",
                                    help="Worker processes (speed only, not results)."),
        executor: str | None = options.EXECUTOR,
        address: str | None = options.ADDRESS,
        out: Path | None = typer.Option(None, "--out",
                                        help="Folder (default: the robot's policy folder)."),
        resume: bool = typer.Option(False, "--resume", help="Continue from the checkpoint."),
        force: bool = typer.Option(False, "--force",
                                   help="Train into a folder that holds a policy or checkpoint "
                                        "of this strategy (each kept as FILE.bak)."),
        json_out: bool = typer.Option(False, "--json", help="Print one JSON document."),
        batch: int | None = typer.Option(None, "--batch", help="Proposals per model per round."),
        mirror: bool | None = typer.Option(None, "--mirror/--no-mirror",
                                           help="Learn right pushes, mirror for left."),
        per_surface: bool | None = typer.Option(None, "--per-surface/--one-model",
                                                help="A model per surface and push state "
                                                     "(fast) or one per push state (thesis)."),
        window: float | None = typer.Option(None, "--window", help="s judged after a push."),
        step1_share: float | None = typer.Option(None, "--step1-share",
                                                 help="Share of iterations for step 1."),
        levels: int | None = typer.Option(None, "--levels", help="Levels per parameter."),
        explore: int | None = typer.Option(None, "--explore",
                                           help="Random explorations per step (thesis 500)."),
        alpha: float | None = typer.Option(None, "--alpha", help="Learning rate (thesis 0.05)."),
        gamma: float | None = typer.Option(None, "--gamma", help="Discount in [0, 1]."),
        reward: float | None = typer.Option(None, "--reward", help="+/- reward (thesis 100)."),
        epsilon: float | None = typer.Option(None, "--epsilon", help="Random action rate."),
        replay: float | None = typer.Option(None, "--replay", help="Re-try the incumbent."),
        start_box: float | None = typer.Option(None, "--start-box",
                                               help="Exploration box, fraction of ranges "
                                                    "around the walk (thesis 1.0)."),
        early_stop: int | None = typer.Option(None, "--early-stop",
                                              help="Stop a step after N successes in a row "
                                                   "of its best action (0 = off)."),
        net_hidden: int | None = typer.Option(None, "--net-hidden", help="Hidden layers (20)."),
        net_width: int | None = typer.Option(None, "--net-width", help="Units per layer (18)."),
        net_activation: str | None = typer.Option(None, "--net-activation",
                                                  help="relu | sigmoid | tanh."),
        net_optimizer: str | None = typer.Option(None, "--net-optimizer", help="adam | sgd."),
        net_lr: float | None = typer.Option(None, "--net-lr", help="Thesis 0.1."),
        net_batch: int | None = typer.Option(None, "--net-batch", help="Thesis 20,000."),
        net_epochs: int | None = typer.Option(None, "--net-epochs", help="Thesis 10,000."),
        drl_iterations: int | None = typer.Option(None, "--drl-iterations",
                                                  help="Net-rewarded Q-learning iterations."),
        drl_threshold: float | None = typer.Option(None, "--drl-threshold",
                                                   help="p >= this is +reward (thesis 0.9)."),
        verify_share: float | None = typer.Option(None, "--verify-share",
                                                  help="Budget share re-testing DRL plans "
                                                       "(0 = thesis)."),
        verify_candidates: int | None = typer.Option(None, "--verify-candidates",
                                                     help="DRL plans re-tested per model."),
        phase: str | None = typer.Option(None, "--phase",
                                         help="random: training pushes released as `eval` "
                                              "releases them (preset fast) | fixed: at the "
                                              "thesis's one moment (preset thesis)."),
        first_foot: str | None = typer.Option(None, "--first-foot",
                                              help="Which foot steps first: lateral (side "
                                                   "hits: the foot the robot is pushed "
                                                   "toward; preset fast) | thesis (section "
                                                   "3.4.3's rule; preset thesis)."),
    ) -> None:
        """Train the rl or drl step-out policy by simulated pushes (thesis §3.4.5).

        Ctrl-C keeps the checkpoint of the last complete round; --resume with the
        same flags then ends with the same policy as an uninterrupted run.
        """

        surfaces = tuple(s.strip() for s in surface.split(",") if s.strip())
        overrides = {"robot": robot, "backend": backend, "iterations": iterations,
                     "budget": budget, "seed": seed, "surfaces": surfaces, "batch": batch,
                     "mirror": mirror, "per_surface": per_surface, "window": window,
                     "step1_share": step1_share, "first_foot": first_foot,
                     "levels": levels, "n_explore": explore, "alpha": alpha, "gamma": gamma,
                     "reward": reward, "epsilon": epsilon, "replay": replay,
                     "start_box": start_box, "early_stop": early_stop,
                     "net_hidden": net_hidden, "net_width": net_width,
                     "net_activation": net_activation, "net_optimizer": net_optimizer,
                     "net_lr": net_lr, "net_batch": net_batch, "net_epochs": net_epochs,
                     "drl_iterations": drl_iterations, "drl_threshold": drl_threshold,
                     "verify_share": verify_share, "verify_candidates": verify_candidates,
                     "phase": phase}
        if preset is None:
            preset = "residual" if strategy == "drl" else "fast"
        if preset == "residual":
            cfg = residual_config(strategy, overrides)
        else:
            cfg = build_config(strategy, preset, overrides)
        folder = out if out is not None else policy_path(load_robot(robot).name, strategy).parent
        check_out_dir(folder)
        if not resume:
            protect_previous_run(folder, strategy, force, writes_rl=preset != "residual")
        if preset == "residual":
            result = run_residual(cfg, folder, workers, resume, quiet=json_out,
                                  executor_kind=executor, address=address)
        else:
            result = run_train(cfg, folder, workers, resume, quiet=json_out,
                               executor_kind=executor, address=address)
        if json_out:
            print_json(result)
