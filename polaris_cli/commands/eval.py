"""``polaris eval``: the thesis protocol (or a survival sweep) for several strategies."""

from __future__ import annotations

import math
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import typer

from polaris_cli import __version__
from polaris_cli.bounds import robot_bounds
from polaris_cli.commands import options
from polaris_cli.commands.options import (
    GAIT_HELP,
    check_gait,
    check_impulses,
    check_push_model,
    serial_flags,
    trigger_option,
)
from polaris_cli.commands.robot import ROBOT_HELP
from polaris_cli.errors import ParameterError, RunInterrupted
from polaris_cli.executor import make_executor
from polaris_cli.experiment import (
    Interrupted,
    check_phase,
    load_records,
    mixed_cells,
    paired_comparisons,
    provenance,
    push_sizes,
    run_specs,
    survival_curves,
    sweep_protocol,
    tabulate,
    thesis_protocol,
    write_results,
)
from polaris_cli.imu_noise import check_imu_unit
from polaris_cli.output import Operator, check_out_dir, console, print_json
from polaris_cli.plugins import get_registry
from polaris_cli.push import robot_pendulum
from polaris_cli.report import (
    bar_chart,
    comparison_chart,
    comparison_table,
    paired_table,
    survival_chart,
    sweep_table,
    thesis_table,
)
from polaris_cli.robot import load_robot
from polaris_cli.surfaces import load_surface
from polaris_cli.trial import default_policy, run_trial


def _split(text: str) -> list[str]:
    return [s.strip() for s in text.split(",") if s.strip()]


def parse_policies(text: str | None) -> dict[str, str]:
    """``rl=path,drl=path`` -> {strategy: path}."""

    out: dict[str, str] = {}
    for item in _split(text or ""):
        name, sep, path = item.partition("=")
        if not sep or not name or not path:
            raise ParameterError(f"--policy '{item}': write STRATEGY=FILE, e.g. rl=rl.json")
        out[name] = path
    return out


def parse_impulses(text: str, flag: str = "--impulses", unit: str = "N·s") -> list[float]:
    """``lo:hi:n`` (evenly spaced) or a comma list of levels (impulses in N·s)."""

    try:
        if ":" in text:
            lo, hi, n = text.split(":")
            if int(n) < 1:
                raise ParameterError(f"{flag} '{text}': N = {n} levels; give N >= 1")
            vals = list(map(float, __import__("numpy").linspace(float(lo), float(hi), int(n))))
        else:
            vals = [float(v) for v in _split(text)]
    except ValueError:
        raise ParameterError(f"{flag} '{text}': write LO:HI:N or a comma list ({unit})") from None
    if not vals or any(not math.isfinite(v) or v < 0 for v in vals):
        raise ParameterError(f"{flag} '{text}': levels must be >= 0 {unit}")
    return vals


def dv_to_impulses(dvs: list[float], robot: str) -> list[float]:
    """Velocity changes (m/s) as the impulses (N·s) that give them to this robot, J = m Δv."""

    mass = robot_bounds(load_robot(robot)).mass
    return [dv * mass for dv in dvs]


PHASE_HELP = ("random: each push at a uniformly random phase of the gait cycle after two "
              "steps, released within ±1 cm of its distance and ±2 cm of its height, all "
              "drawn from the trial seed and recorded (as a person releases a pendulum; "
              "default) | fixed: the thesis's one moment, right after two steps.")


def run_eval(strategies: list[str], surfaces: list[str], pushes: int, seed: int, workers: int,
             out: Path, backend: str = "pybullet", robot: str = "polaris",
             policies: dict[str, str] | None = None, sweep: bool = False,
             impulses: list[float] | None = None, options: dict[str, Any] | None = None,
             any_angle: bool = False, phase: str = "random", resume: bool = False,
             quiet: bool = False, serial: dict[str, Any] | None = None,
             operator: Any = None, timeout_s: float = 30.0, executor_kind: str | None = None,
             address: str | None = None) -> dict[str, Any]:
    """Run the protocol, write JSON, CSV, records and figures into ``out``; the summary.

    ``resume``: reuse the records an interrupted run with the same arguments left in
    ``out`` and run only the rest.  Ctrl-C writes what finished (marked partial) and
    raises :class:`~polaris_cli.errors.RunInterrupted` (exit 130).

    ``serial`` (the serial flags): the robot is real; a person is told which side to
    push and from where, one push after another in the protocol's order (shuffled
    from ``seed``; live_trial.run_live_trial).  A device that stops (bus, battery: a
    :class:`~polaris_cli.errors.DeviceError` or ``SafetyStop``) saves what finished,
    like Ctrl-C, and the same command with ``--resume`` goes on after the battery change.

    ``executor_kind``/``address``: ``--executor``/``--address`` (executor.make_executor).
    """
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn


    reg = get_registry()
    if not strategies:
        raise ParameterError("--strategy: name at least one strategy")
    for s in strategies:
        reg.get("strategy", s)  # unknown names fail here, before any work
    surf_names = [load_surface(s).name for s in surfaces]
    reg.get("backend", backend)
    check_phase(phase)
    check_out_dir(out)
    spec = load_robot(robot)
    bounds = robot_bounds(spec)
    pol = {s: default_policy(s, robot) for s in strategies}
    pol.update(policies or {})
    pol = {k: v for k, v in pol.items() if v}
    opts = tuple(sorted((options or {}).items()))
    if sweep:
        levels = impulses or parse_impulses("0.5:6.0:12")
        specs = [s for surf in surfaces for s in sweep_protocol(
            strategies, surf, levels, pushes, seed, robot, backend, policy=pol, options=opts,
            phase=phase)]
    else:
        specs = thesis_protocol(strategies, surfaces, pushes, seed, robot, backend,
                                policy=pol, options=opts, any_angle=any_angle, phase=phase)
    name = "sweep" if sweep else "eval"
    done = _resumable(out / f"{name}.jsonl", specs) if resume else {}
    run = _EvalRun(strategies, surf_names, pushes, seed, workers, backend, spec, bounds, pol,
                   opts, any_angle, phase, len(specs), len(done))
    fn: Any = run_trial
    stop_on: tuple[type[BaseException], ...] = ()
    if serial is not None:
        import functools

        from polaris_cli.errors import DeviceError, SafetyStop
        from polaris_cli.executor import SerialExecutor
        from polaris_cli.live_trial import run_live_trial

        workers = 1
        executor: Any = SerialExecutor()  # one robot; the protocol's order is shuffled
        fn = functools.partial(run_live_trial, serial=serial, timeout_s=timeout_s,
                               operator=operator)
        stop_on = (DeviceError, SafetyStop)
    else:
        executor = make_executor(workers, executor_kind, address)
        workers = executor.workers
    t0 = time.perf_counter()
    with Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                  TimeElapsedColumn(), TextColumn("{task.fields[rate]}"),
                  console=console, transient=True, disable=quiet) as bar:
        task = bar.add_task("pushes", total=len(specs), completed=len(done), rate="")
        tally = {"n": 0, "ok": 0}

        def tick(r: Any) -> None:
            tally["n"] += 1
            tally["ok"] += int(r.success)
            el = time.perf_counter() - t0
            bar.update(task, advance=1, rate=f"{tally['n'] / el:.1f} pushes/s, "
                                              f"{100 * tally['ok'] / tally['n']:.0f}% ok so far")

        try:
            with executor:
                results = run_specs(specs, fn, executor, on_result=tick, done=done,
                                    stop_on=stop_on)
        except Interrupted as stop:
            idx = sorted(stop.done)
            _summarise(run, out, name, [stop.done[i] for i in idx], idx,
                       time.perf_counter() - t0, partial=True, figures=False, quiet=True)
            if stop.cause is not None:  # the robot stopped: its error, and how to go on
                raise type(stop.cause)(
                    f"{stop.cause}; {len(idx)} of {len(specs)} pushes are saved in {out}: "
                    "fix the robot, then repeat the command with --resume") from None
            raise RunInterrupted(
                f"interrupted after {len(idx)} of {len(specs)} pushes; those are in {out} "
                "(marked partial); repeat the command with --resume to finish") from None
    wall = time.perf_counter() - t0
    summary = _summarise(run, out, name, results, list(range(len(results))), wall,
                         partial=False, figures=True, quiet=quiet)
    if not quiet:
        ran = len(results) - len(done)
        console.print(f"{ran} pushes in {wall:.1f} s ({ran / max(wall, 1e-9):.1f} pushes/s on "
                      f"{workers} worker(s))" + (f", {len(done)} resumed" if done else "")
                      + f"; results in {out}")
    return summary


def _resumable(records: Path, specs: list[Any]) -> dict[int, Any]:
    """The finished trials an earlier run of this same evaluation left in ``records``."""

    if not records.is_file():
        raise ParameterError(f"--resume: there is no {records} to resume from; run without "
                             "--resume (or give the --out of the interrupted run)")
    saved = load_records(records)
    for i, r in saved.items():
        if i >= len(specs) or specs[i] != r.spec:
            raise ParameterError(f"--resume: {records} holds a different evaluation (push {i} "
                                 "differs); repeat the interrupted command exactly, with "
                                 "--resume, or choose another --out")
    return saved


@dataclass(frozen=True)
class _EvalRun:
    """What an evaluation was asked, for its summary (whole or partial)."""

    strategies: list[str]
    surf_names: list[str]
    pushes: int
    seed: int
    workers: int
    backend: str
    spec: Any  # the RobotSpec
    bounds: Any  # bounds.RobotBounds
    pol: dict[str, str]
    opts: tuple[Any, ...]
    any_angle: bool
    phase: str
    n_planned: int
    resumed: int


def _summarise(run: _EvalRun, out: Path, name: str, results: list[Any], indices: list[int],
               wall: float, *, partial: bool, figures: bool, quiet: bool) -> dict[str, Any]:
    """Tables (or curves), paired comparisons, push sizes, files; the summary dict."""

    strategies, surf_names, pushes, seed = run.strategies, run.surf_names, run.pushes, run.seed
    backend, spec, bounds, phase = run.backend, run.spec, run.bounds, run.phase
    scale = (bounds.mass, bounds.omega)
    pend = robot_pendulum(spec)
    labels = sorted({r.model_label for r in results})
    prov = provenance(robot=spec.name, backend=backend, model=labels, surfaces=surf_names,
                      seed=seed, pushes_per_cell=pushes, strategies=strategies,
                      policies=run.pol, options=dict(run.opts), any_angle=run.any_angle,
                      phase=phase, workers=run.workers, wall_s=round(wall, 2),
                      n_trials=len(results), n_planned=run.n_planned, resumed=run.resumed,
                      partial=partial,
                      robot_mass_kg=bounds.mass, omega_1_s=bounds.omega,
                      pendulum=pend.to_dict())
    caption_base = (f"seed {seed}, backend {backend}, robot {spec.name}, phase {phase}, "
                    f"polaris {__version__}")
    out.mkdir(parents=True, exist_ok=True)
    figs: list[str] = []
    paired = paired_comparisons(results)
    summary: dict[str, Any] = {"provenance": prov, "mixed_cells": mixed_cells(results),
                               "paired": [p.to_dict() for p in paired]}
    if name == "sweep":
        by_d = bounds.by_direction
        by_surface = []
        for surf in surf_names:
            curves = survival_curves([r for r in results if r.spec.surface == surf])
            by_surface.append({"surface": surf, "curves": [
                c.to_dict() | {"sizes": push_sizes(c.impulses, *scale),
                               "dv50_m_s": c.j50 / bounds.mass, "dv90_m_s": c.j90 / bounds.mass}
                for c in curves]})
            if figures:
                for d in sorted({c.direction for c in curves}):
                    n = sum(r.n for c in curves if c.direction == d for r in c.rates)
                    figs.append(str(survival_chart(
                        curves, d, by_d[d], out / f"sweep_{surf}_{d}.png",
                        f"n={n}, surface {surf}, {caption_base}")))
            if not quiet:
                console.print(f"[bold]{surf}[/bold]")
                console.print(sweep_table(curves, by_d, bounds.mass))
        summary.update({"kind": "sweep", "bounds": by_d, "sweeps": by_surface})
    else:
        dists = sorted({r.spec.distance_m for r in results if r.spec.distance_m is not None}
                       or pend.distances)
        sizes = {f"{round(d * 100):d}cm": push_sizes([pend.impulse(d)], *scale)[0]
                 | {"distance_m": d} for d in dists}
        tables = tabulate(results)
        for t in tables:
            if figures:
                figs.append(str(bar_chart(t, out / f"bars_{t.strategy}_{t.surface}.png",
                                          f"n={t.overall.n}, surface {t.surface}, "
                                          f"{caption_base}")))
            if not quiet:
                console.print(thesis_table(t, sizes))
        if figures:
            figs.append(str(comparison_chart(tables, out / "comparison.png",
                                             f"n={pushes} per cell, {caption_base}")))
        if not quiet:
            console.print(comparison_table(tables))
        summary.update({"kind": "thesis_protocol", "push_sizes": sizes,
                        "tables": [t.to_dict() for t in tables]})
    if not quiet and paired:
        console.print(paired_table(paired))
        console.print(f"cells with both outcomes: {summary['mixed_cells']}")
    paths = write_results(out, name, results, summary, indices=indices, scale=scale)
    summary["files"] = {k: str(v) for k, v in paths.items()} | {"figures": figs}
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
        seed: int = typer.Option(0, "--seed", min=0, help="Seed of the protocol."),
        workers: int = typer.Option(os.cpu_count() or 1, "--workers",
                                    help="Worker processes."),
        executor: str | None = options.EXECUTOR,
        address: str | None = options.ADDRESS,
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
        phase: str = typer.Option("random", "--phase", help=PHASE_HELP),
        resume: bool = typer.Option(False, "--resume",
                                    help="Finish an interrupted eval: the same command, "
                                         "the same --out; the pushes done are kept."),
        dvs: str | None = typer.Option(None, "--dvs",
                                       help="Sweep levels as velocity changes Δv = J/m, m/s "
                                            "(LO:HI:N or a list), instead of --impulses."),
        latency_ms: float = typer.Option(0.0, "--latency-ms",
                                         help="Sensor latency added before the detector, ms."),
        randomize_world: bool = typer.Option(
            False, "--randomize-world",
            help="Per push: friction 0.5-1.25, soft contact, +-10% link masses, +-20% servo "
                 "torque (where the backend models them); values drawn are recorded."),
        imu_unit: str = typer.Option(
            "robot", "--imu-unit",
            help="Simulated IMU: robot (the robot's one unit, the one calibrate-imu "
                 "measured) | trial (another unit every push: the calibration's bias "
                 "no longer fits)."),
        detector: str = typer.Option("accel", "--detector", help="accel | velocity"),
        trigger: str = typer.Option("auto", "--trigger", help=options.TRIGGER_HELP),
        push_model: str = typer.Option("force", "--push-model",
                                       help="force (eqs. 3.27-3.32) | pendulum (a real body "
                                            "on the rope: the robot's pendulum, the thesis's "
                                            "2 kg on 1.4 m unless robot.toml [push] says)"),
        gait: str = typer.Option("feedback", "--gait", help=GAIT_HELP),
        json_out: bool = typer.Option(False, "--json", help="Print one JSON document."),
        port: str | None = options.PORT,
        baud: int | None = options.BAUD,
        protocol: str | None = options.PROTOCOL,
        imu: str | None = options.IMU,
        imu_port: str | None = options.IMU_PORT,
        timeout: float = typer.Option(30.0, "--timeout",
                                      help="Serial: seconds to wait for each push."),
        yes: bool = typer.Option(False, "--yes", help="Serial: wait for no Enter: the "
                                                      "robot stands ready each time."),
    ) -> None:
        """Evaluate strategies on the thesis protocol (4 directions x 3 distances x N).

        The three distances and the pendulum are the robot's (robot.toml [push]): the
        thesis's 2 kg on a 1.4 m rope released 30/40/50 cm unless it declares its own.

        Tables per strategy and surface, Wilson 95% intervals, bar charts, JSON and CSV.
        With --backend serial a person pushes the real robot: each push is announced
        (side and release distance, in an order drawn from --seed) and judged by the
        robot's IMU; --resume goes on after a battery change.
        """

        serial = serial_flags(backend, port=port, baud=baud, protocol=protocol, imu=imu,
                              imu_port=imu_port)
        if serial is not None and (sweep or randomize_world or push_model != "force"):
            raise ParameterError("--sweep, --randomize-world and --push-model set simulated "
                                 "pushes; with --backend serial a person pushes")
        check_imu_unit(imu_unit)
        if serial is not None and imu_unit != "robot":
            raise ParameterError("--imu-unit trial is a simulated IMU's; with --backend "
                                 "serial the robot's own IMU is read")

        if latency_ms < 0 or not math.isfinite(latency_ms):
            raise ParameterError(f"--latency-ms {latency_ms}: must be >= 0")
        check_push_model(push_model)
        check_gait(gait)
        options: dict[str, Any] = {"detector": detector, **trigger_option(trigger)}
        if gait != "feedback":
            options["gait"] = gait
        if push_model != "force":
            options["push_model"] = push_model
        if latency_ms:
            options["latency_ms"] = latency_ms
        if randomize_world:
            options["world"] = "random"
        if imu_unit != "robot":
            options["imu_unit"] = imu_unit
        levels = None
        if sweep:
            levels = check_impulses(parse_impulses(impulses), robot)
            if dvs is not None:
                levels = check_impulses(
                    dv_to_impulses(parse_impulses(dvs, "--dvs", "m/s"), robot), robot, "--dvs")
        elif dvs is not None:
            raise ParameterError("--dvs sets sweep levels: add --sweep")
        doc = run_eval(_split(strategy), _split(surface), pushes, seed, workers, out,
                       backend, robot, parse_policies(policy), sweep, levels, options=options,
                       any_angle=any_angle, phase=phase, resume=resume, quiet=json_out,
                       serial=serial, operator=Operator(yes), timeout_s=timeout,
                       executor_kind=executor, address=address)
        if json_out:
            print_json(doc)
