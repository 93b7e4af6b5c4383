"""``polaris tune-cmp``: search the CMP table's step changes in simulation.

Thin: parses, runs :func:`polaris_plugins.cmp.tune.tune` on the executor, writes the
table (TOML, atomically) where ``polaris push`` / ``polaris eval --strategy cmp`` look
first (the robot's policy folder, as ``polaris train`` does), and prints the score.
The cmp plugin contributes it through the ``polaris_register_commands`` hook, so the
core's command line does not import the plugin.
"""

from __future__ import annotations

import math
import os
import time
from pathlib import Path
from typing import Any

import typer

from polaris_cli.commands import options
from polaris_cli.commands.robot import ROBOT_HELP
from polaris_cli.output import console, print_json


def run_tune(cfg: Any, out: Path, workers: int, quiet: bool = False,
             executor_kind: str | None = None, address: str | None = None) -> dict[str, Any]:
    """Tune, write ``out``; the summary dict."""
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    from polaris_cli import __version__
    from polaris_cli.cmp_table import load_table
    from polaris_cli.executor import make_executor
    from polaris_cli.output import write_atomic
    from polaris_cli.plugins import get_registry
    from polaris_cli.robot import load_robot
    from polaris_cli.surfaces import load_surface
    from polaris_plugins.cmp.tune import HAND_TABLE, table_toml, tune

    cfg.check()
    robot = load_robot(cfg.robot)
    get_registry().get("backend", cfg.backend)
    for s in cfg.surfaces:
        load_surface(s)
    start = load_table(HAND_TABLE if cfg.start == "hand.toml" else Path(cfg.start))
    total = cfg.total_pushes(robot)
    t0 = time.perf_counter()
    with make_executor(workers, executor_kind, address) as pool, Progress(
            TextColumn("tune cmp"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
            console=console, transient=True, disable=quiet) as bar:
        task = bar.add_task("tune", total=total)
        result = tune(cfg, pool, start, on_progress=lambda n: bar.update(task, completed=n))
    wall = time.perf_counter() - t0
    text = table_toml(cfg, result, __version__)
    write_atomic(out, text)
    load_table(out)  # what we wrote must read back
    n = cfg.pushes * len(result.score)
    summary = {"table": str(out), "pushes_simulated": result.pushes, "wall_s": round(wall, 1),
               "score": sum(result.score.values()), "start_score":
               sum(result.start_score.values()), "walk_on_score":
               sum(result.walk_on_score.values()), "of": n, "per_state": {
                   k: {"recovered": result.score[k], "start": result.start_score[k],
                       "walk_on": result.walk_on_score[k], "of": cfg.pushes,
                       "knobs": result.knobs[k]} for k in result.score},
               "history": result.history, "config": vars(cfg) | {"surfaces": list(cfg.surfaces)},
               "version": __version__}
    if not quiet:
        from rich.table import Table

        t = Table(title=f"polaris tune-cmp: {result.pushes} pushes in {wall:.0f} s "
                        f"(tuning pushes, optimistic: judge with polaris eval)")
        for c in ("state", "start", "walk on", "tuned", "step (cm)", "pace (s)", "lean",
                  "step 2 share"):
            t.add_column(c)
        for k, kn in result.knobs.items():
            lean = (f"{math.degrees(kn['lean']):.1f}°" if k.startswith(("front", "back"))
                    else f"{kn['lean'] * 100:.2f} cm")
            t.add_row(k, f"{result.start_score[k]}/{cfg.pushes}",
                      f"{result.walk_on_score[k]}/{cfg.pushes}",
                      f"{result.score[k]}/{cfg.pushes}", f"{kn['step'] * 100:.1f}",
                      f"{kn['pace']:+.3f}", lean, f"{kn['step2']:.1f}")
        console.print(t)
        console.print(f"recovered {summary['score']}/{n} tuning pushes (start table "
                      f"{summary['start_score']}/{n}, walking on {summary['walk_on_score']}/"
                      f"{n}); table: {out}")
    return summary


def register(app: typer.Typer) -> None:
    @app.command("tune-cmp")
    def tune_cmp_cmd(
        surface: str = typer.Option("concrete,turf", "--surface",
                                    help="Comma-separated surfaces the pushes alternate over."),
        robot: str = typer.Option("polaris", "--robot", help=ROBOT_HELP),
        backend: str = typer.Option("pybullet", "--backend", help="pybullet | fake | ..."),
        pushes: int = typer.Option(6, "--pushes", help="Pushes per candidate and state."),
        passes: int = typer.Option(2, "--passes", help="Passes over the four knobs."),
        seed: int = typer.Option(0, "--seed", min=0, help="Seed of the tuning pushes."),
        fixed_phase: bool = typer.Option(False, "--fixed-phase",
                                         help="Push right after two steps (the thesis's "
                                              "instant) instead of at random phases."),
        start: Path | None = typer.Option(None, "--start",
                                          help="Starting table (default: the plugin's "
                                               "hand.toml)."),
        workers: int = typer.Option(os.cpu_count() or 1, "--workers",
                                    help="Worker processes (speed only, not results)."),
        executor: str | None = options.EXECUTOR,
        address: str | None = options.ADDRESS,
        out: Path | None = typer.Option(None, "--out", help="Table file to write (default: "
                                        "the robot's policy folder, cmp.toml)."),
        first_foot: str = typer.Option("lateral", "--first-foot",
                                       help="Which foot steps first: lateral (side hits: "
                                            "the foot the robot is pushed toward) or thesis "
                                            "(section 3.4.3's rule)."),
        json_out: bool = typer.Option(False, "--json", help="Print one JSON document."),
    ) -> None:
        """Tune the CMP table (state -> step changes) by simulated pushes.

        A coordinate search over step length, pace, lean and second step per push
        state, from the hand-written table (plugins/cmp/README.md).  polaris push and
        polaris eval --strategy cmp use the table written to the default --out.
        """
        from polaris_cli.errors import ParameterError
        from polaris_cli.output import check_out_file
        from polaris_cli.paths import policy_path
        from polaris_cli.robot import load_robot
        from polaris_plugins.cmp.tune import TuneConfig

        if start is not None and not start.is_file():
            raise ParameterError(f"--start {start}: no such file; give a CMP table TOML")
        spec = load_robot(robot)
        surfaces = tuple(s.strip() for s in surface.split(",") if s.strip())
        cfg = TuneConfig(robot=robot, backend=backend, surfaces=surfaces, pushes=pushes,
                         passes=passes, seed=seed, random_phase=not fixed_phase,
                         start="hand.toml" if start is None else str(start),
                         first_foot=first_foot)
        target = out if out is not None else policy_path(spec.name, "cmp").with_suffix(".toml")
        check_out_file(target)
        summary = run_tune(cfg, target, workers, quiet=json_out, executor_kind=executor,
                           address=address)
        if json_out:
            print_json(summary)
