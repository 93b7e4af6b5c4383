"""Flags and checks that several commands share (push, eval, walk, calibrate-imu).

Their own module so that the command modules import it and not each other (push and
eval did, both ways).
"""

from __future__ import annotations

import math
from typing import Any

import typer

from polaris_cli.bounds import robot_bounds
from polaris_cli.errors import ParameterError, UnknownNameError
from polaris_cli.gait import GAIT_MODES
from polaris_cli.robot import load_robot

GAIT_HELP = ("Walking engine: feedback (swing foot placed from the state estimate, plans "
             "act at once; default) | thesis (the thesis's open-loop engine, plans at the "
             "next step boundary).")


TRIGGER_HELP = ("The detector event the strategy acts on: auto (the strategy's own: onset "
                "for dcm_step and capture_point, which read the state estimate; classified "
                "for the rest) | onset (the sample the push crosses the detector's onset, "
                "~40 ms sooner) | classified (after the detector's window names side and "
                "strength, as in the thesis).")


def trigger_option(trigger: str) -> dict[str, str]:
    """``--trigger`` as trial options: none for auto (exit 2 on an unknown value)."""
    from polaris_cli.detectors import TRIGGERS

    if trigger == "auto":
        return {}
    if trigger not in TRIGGERS:
        raise UnknownNameError("--trigger", trigger, ("auto", *TRIGGERS))
    return {"trigger": trigger}


SERIAL_HELP = {
    "port": "Serial: the servo bus port or a glob (default robot.toml [serial], "
            "$POLARIS_PORT or /dev/ttyUSB*).",
    "baud": "Serial: bus rate, bit/s (default robot.toml [serial], else 2000000).",
    "protocol": "Serial: servo protocol, 1 or 2 (default robot.toml [serial], else 1).",
    "imu": "Serial: the IMU, phidget | mpu6050 | none (default robot.toml [serial]).",
    "imu_port": "Serial: the MPU-6050 Arduino's port.",
}


#: the serial flags' typer options, declared once for every serial command (``--imu``
#: is declared by each command: on walk and calibrate-imu it also names a sim IMU model)
PORT = typer.Option(None, "--port", help=SERIAL_HELP["port"])
BAUD = typer.Option(None, "--baud", min=1, help=SERIAL_HELP["baud"])
PROTOCOL = typer.Option(None, "--protocol", help=SERIAL_HELP["protocol"])
IMU = typer.Option(None, "--imu", help=SERIAL_HELP["imu"])
IMU_PORT = typer.Option(None, "--imu-port", help=SERIAL_HELP["imu_port"])


EXECUTOR_HELP = ("Where the trials run: local (processes on this machine; default, or "
                 "$POLARIS_EXECUTOR) | ray (a Ray cluster at --address or $RAY_ADDRESS, else "
                 "a local Ray instance with --workers CPUs; pip install 'polaris[ray]'). "
                 "Results never depend on it.")
#: ``--executor`` and ``--address``, declared once for eval, train, tune-cmp, calibrate-imu
EXECUTOR = typer.Option(None, "--executor", help=EXECUTOR_HELP)
ADDRESS = typer.Option(None, "--address",
                       help="Ray: the cluster to run on, HOST:PORT or auto (a `ray start` "
                            "on this machine); default $RAY_ADDRESS.")


def serial_flags(backend: str, **flags: Any) -> dict[str, Any] | None:
    """The serial flags the user gave (None for the ones not given), or None when the
    backend is not serial; serial flags on a simulator are a user error (exit 2)."""

    given = {k: v for k, v in flags.items() if v is not None}
    if backend != "serial":
        if given:
            names = ", ".join("--" + k.replace("_", "-") for k in given)
            raise ParameterError(f"{names}: only with --backend serial (not '{backend}')")
        return None
    if flags.get("protocol") is not None:
        from polaris_cli.commands.servo import parse_protocols

        flags["protocol"] = parse_protocols(str(flags["protocol"]), False)[0]
    return flags


def check_push_model(push_model: str) -> None:
    """``--push-model`` is force or pendulum (exit 2 otherwise)."""
    from polaris_cli.experiment import PUSH_MODELS

    if push_model not in PUSH_MODELS:
        raise ParameterError(f"--push-model {push_model}: use {' or '.join(PUSH_MODELS)}")


def check_gait(gait: str) -> None:
    """``--gait`` names one of the walking engine's modes (exit 2 otherwise)."""

    if gait not in GAIT_MODES:
        raise UnknownNameError("gait mode", gait, list(GAIT_MODES))


#: m/s: a push that changes the whole robot's velocity by more than this is no push
#: test (10x what the 50 cm pendulum gives Polaris; above any N-step bound)
MAX_DV = 3.0


def check_impulses(levels: list[float], robot: str, flag: str = "--impulses") -> list[float]:
    """Impulses (N·s) a push test can mean for this robot (exit 2 beyond Δv MAX_DV)."""

    mass = robot_bounds(load_robot(robot)).mass
    for j in levels:
        if not (math.isfinite(j) and 0 <= j <= MAX_DV * mass):
            given = f"{j / mass:g} m/s" if flag.startswith("--dv") else f"{j:g} N·s"
            raise ParameterError(f"{flag} {given}: give 0 to {MAX_DV * mass:.1f} N·s (a "
                                 f"velocity change of at most {MAX_DV:g} m/s for the "
                                 f"{mass:.1f} kg robot)")
    return levels
