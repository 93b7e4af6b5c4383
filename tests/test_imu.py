"""IMU noise, stationary calibration, the two push detectors and threshold fitting."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from polaris_cli import plugins
from polaris_cli.backends.sim_common import FULL_SCALE, ImuUnit
from polaris_cli.detectors import (
    AccelDetector,
    PushDetector,
    VelocityDetector,
    angle_of,
    make_detector,
)
from polaris_cli.errors import ConfigError, ParameterError, RobotSpecError, UnknownNameError
from polaris_cli.imu import (
    CONDITION_LABELS,
    STATE_LABELS,
    DetectorThresholds,
    ImuCalibration,
    calibrate_stationary,
    circular_mean_deg,
    confusion,
    fit_thresholds,
    gravity_direction,
    holding_orientations,
    optimal_cuts,
    stationary_readings,
)
from polaris_cli.imu_noise import (
    MPU6050,
    NOISE_PRESETS,
    PHIDGET_SPATIAL_PRECISION,
    ImuNoiseModel,
    corrupt,
    noise_preset,
)
from polaris_cli.push import pendulum_force
from polaris_cli.robot import load_robot_folder
from polaris_cli.types import (
    FALL,
    STABLE,
    Direction,
    G,
    ImuSample,
    State,
    Strength,
    push_unit_vector,
)

ROBOT_MASS = 6.9
STRENGTHS_IDX = {s: i for i, s in enumerate(Strength)}

# --------------------------------------------------------------------------- helpers


def walking(duration: float, rng: np.random.Generator, rate: float = 1000.0, noise: float = 0.3):
    """True (acc, gyro) of a walking torso: sway at stride and step frequency + noise."""
    t = np.arange(int(duration * rate)) / rate
    acc = np.zeros((len(t), 3))
    acc[:, 0] = 0.1 * np.sin(2 * np.pi * 1.54 * t)  # fore-aft bob per step
    acc[:, 1] = 0.2 * np.sin(2 * np.pi * 0.77 * t + 0.3)  # lateral sway per stride
    acc[:, 2] = G
    acc += rng.normal(0.0, noise, acc.shape)
    gyro = np.zeros_like(acc)
    gyro[:, 0] = 0.08 * np.sin(2 * np.pi * 0.77 * t)
    gyro[:, 1] = 0.05 * np.sin(2 * np.pi * 1.54 * t)
    gyro += rng.normal(0.0, 0.01, gyro.shape)
    return t, acc, gyro


def add_push(t, acc, angle_deg, amplitude, t0=0.3, duration=0.1, rebound=0.5, ramp=0.005):
    """A trapezoidal push of ``amplitude`` m/s² along the side-hit direction, then a rebound."""
    u = push_unit_vector(angle_deg)[:2]
    up = np.clip((t - t0) / ramp, 0, 1) * np.clip((t0 + duration - t) / ramp, 0, 1)
    t1 = t0 + duration
    back = np.clip((t - t1) / ramp, 0, 1) * np.clip((t1 + duration - t) / ramp, 0, 1)
    prof = amplitude * (up - rebound * back)
    acc = acc.copy()
    acc[:, :2] += prof[:, None] * u
    return acc


def stream(acc, gyro, rng, model: ImuNoiseModel = PHIDGET_SPATIAL_PRECISION, rate=1000.0):
    m = ImuNoiseModel(**{**model.__dict__, "sample_rate": rate})
    return m.samples(acc, gyro, rng)


def push_trial(angle, strength: Strength, rng, gain=1.0, rate=1000.0, model=None):
    amp = gain * pendulum_force(strength.value) / ROBOT_MASS
    t, acc, gyro = walking(0.9, rng, rate)
    acc = add_push(t, acc, angle, amp)
    return stream(acc, gyro, rng, model or PHIDGET_SPATIAL_PRECISION, rate)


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


# --------------------------------------------------------------------------- calibration


def test_gravity_direction_signs() -> None:
    np.testing.assert_allclose(gravity_direction(0, 0), [0, 0, 1])
    # tilted forward: reads negative x; rolled (left side up): reads +y
    np.testing.assert_allclose(gravity_direction(0, math.pi / 2), [-1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(gravity_direction(math.pi / 2, 0), [0, 1, 0], atol=1e-12)


def _stationary_poses(model, orientations, n, rng, g=G):
    return stationary_readings(model, orientations, n, rng, gravity=g)


@pytest.mark.parametrize("model", [PHIDGET_SPATIAL_PRECISION, MPU6050])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_bias_recovered_within_3_sigma_over_root_n(model: ImuNoiseModel, seed: int) -> None:
    rng = np.random.default_rng(seed)
    n = 2800
    unit = model.with_bias([0.12, -0.07, 0.2], [0.004, -0.002, 0.006])
    orient = holding_orientations()
    cal = calibrate_stationary(_stationary_poses(unit, orient, n, rng), orient)
    sigma = np.array(model.acc_noise)
    err = np.abs(cal.acc_bias - np.array(unit.acc_bias))
    assert np.all(err < 3 * sigma / math.sqrt(n)), (err, sigma / math.sqrt(n))
    gerr = np.abs(cal.gyro_bias - np.array(unit.gyro_bias))
    assert np.all(gerr < 3 * np.array(model.gyro_noise) / math.sqrt(n))
    assert cal.gravity == pytest.approx(G, abs=3 * sigma[0] / math.sqrt(n) * 3)
    np.testing.assert_allclose(cal.acc_noise, sigma, rtol=0.05)
    np.testing.assert_allclose(cal.gyro_noise, model.gyro_noise, rtol=0.05)
    # the reported standard error is honest: below σ/√n here, and covers the error
    assert np.all(cal.acc_bias_stderr < sigma / math.sqrt(n))
    assert np.all(err < 4 * cal.acc_bias_stderr)
    assert cal.n_samples == 3 * n and cal.n_poses == 3
    assert cal.sample_rate == pytest.approx(1000.0)


def test_thesis_style_small_tilts_and_sphere_fit() -> None:
    rng = np.random.default_rng(11)
    unit = MPU6050.with_bias([0.3, -0.4, 0.5], [0.0, 0.0, 0.0])
    # level, 30 deg forward, 30 deg sideways: solvable with known angles
    orient = [(0.0, 0.0), (0.0, math.radians(30)), (math.radians(30), 0.0)]
    cal = calibrate_stationary(_stationary_poses(unit, orient, 2800, rng), orient)
    assert np.all(np.abs(cal.acc_bias - unit.acc_bias) < 4 * cal.acc_bias_stderr + 1e-12)
    assert cal.gravity == pytest.approx(G, abs=0.02)
    # six faces, orientations unknown: sphere fit
    six = [
        (0, 0),
        (math.pi, 0),
        (0, math.pi / 2),
        (0, -math.pi / 2),
        (math.pi / 2, 0),
        (-math.pi / 2, 0),
    ]
    cal2 = calibrate_stationary(_stationary_poses(unit, six, 1000, rng))
    np.testing.assert_allclose(cal2.acc_bias, unit.acc_bias, atol=0.01)
    assert cal2.gravity == pytest.approx(G, abs=0.01)


def test_calibration_needs_enough_poses() -> None:
    rng = np.random.default_rng(0)
    level = _stationary_poses(PHIDGET_SPATIAL_PRECISION, [(0, 0)], 100, rng)
    with pytest.raises(ParameterError, match="poses"):
        calibrate_stationary(level)
    with pytest.raises(ParameterError, match="separate bias from gravity"):
        calibrate_stationary(level, [(0.0, 0.0)])
    # with |g| given, one level pose is enough
    cal = calibrate_stationary(level, [(0.0, 0.0)], gravity=G)
    assert cal.gravity == G and np.all(np.abs(cal.acc_bias) < 1e-3)
    with pytest.raises(ParameterError):
        calibrate_stationary([])
    with pytest.raises(ParameterError, match="one per pose"):
        calibrate_stationary(level, [(0.0, 0.0), (0.0, 1.0)])


def test_calibration_json_round_trip(tmp_path: Path) -> None:
    rng = np.random.default_rng(5)
    orient = holding_orientations()
    unit = PHIDGET_SPATIAL_PRECISION.with_bias([0.01, 0.02, -0.03], [0.001, 0.0, 0.0])
    th = DetectorThresholds(onset=1.2, source="test")
    cal = calibrate_stationary(
        _stationary_poses(unit, orient, 300, rng), orient, device="phidget", thresholds=th
    )
    path = cal.save(tmp_path / "sub" / "imu.json")
    back = ImuCalibration.load(path)
    np.testing.assert_allclose(back.acc_bias, cal.acc_bias)
    np.testing.assert_allclose(back.gyro_noise, cal.gyro_noise)
    assert back.gravity == cal.gravity and back.device == "phidget"
    assert back.thresholds == cal.thresholds
    assert json.loads(path.read_text())["format"] == "polaris-imu-calibration"
    assert not list(path.parent.glob("*.tmp"))


@pytest.mark.parametrize(
    ("mutate", "key"),
    [
        (lambda d: d.pop("acc_bias"), "acc_bias"),
        (lambda d: d.update(acc_bias=[1, 2]), "acc_bias"),
        (lambda d: d.update(gyro_bias="zero"), "gyro_bias"),
        (lambda d: d.update(gravity=-9.8), "gravity"),
        (lambda d: d.update(format="other"), "format"),
        (lambda d: d.update(version=99), "version"),
        (lambda d: d["thresholds"].update(onset="high"), "thresholds.onset"),
        (lambda d: d["thresholds"]["strength_cuts"].update(up=[1, 2]), "strength_cuts.up"),
        (lambda d: d["thresholds"]["strength_cuts"].update(back=[3, 2]), "strength_cuts.back"),
    ],
)
def test_malformed_calibration_names_file_and_key(tmp_path: Path, mutate, key: str) -> None:
    d = ImuCalibration.identity().to_dict()
    mutate(d)
    path = tmp_path / "imu.json"
    path.write_text(json.dumps(d))
    with pytest.raises(ConfigError) as err:
        ImuCalibration.load(path)
    msg = str(err.value)
    assert str(path) in msg and key in msg and ";" in msg  # file, key, fix


def test_partial_thresholds_keep_defaults_for_missing_sides() -> None:
    th = DetectorThresholds.from_dict(
        {"strength_cuts": {"front": [4.0, 5.0]}, "direction_centers_deg": {"left": 280.0}}
    )
    assert th.strength_cuts["front"] == (4.0, 5.0)
    assert th.strength_cuts["back"] == DetectorThresholds().strength_cuts["back"]
    assert th.direction_centers_deg == {"back": 0.0, "right": 90.0, "front": 180.0, "left": 280.0}
    assert th.classify_strength(Direction.FRONT, 4.5) is Strength.MEDIUM
    assert th.classify_direction(300.0) is Direction.LEFT


def test_missing_and_broken_files(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="not found.*calibrate-imu"):
        ImuCalibration.load(tmp_path / "nope.json")
    bad = tmp_path / "bad.json"
    bad.write_text("{ not json")
    with pytest.raises(ConfigError, match="not valid JSON"):
        ImuCalibration.load(bad)
    bad.write_text("[1, 2]")
    with pytest.raises(ConfigError, match="JSON object"):
        ImuCalibration.load(bad)


# --------------------------------------------------------------------------- accel detector


def test_angle_convention_matches_push_unit_vector() -> None:
    for a in (0.0, 90.0, 180.0, 270.0, 33.0):
        u = push_unit_vector(a)
        assert angle_of(u[0], u[1]) == pytest.approx(a % 360.0)
    assert angle_of(1.0, 0.0) == 0.0  # +x: hit on the back
    assert angle_of(0.0, 1.0) == 90.0  # +y: hit on the right


@pytest.mark.parametrize("direction", list(Direction))
@pytest.mark.parametrize("strength", list(Strength))
def test_accel_detector_classifies_each_condition(direction: Direction, strength: Strength):
    rng = np.random.default_rng(int(direction.value) * 10 + STRENGTHS_IDX[strength])
    det = AccelDetector()
    events = det.run(push_trial(direction.value, strength, rng))
    assert len(events) == 1, events
    ev = events[0]
    assert ev.state == State("push", direction, strength)
    assert abs((ev.angle_deg - direction.value + 180) % 360 - 180) < 10
    assert 0.3 < ev.t < 0.3 + 0.1  # detected while the push is still on
    assert det.last_onset_t is not None and 0.3 <= det.last_onset_t < ev.t
    # the peak includes the walking sway (0.2 m/s²) and filtered noise
    assert ev.magnitude == pytest.approx(pendulum_force(strength.value) / ROBOT_MASS, abs=0.4)


def test_accel_detector_silent_on_a_minute_of_walking() -> None:
    rng = np.random.default_rng(42)
    _, acc, gyro = walking(60.0, rng)
    det = AccelDetector()
    assert det.run(stream(acc, gyro, rng)) == []
    assert det.state == STABLE
    # the same noise with the onset lowered below it does fire: the test can fail
    rng = np.random.default_rng(42)
    _, acc, gyro = walking(10.0, rng)
    assert AccelDetector(thresholds=DetectorThresholds(onset=0.3)).run(stream(acc, gyro, rng))


def test_accel_detector_with_biased_mpu_and_calibration() -> None:
    rng = np.random.default_rng(9)
    unit = MPU6050.draw_unit(rng)
    orient = holding_orientations()
    cal = calibrate_stationary(_stationary_poses(unit, orient, 2800, rng), orient)
    det = AccelDetector(cal)
    t, acc, gyro = walking(0.9, rng)
    acc = add_push(t, acc, Direction.LEFT.value, pendulum_force(0.4) / ROBOT_MASS)
    events = det.run(unit.samples(acc, gyro, rng))
    assert [e.state.name for e in events] == ["left-medium"]


def test_state_holds_then_returns_to_stable_and_reset_clears() -> None:
    rng = np.random.default_rng(1)
    samples = push_trial(Direction.FRONT.value, Strength.STRONG, rng)
    det = AccelDetector(refractory=0.3)
    states = []
    for s in samples:
        det.update(s)
        states.append(det.state)
    assert states[0] == STABLE
    assert State("push", Direction.FRONT, Strength.STRONG) in states
    assert states[-1] == STABLE
    det.reset()
    assert det.state == STABLE and det.tilt_deg == 0.0


def test_two_pushes_give_two_events() -> None:
    rng = np.random.default_rng(2)
    t, acc, gyro = walking(2.0, rng)
    acc = add_push(t, acc, 0.0, 3.9, t0=0.3)
    acc = add_push(t, acc, 90.0, 2.3, t0=1.4)
    events = AccelDetector().run(stream(acc, gyro, rng))
    assert [e.state.name for e in events] == ["back-strong", "right-light"]


def test_works_at_the_100_hz_control_rate() -> None:
    rng = np.random.default_rng(4)
    samples = push_trial(Direction.RIGHT.value, Strength.MEDIUM, rng, rate=100.0)
    events = AccelDetector().run(samples)
    assert [e.state.name for e in events] == ["right-medium"]


def _tilting(rate: float, final_deg: float, axis: int, sign: float, duration: float = 1.0):
    """A torso tipping steadily about x or y; returns IMU samples (no noise)."""
    n = int(2 * rate)
    t = np.arange(n) / rate
    ang = np.clip(t / duration, 0, 1) * math.radians(final_deg) * sign
    rate_v = np.where(t < duration, math.radians(final_deg) * sign / duration, 0.0)
    acc = np.zeros((n, 3))
    gyro = np.zeros((n, 3))
    for i, a in enumerate(ang):
        acc[i] = G * (gravity_direction(a, 0.0) if axis == 0 else gravity_direction(0.0, a))
        gyro[i, axis] = rate_v[i]
    return [ImuSample(t[i], acc[i], gyro[i]) for i in range(n)]


@pytest.mark.parametrize("use_gyro", [True, False])
def test_fall_state_from_tilt(use_gyro: bool) -> None:
    # pitching forward 70 deg (as after a hit on the back): fall, tipping toward 0 deg
    det = AccelDetector(use_gyro=use_gyro)
    events = det.run(_tilting(1000.0, 70.0, axis=1, sign=1.0))
    falls = [e for e in events if e.state == FALL]
    assert len(falls) == 1
    assert abs((falls[0].angle_deg + 180) % 360 - 180) < 10
    assert det.state == FALL and det.tilt_deg > 50
    # rolling so that the top goes to +y (hit on the right): -roll about x
    det = AccelDetector(use_gyro=use_gyro)
    falls = [e for e in det.run(_tilting(1000.0, 70.0, axis=0, sign=-1.0)) if e.state == FALL]
    assert len(falls) == 1 and abs(falls[0].angle_deg - 90) < 10


def test_no_fall_when_leaning_less_than_threshold() -> None:
    det = AccelDetector()
    det.run(_tilting(1000.0, 20.0, axis=1, sign=-1.0))
    assert det.state == STABLE
    assert det.tilt_deg == pytest.approx(20.0, abs=1.0)


# --------------------------------------------------------------------------- velocity detector


@pytest.mark.parametrize(("amp", "name"), [(11.5, "light"), (15.0, "medium"), (19.0, "strong")])
@pytest.mark.parametrize("direction", [Direction.BACK, Direction.LEFT])
def test_velocity_detector_linear_thresholds(amp: float, name: str, direction: Direction):
    # a 0.1 s push of amp m/s² gives a bit under amp*0.1 m/s (ramps, leak):
    # about 1.05 / 1.35 / 1.7 m/s against the 0.9 / 1.2 / 1.4 m/s thresholds
    rng = np.random.default_rng(int(amp * 10) + int(direction.value))
    t, acc, gyro = walking(1.5, rng)
    acc = add_push(t, acc, direction.value, amp, rebound=0.0)
    det = VelocityDetector(window=0.1)
    events = det.run(stream(acc, gyro, rng))
    assert [e.state.name for e in events] == [f"{direction.label}-{name}"]
    assert events[0].magnitude == pytest.approx(amp * 0.1, rel=0.15)


def test_velocity_detector_quiet_walk_and_small_push() -> None:
    rng = np.random.default_rng(8)
    t, acc, gyro = walking(60.0, rng)
    det = VelocityDetector()
    assert det.run(stream(acc, gyro, rng)) == []
    # a thesis-sized push on a 6.9 kg robot (Δv ≈ 0.3 m/s) stays under 0.9 m/s
    rng = np.random.default_rng(8)
    t, acc, gyro = walking(1.5, rng)
    acc = add_push(t, acc, 0.0, 3.1, rebound=0.0)
    assert VelocityDetector().run(stream(acc, gyro, rng)) == []


def test_velocity_detector_angular_bins() -> None:
    # 120 °/s forward pitch for 60 ms: bin 2 = medium, tipping forward = hit on the back
    rate = 1000.0
    n = 800
    t = np.arange(n) / rate
    gyro = np.zeros((n, 3))
    gyro[(t > 0.3) & (t < 0.36), 1] = math.radians(120.0)
    acc = np.tile([0.0, 0.0, G], (n, 1))
    samples = [ImuSample(t[i], acc[i], gyro[i]) for i in range(n)]
    events = VelocityDetector().run(samples)
    assert [e.state.name for e in events] == ["back-medium"]
    gyro[(t > 0.3) & (t < 0.36), 1] = 0.0
    gyro[(t > 0.3) & (t < 0.36), 0] = math.radians(-170.0)  # top toward +y: hit on the right
    samples = [ImuSample(t[i], acc[i], gyro[i]) for i in range(n)]
    assert [e.state.name for e in VelocityDetector().run(samples)] == ["right-strong"]


def test_detectors_by_name_share_the_interface() -> None:
    for name in ("accel", "velocity"):
        det = make_detector(name)
        assert isinstance(det, PushDetector) and det.state == STABLE
    with pytest.raises(UnknownNameError, match="accel"):
        make_detector("magic")
    with pytest.raises(ParameterError):
        AccelDetector(window=-1.0)


# --------------------------------------------------------------------------- fitting


def test_optimal_cuts_hand_example() -> None:
    c1, c2, ok = optimal_cuts([1, 2, 3, 4, 5, 6], [0, 0, 1, 1, 2, 2])
    assert (c1, c2, ok) == (2.5, 4.5, 6)
    # one outlier: the best split keeps 5 of 6 right
    c1, c2, ok = optimal_cuts([1, 2, 3, 4, 5, 6], [0, 1, 0, 1, 2, 2])
    assert ok == 5 and c2 == 4.5
    # a light outlier far up: cut c2 ignores it rather than misplacing both cuts
    c1, c2, ok = optimal_cuts([1, 1.1, 2, 2.1, 3, 3.1, 9], [0, 0, 1, 1, 2, 2, 0])
    assert ok == 6 and 1.1 < c1 < 2 and 2.1 < c2 < 3
    # brute force agrees on random data
    rng = np.random.default_rng(0)
    vals = rng.normal([1, 2, 3], 0.6, (30, 3)).ravel()
    cls = np.tile([0, 1, 2], 30)
    _, _, ok = optimal_cuts(vals, cls)
    cands = np.concatenate([[-99.0], np.sort(vals) + 1e-9])
    brute = max(
        int(np.sum(np.digitize(vals, [a, b]) == cls)) for a in cands for b in cands if a <= b
    )
    assert ok == brute
    with pytest.raises(ParameterError):
        optimal_cuts([], [])


def test_circular_mean() -> None:
    assert circular_mean_deg([350.0, 10.0]) == pytest.approx(0.0, abs=1e-9)
    assert circular_mean_deg([80.0, 100.0]) == pytest.approx(90.0)


def _synthetic_features(rng, n_per_state, gain, offset):
    feats = []
    for d in Direction:
        for s in Strength:
            amp = gain[d.label] * pendulum_force(s.value) / ROBOT_MASS
            for _ in range(n_per_state):
                peak = amp * (1 + 0.05 * rng.standard_normal())
                angle = (d.value + offset[d.label] + 6 * rng.standard_normal()) % 360
                feats.append((d, s, peak, angle))
    return feats


def _accuracy(th: DetectorThresholds, feats) -> float:
    truth, pred = [], []
    for d, s, peak, angle in feats:
        dd = th.classify_direction(angle)
        pred.append(State("push", dd, th.classify_strength(dd, peak)))
        truth.append(State("push", d, s))
    return confusion(truth, pred).accuracy


def test_fit_thresholds_learns_gain_and_angle_offsets() -> None:
    rng = np.random.default_rng(0)
    # front pushes read 1.6x (batteries on the back), sides 1.3x; angles skewed by walking
    gain = {"back": 1.2, "right": 1.3, "front": 1.6, "left": 1.3}
    offset = {"back": 25.0, "right": -30.0, "front": 20.0, "left": 28.0}
    train = _synthetic_features(rng, 150, gain, offset)
    test = _synthetic_features(rng, 150, gain, offset)
    fitted = fit_thresholds(train)
    assert fitted.source == "fit" and fitted.n_pushes == 1800
    for d in Direction:
        expect = (d.value + offset[d.label]) % 360
        assert abs((fitted.direction_centers_deg[d.label] - expect + 180) % 360 - 180) < 2
    default_acc = _accuracy(DetectorThresholds(), test)
    fitted_acc = _accuracy(fitted, test)
    assert fitted_acc > 0.9
    assert fitted_acc > default_acc + 0.2
    pooled = fit_thresholds(train, per_direction=False)
    assert len(set(pooled.strength_cuts.values())) == 1
    assert _accuracy(pooled, test) < fitted_acc


def test_detector_calibration_loop_end_to_end() -> None:
    # the torso reads 1.4x the rigid-body estimate: defaults get strengths wrong,
    # thresholds fitted from detector output on labelled pushes get them right
    def trials(seed, n):
        rng = np.random.default_rng(seed)
        out = []
        for d in Direction:
            for s in Strength:
                for _ in range(n):
                    out.append((d, s, push_trial(d.value, s, rng, gain=1.4, rate=250.0)))
        return out

    def run(th, data):
        truth, pred, feats = [], [], []
        for d, s, samples in data:
            evs = [e for e in AccelDetector(thresholds=th).run(samples) if e.state.kind == "push"]
            truth.append(State("push", d, s))
            pred.append(evs[0].state if evs else None)
            if evs:
                feats.append((d, s, evs[0].magnitude, evs[0].angle_deg))
        return confusion(truth, pred), feats

    before, feats = run(DetectorThresholds(), trials(100, 6))
    fitted = fit_thresholds(feats)
    after, _ = run(fitted, trials(200, 4))
    assert before.accuracy < 0.8
    assert before.accuracy_by("direction") == 1.0
    assert after.accuracy >= 0.95


def test_confusion_tables() -> None:
    truth = ["back-light", "back-light", "front-strong", "stable"]
    pred = ["back-light", "back-medium", "left-strong", None]
    c = confusion(truth, pred)
    assert c.labels == STATE_LABELS and len(c.labels) == 14
    assert c.total == 4 and c.accuracy == pytest.approx(0.5)
    i = STATE_LABELS.index
    assert c.matrix[i("back-light"), i("back-medium")] == 1
    assert c.accuracy_by("direction") == pytest.approx(0.75)
    assert c.accuracy_by("strength") == pytest.approx(0.75)
    assert c.recall()["back-light"] == pytest.approx(0.5)
    assert math.isnan(c.recall()["fall"])
    d = c.to_dict()
    json.dumps(d)  # serialisable
    c12 = confusion(truth[:3], ["back-light", None, "front-strong"], labels=CONDITION_LABELS)
    assert len(CONDITION_LABELS) == 12 and c12.labels[-1] == "stable"
    assert c12.accuracy == pytest.approx(2 / 3)
    with pytest.raises(ParameterError):
        confusion(["back-light"], [])
    with pytest.raises(ParameterError, match="not one of the states"):
        confusion(["sideways"], ["stable"])


# --------------------------------------------------------------------------- filter settings


def test_filter_settings_come_from_the_calibration_file(tmp_path: Path) -> None:
    th = DetectorThresholds(onset=0.4, lowpass_tau_s=0.02, window_s=0.06,
                            template_shift_s=0.01, template_adapt=0.5)
    cal = ImuCalibration.identity(th)
    back = ImuCalibration.load(cal.save(tmp_path / "c.json"))
    assert back.thresholds.to_dict() == th.to_dict()
    det = AccelDetector(back)
    assert det.lowpass_tau == 0.02 and det.window == 0.06 and det.adapt == 0.5
    # explicit arguments still win
    assert AccelDetector(back, lowpass_tau=0.0, window=0.01).window == 0.01
    # old files without the keys read the defaults
    d = json.loads((tmp_path / "c.json").read_text())
    for k in ("lowpass_tau_s", "window_s", "template_shift_s", "template_adapt"):
        del d["thresholds"][k]
    del d["walk_template"]
    (tmp_path / "old.json").write_text(json.dumps(d))
    old = ImuCalibration.load(tmp_path / "old.json")
    assert old.thresholds.window_s == DetectorThresholds().window_s
    assert old.walk_template is None
    d["thresholds"]["window_s"] = -1
    (tmp_path / "bad.json").write_text(json.dumps(d))
    with pytest.raises(ConfigError, match="window_s"):
        ImuCalibration.load(tmp_path / "bad.json")
    with pytest.raises(ParameterError, match="adapt"):
        AccelDetector(adapt=2.0)


def test_start_walk_sets_the_template_clock() -> None:
    from polaris_cli.imu import WalkTemplate

    rate = 100.0
    steady = np.zeros((50, 2))
    startup = np.zeros((50, 2))
    startup[20:30, 1] = 3.0  # the walk reads 3 m/s^2 left at 0.2-0.3 s after its start
    cal = ImuCalibration.identity(DetectorThresholds(onset=1.0)).with_walk_template(
        WalkTemplate(rate, 0.5, startup, steady))
    t = np.arange(100) / rate
    acc = np.zeros((100, 3))
    acc[:, 2] = G
    acc[20:30, 1] = 3.0
    samples = [ImuSample(float(t[i]), acc[i], np.zeros(3)) for i in range(100)]
    assert AccelDetector(cal).run(samples) == []  # expected: no event
    det = AccelDetector(cal)
    det.start_walk(-0.1)  # the walk started earlier: the template is 0.1 s off
    assert det.run(samples)


def test_a_template_at_another_rate_warns() -> None:
    from polaris_cli.imu import WalkTemplate

    cal = ImuCalibration.identity().with_walk_template(
        WalkTemplate(500.0, 0.5, np.zeros((10, 2)), np.zeros((250, 2))))
    acc = np.array([0.0, 0.0, G])
    samples = [ImuSample(i * 0.01, acc, np.zeros(3)) for i in range(5)]  # 100 Hz
    with pytest.warns(UserWarning, match="walk template was recorded at 500 Hz"):
        AccelDetector(cal).run(samples)


def test_a_low_rate_template_is_searched_between_its_samples() -> None:
    """A footfall 4 ms off the 100 Hz template's sample clock: the jitter search looks
    between samples (every 2 ms), as a 500 Hz template is searched, so the residual is
    the interpolation error, not the sample spacing's; 500 Hz and faster unchanged."""
    from polaris_cli.imu import WalkTemplate

    rate, period = 100.0, 0.5
    t_tm = np.arange(int(period * rate)) / rate
    wave = np.stack([np.zeros_like(t_tm), 2.0 * np.sin(2 * np.pi * 4.0 * t_tm)], axis=1)
    th = DetectorThresholds(onset=1.0, template_shift_s=0.01, template_adapt=0.0)
    cal = ImuCalibration.identity(th).with_walk_template(
        WalkTemplate(rate, period, np.zeros((0, 2)), wave))
    det = AccelDetector(cal)
    assert det._sub == 5 and det.shift == 1
    for fast in (500.0, 1000.0):
        tm = WalkTemplate(fast, period, np.zeros((0, 2)), np.zeros((int(period * fast), 2)))
        assert AccelDetector(ImuCalibration.identity(th).with_walk_template(tm))._sub == 1
    late = 0.004  # the reading is the wave 4 ms late (on the 2 ms grid)
    residual = []
    for k, t in enumerate(t_tm):
        ay = 2.0 * math.sin(2 * math.pi * 4.0 * (t - late))
        ex, ey = wave[k]
        ex, ey = det._nearest(0.0, ay, ex, ey, k)
        residual.append(abs(ay - ey))
    spacing_only = max(abs(2.0 * math.sin(2 * math.pi * 4.0 * (t - late)) - wave[k, 1])
                       for k, t in enumerate(t_tm))
    assert max(residual[1:]) < 0.1 * spacing_only  # (sample 0 has no sample before it)
