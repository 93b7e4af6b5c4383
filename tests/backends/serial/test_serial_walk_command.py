"""``polaris walk --backend serial``: the bus and IMU named by flags, on the emulated robot."""

from __future__ import annotations

import json

import pytest
from typer.testing import CliRunner

from polaris_cli.commands import walk as walk_cmd
from polaris_cli.emulated.dynamixel import robot_bus
from polaris_cli.emulated.imu import EmulatedImu
from polaris_cli.emulated.soak import fair_threads
from polaris_cli.errors import DeviceError, ParameterError
from polaris_cli.robot import RobotSpec
from polaris_cli.testing import single_command_app


@pytest.mark.parametrize(("proto", "flag"), [(1.0, "1"), (2.0, "2")])
def test_walk_on_the_bus_and_imu_the_flags_name(robot: RobotSpec, proto: float, flag: str) -> None:
    app = single_command_app(walk_cmd.register)
    with fair_threads(), robot_bus(robot, proto) as bus, EmulatedImu(rate_hz=1000.0) as emu:
        res = CliRunner().invoke(
            app,
            ["walk", "--backend", "serial", "--port", bus.path, "--protocol", flag,
             "--imu", "mpu6050", "--imu-port", emu.path, "--seconds", "1", "--json"],
            catch_exceptions=False,
        )
        assert res.exit_code == 0, res.output
        writes = sum(s.goal_writes for s in bus.servos)
    doc = json.loads(res.stdout)
    assert doc["backend"] == "serial" and writes >= 100  # 1 s at 100 Hz went to this bus
    assert not any(s.torque_on for s in bus.servos)


def test_serial_flags_are_refused_elsewhere_and_an_imu_needs_its_port() -> None:
    with pytest.raises(ParameterError, match="--port, --baud: only with --backend serial"):
        walk_cmd.run_walk(backend="fake", seconds=1, serial={"port": "/dev/x", "baud": 57600})
    with pytest.raises(DeviceError, match="--imu-port"):
        walk_cmd.run_walk(backend="serial", seconds=1, imu_model="mpu6050",
                          serial={"port": "/dev/x"})
