"""``polaris push --dir front --dist 40``: one push trial with its timeline."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Any

import typer
from rich.table import Table

from polaris_cli import __version__
from polaris_cli.commands import options
from polaris_cli.commands.options import (
    GAIT_HELP,
    TRIGGER_HELP,
    check_gait,
    check_impulses,
    check_push_model,
    serial_flags,
    trigger_option,
)
from polaris_cli.commands.robot import ROBOT_HELP
from polaris_cli.errors import ParameterError
from polaris_cli.experiment import PHASES, TrialSpec, load_records, released
from polaris_cli.output import console, print_json
from polaris_cli.push import parse_direction, robot_pendulum
from polaris_cli.trial import default_policy, run_trial

DIR_HELP = ("Side of the torso that is hit: front, back, left, right, or degrees "
            "(0 = back, 90 = right, 180 = front, 270 = left).")


def _spec_from_flags(direction: str, dist: float | None, impulse: float | None,
                     dv: float | None, strategy: str, policy: str | None, backend: str,
                     surface: str, robot: str, phase: str, push_model: str, gait: str,
                     seed: int, trigger: str = "auto") -> Any:
    """The TrialSpec the push flags describe (exit 2 on a bad value)."""
    import math


    parse_direction(direction)
    if impulse is not None and dv is not None:
        raise ParameterError("--impulse and --dv both set the push: give one")
    if dv is not None:
        if not (math.isfinite(dv) and dv >= 0):
            raise ParameterError(f"--dv {dv}: use a velocity change >= 0 m/s")
        from polaris_cli.bounds import robot_bounds
        from polaris_cli.robot import load_robot

        impulse = dv * robot_bounds(load_robot(robot)).mass
    if impulse is not None:
        check_impulses([impulse], robot, "--dv" if dv is not None else "--impulse")
        dist_m = None
    else:
        from polaris_cli.push import robot_pendulum

        pend = robot_pendulum(robot)  # robot.toml [push], else the thesis's pendulum
        rope_cm = 100.0 * pend.rope
        if dist is None:  # the robot's medium push: 40 cm with the thesis's pendulum
            dist_m = pend.distances[1]
        elif not 0 < dist < rope_cm:
            raise ParameterError(f"--dist {dist:g} cm: use a release distance in (0, "
                                 f"{rope_cm:g}) cm (the pendulum rope of robot "
                                 f"'{robot}' is {rope_cm:g} cm long)")
        else:
            dist_m = dist / 100.0
    check_push_model(push_model)
    check_gait(gait)
    spec = TrialSpec(strategy=strategy, surface=surface, robot=robot, backend=backend,
                     direction=direction, distance_m=dist_m, impulse_ns=impulse, seed=seed,
                     policy=policy or default_policy(strategy, robot),
                     options=(("gait", gait), ("push_model", push_model),
                              *trigger_option(trigger).items()))
    if phase in PHASES:  # fixed, or released as eval releases it
        return released(spec, phase)
    try:
        value = float(phase)
    except ValueError:
        value = math.nan
    if not 0 <= value < 1:
        raise ParameterError(f"--phase {phase}: use fixed, random or a fraction in [0, 1)")
    return replace(spec, push_phase=value)


def replay_spec(ref: str) -> tuple[Any, Any]:
    """``FILE.jsonl:INDEX`` -> (the spec to re-run, the recorded result)."""
    from pathlib import Path


    path, sep, index = ref.rpartition(":")
    if not sep or not index.isdigit():
        raise ParameterError(f"--replay {ref}: write FILE.jsonl:INDEX, as the 'replay' field "
                             "of a record says")
    records = load_records(Path(path))
    if int(index) not in records:
        raise ParameterError(f"--replay {ref}: {path} has no record {index} (it has "
                             f"{len(records)}: {min(records, default=0)}-"
                             f"{max(records, default=0)})")
    rec = records[int(index)]
    spec = rec.spec
    # the detector must read the calibration the eval used, not today's default
    if rec.calibration and "calibration" not in dict(spec.options) \
            and Path(rec.calibration).is_file():
        spec = replace(spec, options=tuple(sorted(
            (*spec.options, ("calibration", rec.calibration)))))
    return spec, rec


def push_document(spec: Any, res: Any) -> dict[str, Any]:
    """The ``--json`` document of one push trial (``push.pendulum``: the robot's
    pendulum the release distance was turned into a push with; None for ``--impulse``)."""

    opts = spec.opts
    pendulum = None if spec.distance_m is None else robot_pendulum(spec.robot).to_dict()
    return {
        "robot": spec.robot, "backend": spec.backend, "model": res.model_label,
        "surface": spec.surface, "strategy": spec.strategy, "policy": spec.policy,
        "seed": spec.seed, "version": __version__, "gait": opts.gait,
        "calibration": res.calibration,
        "push": {"direction": spec.direction, "angle_deg": res.angle_deg,
                 "distance_cm": None if spec.distance_m is None else 100 * spec.distance_m,
                 "release_offset_cm": 100 * spec.release_offset_m,
                 "height_offset_cm": 100 * spec.push_height_m, "phase": spec.push_phase,
                 "impulse_ns": res.impulse_ns, "force_n": res.force_n,
                 "model": opts.push_model,
                 "delivered_impulse_ns": res.delivered_impulse_ns, "pendulum": pendulum},
        "detected": res.detected, "detect_latency_s": res.detect_latency,
        "plan": list(res.plan), "acted": res.acted, "survived": res.survived,
        "success": res.success, "fell_after_s": res.fell_at,
        "timeline": [{"t": t, "event": e} for t, e in res.timeline],
    }


def register(app: typer.Typer) -> None:
    @app.command("push")
    def push_cmd(
        direction: str = typer.Option("front", "--dir", help=DIR_HELP),
        dist: float | None = typer.Option(
            None, "--dist", help="Pendulum release distance, cm (thesis: 30/40/50 = light/"
                                 "medium/strong; 2 kg on a 1.4 m rope, eqs. 3.27-3.32; a "
                                 "robot's robot.toml [push] may declare its own pendulum). "
                                 "Default: the robot's medium push (40 cm)."),
        impulse: float | None = typer.Option(
            None, "--impulse", help="Instead of --dist: the push impulse, N·s (over 0.1 s)."),
        dv: float | None = typer.Option(
            None, "--dv", help="Instead of --dist: the velocity change the push gives the "
                               "whole robot, m/s (impulse = mass x dv; comparable across "
                               "robots)."),
        strategy: str = typer.Option("dcm_step", "--strategy", help="Recovery strategy "
                                     "(see `polaris plugins`; the thesis's: cmp, rl, drl)."),
        policy: str | None = typer.Option(None, "--policy",
                                          help="Trained policy file for rl/drl."),
        backend: str = typer.Option("pybullet", "--backend", help="pybullet | fake | ..."),
        surface: str = typer.Option("concrete", "--surface",
                                    help="concrete | carpet | turf | path to a .toml"),
        robot: str = typer.Option("polaris", "--robot", help=ROBOT_HELP),
        phase: str = typer.Option(
            "fixed", "--phase", help="fixed: right after the first two steps (default) | "
                                     "random: as `polaris eval` releases it, drawn from "
                                     "--seed | a fraction in [0, 1) of the gait cycle after "
                                     "the first two steps."),
        replay: str | None = typer.Option(
            None, "--replay", help="Re-run one push an eval recorded: FILE.jsonl:INDEX (the "
                                   "'replay' field of each record); other push options are "
                                   "ignored."),
        push_model: str = typer.Option(
            "force", "--push-model", help="force: eqs. 3.27-3.32 (F = m·v/Δt for 0.1 s at "
            "the bottom of the torso); pendulum: a real body on the rope (the robot's "
            "pendulum: 2 kg on 1.4 m unless robot.toml [push] says) hits the torso "
            "(pybullet, mujoco), and the impulse it delivers is reported."),
        gait: str = typer.Option("feedback", "--gait", help=GAIT_HELP),
        trigger: str = typer.Option("auto", "--trigger", help=TRIGGER_HELP),
        seed: int = typer.Option(0, "--seed", min=0, help="Seed of the trial (sensor noise)."),
        gui: bool = typer.Option(False, "--gui", help="Open the pybullet window."),
        video: Path | None = typer.Option(None, "--video", help="Write a .gif of the trial."),
        json_out: bool = typer.Option(False, "--json", help="Print one JSON document."),
        port: str | None = options.PORT,
        baud: int | None = options.BAUD,
        protocol: str | None = options.PROTOCOL,
        imu: str | None = options.IMU,
        imu_port: str | None = options.IMU_PORT,
        timeout: float = typer.Option(30.0, "--timeout",
                                      help="Serial: seconds to wait for the push."),
        ask: bool = typer.Option(False, "--ask", help="Serial: ask the operator whether the "
                                                      "robot fell (the answer wins over the "
                                                      "IMU's verdict; both are recorded)."),
        yes: bool = typer.Option(False, "--yes", help="Serial: wait for no Enter: the "
                                                      "robot stands ready."),
    ) -> None:
        """Walk two steps, get pushed, detect, react: the timeline and the outcome.

        With ``--backend serial`` the robot walks in place on its servos and waits for a
        person's push (a pendulum released by hand); the outcome is judged from its IMU.
        """

        serial = serial_flags(backend, port=port, baud=baud, protocol=protocol, imu=imu,
                              imu_port=imu_port)
        if video is not None:
            from polaris_cli.video import check_video_path

            check_video_path(video)
        recorded = None
        if replay is not None:
            spec, recorded = replay_spec(replay)
        else:
            spec = _spec_from_flags(direction, dist, impulse, dv, strategy, policy, backend,
                                    surface, robot, phase, push_model, gait, seed, trigger)
        if serial is not None:
            if gui or video is not None:
                from polaris_cli.errors import ParameterError

                raise ParameterError("--gui and --video need a simulator (not --backend "
                                     "serial)")
            from polaris_cli.live_trial import run_live_trial
            from polaris_cli.output import Operator

            res = run_live_trial(spec, serial, timeout_s=timeout, operator=Operator(yes),
                                 ask=ask)
        else:
            res = run_trial(spec, gui=gui, video=video)
        doc = push_document(spec, res)
        if recorded is not None:
            doc["replay"] = {"record": replay, "recorded_success": recorded.success,
                             "recorded_fell_after_s": recorded.fell_at,
                             "same_outcome": recorded.success == res.success
                             and recorded.survived == res.survived}
        if json_out:
            print_json(doc)
            return
        t = Table(title=f"{spec.strategy} on {spec.surface}, {spec.backend} "
                        f"({res.model_label}), seed {spec.seed}")
        t.add_column("t (s)", justify="right")
        t.add_column("event")
        for when, what in res.timeline:
            t.add_row(f"{when:.3f}", what)
        console.print(t)
        for i, p in enumerate(res.plan):
            console.print(f"step {i + 1}: " + ", ".join(f"{k}={v:.4g}" for k, v in p.items()))
        verdict = "[green]recovered[/green]" if res.success else (
            "[yellow]survived without acting[/yellow]" if res.survived else "[red]fell[/red]")
        console.print(f"outcome: {verdict}")
        if recorded is not None:
            same = doc["replay"]["same_outcome"]
            console.print(f"recorded outcome: {'recovered' if recorded.success else 'failed'}; "
                          + ("[green]same outcome[/green]" if same else
                             "[red]a different outcome[/red] (a changed calibration, policy "
                             "or polaris version?)"))
