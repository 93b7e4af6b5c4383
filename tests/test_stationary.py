"""The stationary IMU calibration through each kind of hold: the pybullet body held
still, the fake backend's IMU model, a person prompted at the real robot."""

from __future__ import annotations

import math

import numpy as np
import pytest

from polaris_cli.backends.base import HoldsStill
from polaris_cli.errors import ParameterError
from polaris_cli.imu import gravity_direction
from polaris_cli.stationary import (
    BackendHold,
    ModelHold,
    PromptedHold,
    make_hold_source,
    run_stationary,
)
from polaris_cli.surfaces import load_surface
from polaris_cli.types import ImuSample


def _check_recovered(res, n_total: int) -> None:
    cal = res.calibration
    per = math.ceil(n_total / 3)
    tol = 3.0 * cal.acc_noise / math.sqrt(per)
    err = cal.acc_bias - res.true_acc_bias
    assert np.all(np.abs(err) <= tol), (err, tol)
    assert np.linalg.norm(res.true_acc_bias) > 10 * np.max(tol)  # a bias worth finding
    assert abs(cal.gravity - 9.81) < 5 * max(cal.gravity_stderr, 1e-4)
    assert np.all(np.abs(cal.gyro_bias - res.true_gyro_bias) <= 3.0 * cal.gyro_noise
                  / math.sqrt(3 * per) + 1e-9)
    assert res.to_dict()["acc_bias_within_tolerance"] is True


@pytest.mark.parametrize("seed", [1, 2])
def test_stationary_recovers_the_fake_backends_bias(polaris_spec, seed):
    from polaris_cli.backends.fake import FakeBackend

    be = FakeBackend(imu_model="mpu6050", imu_rate=1000.0)  # ±50 mg, ±20 °/s offsets
    src = ModelHold(be, polaris_spec, load_surface("concrete"), seed)
    try:
        res = run_stationary(src, 2800)
    finally:
        src.close()
    assert res.calibration.n_samples == 2802 and res.calibration.n_poses == 3
    _check_recovered(res, 2800)


def test_the_calibrated_unit_is_the_one_later_trials_read(polaris_spec):
    """One robot, one IMU: what calibrate-imu measured (seed 1) is the bias of a trial at
    another seed, within the fit's tolerance; with a unit per trial it is not."""
    from polaris_cli.backends.fake import FakeBackend

    src = ModelHold(FakeBackend(imu_model="mpu6050", imu_rate=1000.0), polaris_spec,
                    load_surface("concrete"), 1)
    try:
        res = run_stationary(src, 2800)
    finally:
        src.close()
    tol = 3.0 * res.calibration.acc_noise / math.sqrt(math.ceil(2800 / 3))

    def trial_bias(unit: str) -> np.ndarray:
        be = FakeBackend(imu_model="mpu6050", imu_rate=1000.0, imu_unit=unit)
        be.reset(polaris_spec, load_surface("concrete"), 77)
        return np.array(be.noise.acc_bias)

    assert np.all(np.abs(trial_bias("robot") - res.calibration.acc_bias) <= tol)
    assert np.any(np.abs(trial_bias("trial") - res.calibration.acc_bias) > 10 * tol)


def test_stationary_recovers_the_pybullet_units_bias(polaris_spec):
    """Through the physics: the torso held static at each pose, the backend's IMU read."""
    from polaris_cli.backends.pybullet import PybulletBackend

    be = PybulletBackend(imu_model="mpu6050")
    src = BackendHold(be, polaris_spec, load_surface("concrete"), seed=5)
    try:
        res = run_stationary(src, 2800)
    finally:
        src.close()
    _check_recovered(res, 2800)
    assert res.calibration.sample_rate == pytest.approx(500.0)


def test_prompted_hold_asks_for_each_pose():
    asked: list[str] = []

    def read(n):
        return [ImuSample(i * 1e-3, 9.81 * gravity_direction(0, 0), np.zeros(3))
                for i in range(n)]

    src = PromptedHold(read, ask=lambda s: asked.append(s) or "")
    assert len(src.hold("level", 0.0, 0.0, 4)) == 4
    assert "upright" in asked[0]


def test_too_few_samples_is_a_parameter_error(polaris_spec):
    from polaris_cli.backends.fake import FakeBackend

    src = ModelHold(FakeBackend(), polaris_spec, load_surface("concrete"), 0)
    with pytest.raises(ParameterError, match="--samples"):
        run_stationary(src, 4)


def test_each_backend_gets_its_hold(polaris_spec):
    """pybullet holds its own body (HoldsStill); the fake backend has only its IMU model."""
    from polaris_cli.backends.fake import FakeBackend
    from polaris_cli.backends.pybullet import PybulletBackend

    surface = load_surface("concrete")
    pb = PybulletBackend()
    assert isinstance(pb, HoldsStill) and not isinstance(FakeBackend(), HoldsStill)
    src = make_hold_source("pybullet", pb, polaris_spec, surface, 0)
    try:
        assert isinstance(src, BackendHold)
    finally:
        src.close()
    src = make_hold_source("fake", FakeBackend(), polaris_spec, surface, 0)
    try:
        assert isinstance(src, ModelHold)
    finally:
        src.close()
