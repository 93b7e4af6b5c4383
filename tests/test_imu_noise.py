"""The IMU noise models (polaris_cli/imu_noise.py): data files, presets, statistics."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from polaris_cli import plugins
from polaris_cli.backends.sim_common import FULL_SCALE, ImuUnit
from polaris_cli.errors import ConfigError, ParameterError, RobotSpecError, UnknownNameError
from polaris_cli.imu_noise import (
    MPU6050,
    NOISE_PRESETS,
    PHIDGET_SPATIAL_PRECISION,
    ImuNoiseModel,
    corrupt,
    noise_preset,
)
from polaris_cli.robot import load_robot_folder
from polaris_cli.types import (
    G,
)

# --------------------------------------------------------------------------- noise model


def test_presets_have_their_datasheet_noise() -> None:
    p = noise_preset("phidget_spatial_precision")
    assert p.acc_noise[0] == pytest.approx(280e-6 * 9.80665)
    assert p.gyro_noise[1] == pytest.approx(math.radians(0.095))
    m = noise_preset("mpu6050")
    assert m.acc_noise[2] == pytest.approx(400e-6 * 9.80665 * math.sqrt(94))
    assert math.degrees(m.gyro_noise[0]) == pytest.approx(0.05, abs=0.002)  # 0.05 °/s-rms
    assert m.acc_bias_range[2] > m.acc_bias_range[0]  # z offset spread is larger
    with pytest.raises(UnknownNameError, match="bno055, mpu6050, phidget_spatial_precision"):
        noise_preset("nope")


MICRO_G = 1e-6 * 9.80665
DEG = math.pi / 180.0


def test_presets_from_data_are_bit_identical() -> None:
    """The two thesis IMUs moved from code to polaris_cli/data/imus: the numbers are the
    very floats the code computed."""
    p = noise_preset("phidget_spatial_precision")
    assert p is PHIDGET_SPATIAL_PRECISION
    assert (p.name, p.sample_rate) == ("phidget_spatial_precision", 1000.0)
    assert p.acc_noise == (280 * MICRO_G,) * 3 and p.gyro_noise == (0.095 * DEG,) * 3
    assert p.acc_bias_range == (5000 * MICRO_G,) * 3
    assert p.gyro_bias_range == (0.5 * DEG,) * 3
    assert p.source == ("Phidgets 1044_0 spec (280 ug, 0.095 deg/s white noise); "
                        "bias ranges estimated")
    m = noise_preset("mpu6050")
    assert m is MPU6050 and (m.name, m.sample_rate) == ("mpu6050", 1000.0)
    assert m.acc_noise == (400 * MICRO_G * math.sqrt(94.0),) * 3
    assert m.gyro_noise == (0.005 * DEG * math.sqrt(98.0),) * 3
    assert m.acc_bias_range == (50e3 * MICRO_G, 50e3 * MICRO_G, 80e3 * MICRO_G)
    assert m.gyro_bias_range == (20.0 * DEG,) * 3
    assert m.source == "InvenSense PS-MPU-6000A-00: 400 ug/rtHz, 0.005 deg/s/rtHz, DLPF 94/98 Hz"
    assert FULL_SCALE["phidget_spatial_precision"] == (8 * 9.80665, math.radians(2000))
    assert FULL_SCALE["mpu6050"] == (2 * 9.80665, math.radians(250))


def test_bno055_sigma_is_density_times_root_bandwidth() -> None:
    """BST-BNO055-DS000: 150 µg/√Hz over the 62.5 Hz accel bandwidth, 0.014 °/s/√Hz over
    the 32 Hz gyro bandwidth, read at its 100 Hz fusion output rate."""
    b = noise_preset("bno055")
    assert b.sample_rate == 100.0
    np.testing.assert_allclose(b.acc_noise, [150e-6 * 9.80665 * math.sqrt(62.5)] * 3, rtol=1e-12)
    np.testing.assert_allclose(b.gyro_noise, [math.radians(0.014) * math.sqrt(32.0)] * 3,
                               rtol=1e-12)
    assert b.acc_noise[0] == pytest.approx(1.186e-3 * 9.80665, rel=1e-3)  # 1.19 mg
    assert math.degrees(b.gyro_noise[0]) == pytest.approx(0.0792, rel=1e-3)
    np.testing.assert_allclose(b.acc_bias_range, [0.080 * 9.80665] * 3, rtol=1e-12)  # ±80 mg
    np.testing.assert_allclose(b.gyro_bias_range, [math.radians(1.0)] * 3, rtol=1e-12)
    np.testing.assert_allclose(FULL_SCALE["bno055"], (4 * 9.80665, math.radians(2000)))
    assert set(NOISE_PRESETS) == {"bno055", "mpu6050", "phidget_spatial_precision"}
    assert NOISE_PRESETS["bno055"] is b and "nope" not in NOISE_PRESETS


def test_the_simulator_reads_a_bno055(polaris_spec) -> None:
    from polaris_cli.backends.fake import FakeBackend
    from polaris_cli.surfaces import load_surface

    be = FakeBackend(imu_model="bno055")
    be.reset(polaris_spec, load_surface("concrete"), seed=1)
    assert be.noise is not None and be.noise.name == "bno055"
    assert be.noise.acc_noise == noise_preset("bno055").at_rate(be.imu_rate).acc_noise
    unit = ImuUnit.draw("bno055", np.random.default_rng(0), None, 1000.0, 1e-3)
    assert unit.every == 10 and unit.dt == pytest.approx(0.01)  # its 100 Hz
    assert unit.full_scale == FULL_SCALE["bno055"]


TEAM_IMU = """
[imu]
name = "team_imu"
description = "our board"
source = "our bench test"
sample_rate_hz = 500.0

[accel]
noise_ug = [100, 100, 200]
bias_range_mg = 10

[gyro]
noise_density_deg_s_rthz = 0.01
bandwidth_hz = 25.0
bias_range_deg_s = 2.0
"""


@pytest.fixture
def team_imu(tmp_path: Path):
    path = tmp_path / "team_imu.toml"
    path.write_text(TEAM_IMU)

    class TeamImu:
        @plugins.hookimpl
        def polaris_register(self, registry: plugins.Registry) -> None:
            registry.add_imu("team_imu", path, "our board")

    plugins.register_plugin(TeamImu(), "team_imu_plugin")
    yield path
    plugins.unregister_plugin("team_imu_plugin")


def test_plugin_imu_is_usable_by_name(team_imu: Path, robot_copy: Path) -> None:
    reg = plugins.get_registry()
    assert reg.entries["imu"]["team_imu"].plugin == "team_imu_plugin"
    m = noise_preset("team_imu")
    assert m.sample_rate == 500.0 and m.acc_noise == (100 * MICRO_G, 100 * MICRO_G, 200 * MICRO_G)
    assert m.gyro_noise == (0.01 * DEG * math.sqrt(25.0),) * 3
    assert "team_imu" not in FULL_SCALE  # no full scale in the file: never saturates
    assert ImuUnit.draw("team_imu", np.random.default_rng(0), None, 1000.0, 1e-3).every == 2
    toml = robot_copy / "robot.toml"
    toml.write_text(toml.read_text().replace('model = "phidget_spatial_precision"',
                                             'model = "team_imu"'))
    assert load_robot_folder(robot_copy).imu_model == "team_imu"
    plugins.unregister_plugin("team_imu_plugin")
    with pytest.raises(UnknownNameError):
        noise_preset("team_imu")


@pytest.mark.parametrize("edit,key", [
    (("noise_ug = [100, 100, 200]", "noise = 1"), "[accel]"),
    (("bandwidth_hz = 25.0", "bandwidth_hz = 0"), "[gyro.bandwidth_hz]"),
    (("noise_ug = [100, 100, 200]", "noise_ug = [1, 2]"), "[accel.noise_ug]"),
    (('name = "team_imu"', 'name = "other"'), "[imu.name]"),
    (("bias_range_mg = 10", "bias_range_mg = 10\nfull_scale_g = 4"), "[gyro.full_scale_deg_s]"),
])
def test_bad_imu_file_names_file_and_key(team_imu: Path, edit, key) -> None:
    team_imu.write_text(TEAM_IMU.replace(*edit))
    with pytest.raises(ConfigError) as e:
        noise_preset("team_imu")
    assert str(team_imu) in str(e.value) and key in str(e.value)


@pytest.mark.parametrize("model", ["ideal", "none", "bno055", "mpu6050"])
def test_robot_toml_takes_every_imu_name(robot_copy: Path, model: str) -> None:
    toml = robot_copy / "robot.toml"
    toml.write_text(toml.read_text().replace('model = "phidget_spatial_precision"',
                                             f'model = "{model}"'))
    assert load_robot_folder(robot_copy).imu_model == model


def test_unknown_imu_model_is_refused_at_load(robot_copy: Path) -> None:
    toml = robot_copy / "robot.toml"
    text = toml.read_text()
    assert 'model = "phidget_spatial_precision"' in text
    toml.write_text(text.replace('model = "phidget_spatial_precision"', 'model = "nope"'))
    with pytest.raises(RobotSpecError) as e:
        load_robot_folder(robot_copy)
    assert e.value.key == "imu.model"
    msg = str(e.value)
    assert "unknown IMU model 'nope'" in msg and str(toml) in msg
    assert "bno055, ideal, mpu6050, none, phidget_spatial_precision" in msg


def test_corrupt_is_seeded_and_has_the_right_statistics() -> None:
    model = MPU6050.with_bias([0.1, -0.2, 0.3], [0.01, 0.0, -0.02])
    n = 20000
    acc_true = np.tile([0.0, 0.0, G], (n, 1))
    a1, g1 = corrupt(model, acc_true, np.zeros((n, 3)), 7)
    a2, g2 = corrupt(model, acc_true, np.zeros((n, 3)), np.random.default_rng(7))
    np.testing.assert_array_equal(a1, a2)
    np.testing.assert_array_equal(g1, g2)
    se = np.array(model.acc_noise) / math.sqrt(n)
    assert np.all(np.abs(a1.mean(axis=0) - acc_true[0] - [0.1, -0.2, 0.3]) < 4 * se)
    np.testing.assert_allclose(a1.std(axis=0), model.acc_noise, rtol=0.05)
    np.testing.assert_allclose(g1.std(axis=0), model.gyro_noise, rtol=0.05)


def test_at_rate_keeps_noise_density() -> None:
    slow = PHIDGET_SPATIAL_PRECISION.at_rate(250.0)
    assert slow.sample_rate == 250.0 and slow.dt == pytest.approx(0.004)
    assert slow.acc_noise[0] == pytest.approx(PHIDGET_SPATIAL_PRECISION.acc_noise[0] / 2)
    with pytest.raises(ParameterError):
        PHIDGET_SPATIAL_PRECISION.at_rate(0.0)
    with pytest.raises(ParameterError):
        PHIDGET_SPATIAL_PRECISION.at_rate(-5.0)


def test_draw_unit_stays_in_range_and_rejects_bad_models() -> None:
    rng = np.random.default_rng(3)
    for _ in range(20):
        u = MPU6050.draw_unit(rng)
        assert np.all(np.abs(u.acc_bias) <= np.array(MPU6050.acc_bias_range))
        assert np.all(np.abs(u.gyro_bias) <= np.array(MPU6050.gyro_bias_range))
    with pytest.raises(ParameterError):
        ImuNoiseModel("x", 0.0, (0, 0, 0), (0, 0, 0))
    with pytest.raises(ParameterError):
        ImuNoiseModel("x", 100.0, (-1, 0, 0), (0, 0, 0))


