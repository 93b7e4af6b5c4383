"""``polaris eval``: the thesis protocol (or a survival sweep) for several strategies."""

from __future__ import annotations

import math
import os
import time
from pathlib import Path
from typing import Any

import typer

from polaris_cli.commands.push import GAIT_HELP, check_gait
from polaris_cli.commands.robot import ROBOT_HELP
from polaris_cli.output import console, print_json


def _split(text: str) -> list[str]:
    return [s.strip() for s in text.split(",") if s.strip()]


def parse_policies(text: str | None) -> dict[str, str]:
    """``rl=path,drl=path`` -> {strategy: path}."""
    from polaris_cli.errors import ParameterError

    out: dict[str, str] = {}
    for item in _split(text or ""):
        name, sep, path = item.partition("=")
        if not sep or not name or not path:
            raise ParameterError(f"--policy '{item}': write STRATEGY=FILE, e.g. rl=rl.json")
        out[name] = path
    return out


def parse_impulses(text: str) -> list[float]:
    """``lo:hi:n`` (evenly spaced) or a comma list of impulses in N·s."""
    from polaris_cli.errors import ParameterError

    try:
        if ":" in text:
            lo, hi, n = text.split(":")
            vals = list(map(float, __import__("numpy").linspace(float(lo), float(hi), int(n))))
        else:
            vals = [float(v) for v in _split(text)]
    except ValueError:
        raise ParameterError(f"--impulses '{text}': write LO:HI:N or a comma list (N·s)") from None
    if not vals or any(not math.isfinite(v) or v < 0 for v in vals):
        raise ParameterError(f"--impulses '{text}': impulses must be >= 0 N·s")
    return vals


def run_eval(strategies: list[str], surfaces: list[str], pushes: int, seed: int, workers: int,
             out: Path, backend: str = "pybullet", robot: str = "polaris",
             policies: dict[str, str] | None = None, sweep: bool = False,
             impulses: list[float] | None = None, options: dict[str, Any] | None = None,
             any_angle: bool = False, random_phase: bool = False,
             quiet: bool = False) -> dict[str, Any]:
    """Run the protocol, write JSON, CSV and figures into ``out``; the summary dict."""
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    from polaris_cli import __version__
    from polaris_cli.errors import ParameterError
    from polaris_cli.executor import make_executor
    from polaris_cli.experiment import (
        provenance,
        run_specs,
        survival_curves,
        sweep_protocol,
        tabulate,
        thesis_protocol,
        write_results,
    )
    from polaris_cli.plugins import get_registry
    from polaris_cli.report import (
        bar_chart,
        comparison_chart,
        comparison_table,
        survival_chart,
        sweep_table,
        thesis_table,
    )
    from polaris_cli.robot import load_robot
    from polaris_cli.surfaces import load_surface
    from polaris_cli.trial import default_policy, run_trial

    reg = get_registry()
    if not strategies:
        raise ParameterError("--strategy: name at least one strategy")
    for s in strategies:
        reg.get("strategy", s)  # unknown names fail here, before any work
    surf_names = [load_surface(s).name for s in surfaces]
    reg.get("backend", backend)
    spec = load_robot(robot)
    pol = {s: default_policy(s, robot) for s in strategies}
    pol.update(policies or {})
    pol = {k: v for k, v in pol.items() if v}
    opts = tuple(sorted((options or {}).items()))
    if sweep:
        levels = impulses or parse_impulses("0.5:6.0:12")
        specs = [s for surf in surfaces for s in sweep_protocol(
            strategies, surf, levels, pushes, seed, robot, backend, policy=pol, options=opts,
            random_phase=random_phase)]
    else:
        specs = thesis_protocol(strategies, surfaces, pushes, seed, robot, backend,
                                policy=pol, options=opts, any_angle=any_angle,
                                random_phase=random_phase)
    executor = make_executor(workers)
    t0 = time.perf_counter()
    with Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                  TimeElapsedColumn(), TextColumn("{task.fields[rate]}"),
                  console=console, transient=True, disable=quiet) as bar:
        task = bar.add_task("pushes", total=len(specs), rate="")
        done = {"n": 0, "ok": 0}

        def tick(r: Any) -> None:
            done["n"] += 1
            done["ok"] += int(r.success)
            el = time.perf_counter() - t0
            bar.update(task, advance=1, rate=f"{done['n'] / el:.1f} pushes/s, "
                                              f"{100 * done['ok'] / done['n']:.0f}% ok so far")

        results = run_specs(specs, run_trial, executor, on_result=tick)
    wall = time.perf_counter() - t0
    labels = sorted({r.model_label for r in results})
    prov = provenance(robot=spec.name, backend=backend, model=labels, surfaces=surf_names,
                      seed=seed, pushes_per_cell=pushes, strategies=strategies,
                      policies=pol, options=dict(opts), any_angle=any_angle,
                      random_phase=random_phase, workers=workers,
                      wall_s=round(wall, 2), n_trials=len(results))
    caption_base = (f"seed {seed}, backend {backend}, robot {spec.name}, polaris {__version__}")
    out.mkdir(parents=True, exist_ok=True)
    figures: list[str] = []
    summary: dict[str, Any] = {"provenance": prov}
    if sweep:
        from polaris_cli.lipm import robot_bounds

        bounds = robot_bounds(spec).by_direction
        by_surface = []
        for surf in surf_names:
            curves = survival_curves([r for r in results if r.spec.surface == surf])
            by_surface.append({"surface": surf, "curves": [c.to_dict() for c in curves]})
            for d in sorted({c.direction for c in curves}):
                n = sum(r.n for c in curves if c.direction == d for r in c.rates)
                figures.append(str(survival_chart(
                    curves, d, bounds[d], out / f"sweep_{surf}_{d}.png",
                    f"n={n}, surface {surf}, {caption_base}")))
            if not quiet:
                console.print(f"[bold]{surf}[/bold]")
                console.print(sweep_table(curves, bounds))
        summary.update({"kind": "sweep", "bounds": bounds, "sweeps": by_surface})
        paths = write_results(out, "sweep", results, summary)
    else:
        tables = tabulate(results)
        for t in tables:
            figures.append(str(bar_chart(t, out / f"bars_{t.strategy}_{t.surface}.png",
                                         f"n={t.overall.n}, surface {t.surface}, {caption_base}")))
            if not quiet:
                console.print(thesis_table(t))
        figures.append(str(comparison_chart(tables, out / "comparison.png",
                                            f"n={pushes} per cell, {caption_base}")))
        if not quiet:
            console.print(comparison_table(tables))
        summary.update({"kind": "thesis_protocol", "tables": [t.to_dict() for t in tables]})
        paths = write_results(out, "eval", results, summary)
    summary["files"] = {k: str(v) for k, v in paths.items()} | {"figures": figures}
    if not quiet:
        console.print(f"{len(results)} pushes in {wall:.1f} s "
                      f"({len(results) / wall:.1f} pushes/s on {workers} worker(s)); "
                      f"results in {out}")
    return summary


def register(app: typer.Typer) -> None:
    @app.command("eval")
    def eval_cmd(
        strategy: str = typer.Option("open_loop,random,cmp", "--strategy",
                                     help="Comma-separated strategies."),
        surface: str = typer.Option("concrete,turf", "--surface",
                                    help="Comma-separated surfaces."),
        pushes: int = typer.Option(30, "--pushes",
                                   help="Pushes per cell (direction x distance, or per "
                                        "impulse level with --sweep)."),
        seed: int = typer.Option(0, "--seed", help="Seed of the protocol."),
        workers: int = typer.Option(os.cpu_count() or 1, "--workers",
                                    help="Worker processes."),
        out: Path = typer.Option(Path("runs/eval"), "--out", help="Output folder."),
        backend: str = typer.Option("pybullet", "--backend", help="pybullet | fake | ..."),
        robot: str = typer.Option("polaris", "--robot", help=ROBOT_HELP),
        policy: str | None = typer.Option(None, "--policy",
                                          help="Policies for learned strategies: "
                                               "rl=FILE,drl=FILE (default: last trained)."),
        sweep: bool = typer.Option(False, "--sweep",
                                   help="Survival curve per direction instead of the thesis "
                                        "grid: success against push impulse, J50/J90."),
        impulses: str = typer.Option("0.5:6.0:12", "--impulses",
                                     help="Sweep impulse levels, N·s: LO:HI:N or a list."),
        any_angle: bool = typer.Option(False, "--any-angle",
                                       help="Push from a uniformly random side (the table "
                                            "cell is the nearest named side)."),
        random_phase: bool = typer.Option(False, "--random-phase",
                                          help="Push at a random phase of the gait cycle."),
        latency_ms: float = typer.Option(0.0, "--latency-ms",
                                         help="Sensor latency added before the detector, ms."),
        randomize_world: bool = typer.Option(
            False, "--randomize-world",
            help="Per push: friction 0.5-1.25, soft contact, +-10% link masses, +-20% servo "
                 "torque (where the backend models them); values drawn are recorded."),
        detector: str = typer.Option("accel", "--detector", help="accel | velocity"),
        push_model: str = typer.Option("force", "--push-model",
                                       help="force (eqs. 3.27-3.32) | pendulum (a real 2 kg "
                                            "body on the rope, pybullet)"),
        gait: str = typer.Option("feedback", "--gait", help=GAIT_HELP),
        json_out: bool = typer.Option(False, "--json", help="Print one JSON document."),
    ) -> None:
        """Evaluate strategies on the thesis protocol (4 directions x 3 distances x N).

        Tables per strategy and surface, Wilson 95% intervals, bar charts, JSON and CSV.
        """
        from polaris_cli.errors import ParameterError

        if latency_ms < 0 or not math.isfinite(latency_ms):
            raise ParameterError(f"--latency-ms {latency_ms}: must be >= 0")
        if push_model not in ("force", "pendulum"):
            raise ParameterError(f"--push-model {push_model}: use force or pendulum")
        check_gait(gait)
        options: dict[str, Any] = {"detector": detector}
        if gait != "feedback":
            options["gait"] = gait
        if push_model != "force":
            options["push_model"] = push_model
        if latency_ms:
            options["latency_ms"] = latency_ms
        if randomize_world:
            options["world"] = "random"
        doc = run_eval(_split(strategy), _split(surface), pushes, seed, workers, out,
                       backend, robot, parse_policies(policy), sweep,
                       parse_impulses(impulses) if sweep else None, options=options,
                       any_angle=any_angle, random_phase=random_phase, quiet=json_out)
        if json_out:
            print_json(doc)
