"""The emulated MPU-6050 and the real reader agree on the line protocol."""

from __future__ import annotations

import time

import numpy as np

from polaris_cli.backends.serial.imu import Mpu6050SerialReader, mpu_line, parse_mpu_line
from polaris_cli.emulated.imu import EmulatedImu


def test_line_round_trip_and_checksum() -> None:
    line = mpu_line(123456, (0, 0, 16384, 131, 0, -131))
    s = parse_mpu_line(line)
    assert s is not None and s.t == 0.123456
    np.testing.assert_allclose(s.acc, [0, 0, 9.80665])
    np.testing.assert_allclose(np.degrees(s.gyro), [1, 0, -1])
    assert parse_mpu_line(line.replace(b"16384", b"16385")) is None
    assert parse_mpu_line(b"garbage\n") is None


def test_reader_streams_level_gravity() -> None:
    with EmulatedImu(rate_hz=500.0) as emu, Mpu6050SerialReader(emu.path) as reader:
        first = reader.wait_first()
        time.sleep(0.2)
        sample, arrived = reader.latest()
        assert reader.samples > 50 and time.monotonic() - arrived < 0.02
        assert abs(np.linalg.norm(sample.acc) - 9.81) < 0.3 and sample.t > first.t
        emu.corrupt(10)
        time.sleep(0.1)
        assert reader.rejected >= 10
