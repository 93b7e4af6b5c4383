"""Fixtures for the serial backend: emulated buses and IMUs that the real SDK talks to."""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from polaris_cli.emulated.dynamixel import EmulatedBus, robot_bus
from polaris_cli.emulated.imu import EmulatedImu
from polaris_cli.emulated.soak import fair_threads
from polaris_cli.robot import RobotSpec, load_robot


def pytest_configure(config: pytest.Config) -> None:
    # also declared in pyproject; repeated so this folder runs on its own
    config.addinivalue_line("markers", "slow: long runs (soak tests, acceptance figures)")
    config.addinivalue_line("markers", "e2e: end to end against serve-sim, in real time")


@pytest.fixture(autouse=True)
def _fair_threads(monkeypatch: pytest.MonkeyPatch) -> Iterator[None]:
    """Emulators and host share one interpreter here; see soak.fair_threads."""
    # the emulator shares this CPU with whatever else runs: reply timeouts get room, and
    # a servo silent for 50 ms (a VM's pause: 58 ms seen) does not stop a command's walk
    monkeypatch.setenv("POLARIS_DXL_MARGIN_MS", "25")
    monkeypatch.setenv("POLARIS_SERVO_SILENCE_MS", "200")
    with fair_threads():
        yield


@pytest.fixture(scope="session")
def robot() -> RobotSpec:
    return load_robot("polaris")


@pytest.fixture(params=[1.0, 2.0], ids=["p1", "p2"])
def protocol(request: pytest.FixtureRequest) -> float:
    return request.param


@pytest.fixture
def bus(robot: RobotSpec, protocol: float) -> Iterator[EmulatedBus]:
    with robot_bus(robot, protocol, late_delay_s=0.015) as b:
        yield b


@pytest.fixture
def imu() -> Iterator[EmulatedImu]:
    with EmulatedImu(rate_hz=1000.0) as e:
        yield e
