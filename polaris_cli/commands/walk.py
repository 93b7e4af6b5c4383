"""``polaris walk``: open-loop walking on a surface; distance, fall, tilt, slip."""

from __future__ import annotations

import inspect
import math
from dataclasses import replace
from pathlib import Path
from typing import Any

import typer

from polaris_cli import __version__
from polaris_cli.backends.base import model_label
from polaris_cli.commands import options
from polaris_cli.commands.servo import parse_protocols
from polaris_cli.errors import ParameterError
from polaris_cli.experiment import TrialSpec
from polaris_cli.output import console, print_json
from polaris_cli.plugins import get_registry
from polaris_cli.robot import load_robot
from polaris_cli.surfaces import load_surface
from polaris_cli.trial import build_rig
from polaris_cli.video import VideoRecorder, check_video_path

ROBOT_HELP = "Robot name (a plugin registered it) or path to a folder with robot.toml."
CM = 0.01


def run_walk(robot: str = "polaris", backend: str = "pybullet", surface: str = "concrete",
             seconds: float = 10.0, seed: int = 0, gui: bool = False,
             video: Path | None = None, overrides: dict[str, float] | None = None,
             physics_hz: float | None = None, imu_model: str | None = None,
             progress: bool = False, serial: dict[str, Any] | None = None) -> dict[str, Any]:
    """Walk ``seconds`` with spec.walk changed by ``overrides`` (SI); the report dict.

    ``imu_model``: the simulated IMU's noise preset, or with the serial backend the IMU
    device (phidget | mpu6050 | none); ``serial``: the serial backend's ``port``, ``baud``,
    ``protocol`` and ``imu_port`` (a user's flags; None takes the backend's defaults)."""

    if not (math.isfinite(seconds) and seconds > 0):
        raise ParameterError(f"--seconds {seconds}: must be > 0")
    spec = load_robot(robot)
    surf = load_surface(surface)
    params = spec.check_params(replace(spec.walk, **(overrides or {})))
    cls = get_registry().get("backend", backend)
    if video is not None:
        check_video_path(video)
        if backend != "pybullet":
            raise ParameterError(f"--video needs the pybullet backend (not '{backend}')")
    opts: dict[str, Any] = {}
    given = {k: v for k, v in (serial or {}).items() if v is not None}
    if backend == "serial":
        opts["serial"] = {**given, "imu": imu_model}
    elif given:
        flags = ", ".join("--" + k.replace("_", "-") for k in given)
        raise ParameterError(f"{flags}: only with --backend serial (not '{backend}')")
    elif imu_model is not None:
        opts["imu_model"] = imu_model
    # simulator options go to the backends whose constructor takes them (pybullet, mujoco)
    takes = inspect.signature(cls).parameters if backend != "serial" else {}
    for name, value, flag in (("gui", gui, "--gui"), ("physics_hz", physics_hz, "--physics-hz")):
        if value is None or value is False:
            continue
        if name not in takes:
            raise ParameterError(f"{flag}: backend '{backend}' has no such option (pybullet "
                                 "and mujoco do)")
        if name == "physics_hz":
            opts[name] = value
    trial = TrialSpec("open_loop", surface, robot,
                      backend, seed=seed, options=tuple(opts.items()))
    rec = VideoRecorder(video) if video is not None else None
    rig = build_rig(trial, spec, [], gui, push=False, walk=params,
                    on_tick=(lambda _o: rec.capture(rig.backend)) if rec else None)
    be, gait, judge, loop = rig.backend, rig.gait, rig.judge, rig.loop
    try:
        if rec is not None:
            rec.capture(be, 0.0)
        n = max(1, round(seconds / be.dt))
        if progress:
            from rich.progress import Progress

            with Progress(console=console, transient=True) as bar:
                task = bar.add_task(f"walking on {surf.name}", total=n)
                for _ in range(n):
                    loop.tick()
                    bar.advance(task)
        else:
            loop.run(seconds)
        written = rec.close() if rec is not None else None
    finally:
        rig.close()
    out: dict[str, Any] = {
        "robot": spec.name, "backend": backend,
        "model": model_label(be, backend), "surface": surf.name, "seed": seed,
        "seconds": n * be.dt, "version": __version__,
        "params": {k: getattr(params, k) for k in params.names()},
        "steps": gait.steps_taken, "clamped_steps": gait.clamped_steps,
    }
    out.update(judge.summary())
    out["video"] = str(written) if written else None
    return out


def register(app: typer.Typer) -> None:
    @app.command("walk")
    def walk(
        robot: str = typer.Option("polaris", "--robot", help=ROBOT_HELP),
        backend: str = typer.Option("pybullet", "--backend", help="pybullet | fake | ..."),
        surface: str = typer.Option("concrete", "--surface",
                                    help="concrete | carpet | turf | a registered name | "
                                         "path to a surface .toml"),
        seconds: float = typer.Option(10.0, "--seconds", help="Simulated seconds to walk."),
        step_x: float | None = typer.Option(None, "--step-x", help="Step length, cm (+ fwd)."),
        step_y: float | None = typer.Option(None, "--step-y", help="Lateral step, cm (+ left)."),
        step_height: float | None = typer.Option(None, "--step-height", help="Foot lift, cm."),
        x_offset: float | None = typer.Option(None, "--x-offset", help="Feet vs torso, x, cm."),
        y_offset: float | None = typer.Option(None, "--y-offset",
                                              help="Torso centre to each foot, y, cm."),
        z_offset: float | None = typer.Option(None, "--z-offset",
                                              help="Torso origin to ankle (height), cm."),
        step_pace: float | None = typer.Option(None, "--step-pace",
                                               help="Duration of one step, ms."),
        hip_pitch: float | None = typer.Option(None, "--hip-pitch",
                                               help="Torso tilt, degrees (+ forward)."),
        ankle_pitch: float | None = typer.Option(None, "--ankle-pitch",
                                                 help="Ankle pitch, degrees (+ forward)."),
        gui: bool = typer.Option(False, "--gui", help="Open the pybullet window."),
        video: str | None = typer.Option(None, "--video",
                                          help="Write a video (.gif; .mp4 needs "
                                               "imageio-ffmpeg), rendered off-screen."),
        seed: int = typer.Option(0, "--seed", min=0, help="Seed of the simulated IMU's noise."),
        physics_hz: float | None = typer.Option(None, "--physics-hz",
                                                help="pybullet physics rate (Hz)."),
        imu: str | None = typer.Option(None, "--imu",
                                       help="Simulated IMU noise model: "
                                            "phidget_spatial_precision | mpu6050 | ideal "
                                            "(default: the robot's); with --backend serial "
                                            "the IMU device: phidget | mpu6050 | none "
                                            "(default robot.toml [serial])."),
        port: str | None = options.PORT,
        baud: int | None = options.BAUD,
        protocol: str | None = options.PROTOCOL,
        imu_port: str | None = options.IMU_PORT,
        json_out: bool = typer.Option(False, "--json", help="Print one JSON document."),
    ) -> None:
        """Walk open loop (thesis §3.4.1) and report distance, fall, torso tilt and slip.

        Walking parameters default to the walk table of the robot's robot.toml; lengths are
        in cm, angles in degrees, the step pace in ms, as the thesis states them.
        """
        given = {"step_x": (step_x, CM), "step_y": (step_y, CM),
                 "step_height": (step_height, CM), "x_offset": (x_offset, CM),
                 "y_offset": (y_offset, CM), "z_offset": (z_offset, CM),
                 "step_pace": (step_pace, 1e-3), "hip_pitch": (hip_pitch, math.pi / 180),
                 "ankle_pitch": (ankle_pitch, math.pi / 180)}
        overrides = {k: v * s for k, (v, s) in given.items() if v is not None}

        res = run_walk(robot, backend, surface, seconds, seed, gui,
                       Path(video) if video else None, overrides,
                       physics_hz, imu, progress=not json_out,
                       serial={"port": port, "baud": baud, "imu_port": imu_port,
                               "protocol": None if protocol is None
                               else parse_protocols(protocol, False)[0]})
        if json_out:
            print_json(res)
            return
        from rich.table import Table

        t = Table(title=f"walk: {res['robot']} on {res['surface']} ({res['backend']}, "
                        f"seed {res['seed']}, {res['seconds']:.2f} s)")
        t.add_column("measure")
        t.add_column("value", justify="right")
        if "distance_m" in res:
            t.add_row("distance", f"{res['distance_m']:.3f} m")
            t.add_row("forward / left", f"{res['forward_m']:+.3f} / {res['left_m']:+.3f} m")
            t.add_row("torso tilt RMS / max", f"{res['torso_tilt_rms_deg']:.2f} / "
                                              f"{res['torso_tilt_max_deg']:.2f} deg")
            t.add_row("foot slip", f"{res['foot_slip_m']:.3f} m")
        fell = res["fell"]
        t.add_row("fell", f"yes, at {res['fell_at_s']:.2f} s" if fell else "no")
        t.add_row("steps", str(res["steps"]))
        if res.get("video"):
            t.add_row("video", res["video"])
        console.print(t)
