"""``polaris serve-sim``: the pybullet robot behind an emulated Dynamixel bus and IMU.

Prints one JSON line with the ports (``{"event": "ready", "port": ..., "imu_port": ...}``),
then one JSON line per event (torque on, push, fell, standing); every serial command
talks to it as to the real robot::

    polaris serve-sim --protocol 2 --seconds 600 &
    polaris push --backend serial --port /tmp/polaris-emu-XXXX/ttyEMU0 --protocol 2 \\
        --imu mpu6050 --imu-port /dev/pts/N --dir front --dist 40

Pushes come from ``--push AT:SIDE:CM[:pendulum]`` (wall seconds after start) or from
lines on stdin (``push front 40``, ``push left 30 pendulum``, ``hold 0 90`` to hold
the torso still at roll 0°, pitch 90° as the IMU calibration asks, ``reset``, ``quit``).
"""

from __future__ import annotations

import json
import sys
from typing import Any

import typer

from polaris_cli.commands.robot import ROBOT_HELP
from polaris_cli.commands.servo import parse_protocols
from polaris_cli.emulated.sim import serve
from polaris_cli.errors import ParameterError
from polaris_cli.push import parse_direction
from polaris_cli.robot import load_robot
from polaris_cli.surfaces import load_surface


def parse_push(text: str) -> tuple[float, str, float, str]:
    """``AT:SIDE:CM[:MODEL]`` -> (at s, side, cm, model); exit 2 naming the form."""

    parts = text.split(":")
    try:
        if len(parts) not in (3, 4):
            raise ValueError
        at, side, cm = float(parts[0]), parts[1], float(parts[2])
        model = parts[3] if len(parts) == 4 else "force"
        parse_direction(side)
    except (ValueError, ParameterError):
        raise ParameterError(f"--push {text}: write AT:SIDE:CM[:force|pendulum], e.g. "
                             "5:front:40 (5 s after start, front, released at 40 cm)") from None
    if not (at >= 0 and 0 < cm < 140 and model in ("force", "pendulum")):
        raise ParameterError(f"--push {text}: need AT >= 0 s, 0 < CM < 140 and a model of "
                             "force or pendulum")
    return at, side, cm, model


def _emit(event: dict[str, Any]) -> None:
    print(json.dumps(event), flush=True)


def register(app: typer.Typer) -> None:
    @app.command("serve-sim")
    def serve_sim(
        robot: str = typer.Option("polaris", "--robot", help=ROBOT_HELP),
        surface: str = typer.Option("concrete", "--surface",
                                    help="concrete | carpet | turf | path to a .toml"),
        protocol: str = typer.Option("1", "--protocol", help="Servo protocol: 1 or 2."),
        baud: int = typer.Option(2_000_000, "--baud", min=1,
                                 help="The servos' bus rate, bit/s (as `servo setup` "
                                      "leaves it)."),
        imu: str = typer.Option("mpu6050", "--imu",
                                help="IMU on its own pty: mpu6050 (the Arduino's line "
                                     "protocol). A Phidget speaks USB through its own "
                                     "library and cannot be served on a pty."),
        push: list[str] = typer.Option([], "--push",
                                       help="AT:SIDE:CM[:force|pendulum], repeatable: "
                                            "push AT wall seconds after start."),
        seconds: float | None = typer.Option(None, "--seconds",
                                             help="Stop after this many seconds (default: "
                                                  "when stdin ends or says quit)."),
        catch: bool = typer.Option(
            False, "--catch", help="Whenever the host switches every servo off (after a "
                                   "command, or a fall), stand the robot up again, held "
                                   "until torque is on: a person who catches it, for "
                                   "unattended evals and calibrations."),
        seed: int = typer.Option(0, "--seed", min=0, help="Seed of the IMU noise."),
    ) -> None:
        """Run the simulated robot in real time behind real packets on ptys."""

        if imu.lower().replace("-", "") not in ("mpu6050", "mpu"):
            raise ParameterError(f"--imu {imu}: serve-sim serves an mpu6050 (a Phidget talks "
                                 "USB through the Phidget22 library, not a pty)")
        proto = parse_protocols(protocol, False)[0]
        pushes = [parse_push(p) for p in push]
        if seconds is not None and not seconds > 0:
            raise ParameterError(f"--seconds {seconds}: must be > 0")
        spec = load_robot(robot)
        surf = load_surface(surface)
        last = serve(spec, surf, protocol=proto, baud=baud, seed=seed, pushes=pushes,
                     seconds=seconds, catch=catch, emit=_emit,
                     commands=sys.stdin)
        _emit(last)
