"""Calibration procedures: stationary through the backends, walk template, file lookup,
and a small push calibration end to end (fake backend; a handful on pybullet)."""

from __future__ import annotations

import json
import math
import warnings
from dataclasses import replace
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from polaris_cli.calibration import (
    CalibrationSettings,
    FakeHold,
    PromptedHold,
    PybulletHold,
    RunJob,
    RunRecord,
    build_template,
    calibrate,
    default_calibration_path,
    find_calibration,
    load_default_calibration,
    resolve_calibration,
    run_stationary,
    run_walk,
    stride_period,
    surface_calibration_name,
)
from polaris_cli.detectors import AccelDetector
from polaris_cli.errors import ConfigError, ParameterError
from polaris_cli.imu import DetectorThresholds, ImuCalibration, WalkTemplate, gravity_direction
from polaris_cli.surfaces import load_surface
from polaris_cli.types import ImuSample

# --------------------------------------------------------------------------- stationary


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
    src = FakeHold(be, polaris_spec, load_surface("concrete"), seed)
    try:
        res = run_stationary(src, 2800)
    finally:
        src.close()
    assert res.calibration.n_samples == 2802 and res.calibration.n_poses == 3
    _check_recovered(res, 2800)


def test_stationary_recovers_the_pybullet_units_bias(polaris_spec):
    """Through the physics: the torso held static at each pose, the backend's IMU read."""
    from polaris_cli.backends.pybullet import PybulletBackend

    be = PybulletBackend(imu_model="mpu6050")
    src = PybulletHold(be, polaris_spec, load_surface("concrete"), seed=5)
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

    src = FakeHold(FakeBackend(), polaris_spec, load_surface("concrete"), 0)
    with pytest.raises(ParameterError, match="--samples"):
        run_stationary(src, 4)


# --------------------------------------------------------------------------- where


def test_default_path_respects_polaris_home(tmp_path, monkeypatch):
    monkeypatch.setenv("POLARIS_HOME", str(tmp_path / "home"))
    assert default_calibration_path("polaris") == tmp_path / "home" / "polaris" / \
        "imu_calibration.json"
    monkeypatch.delenv("POLARIS_HOME")
    assert default_calibration_path("x") == Path.home() / ".polaris" / "x" / \
        "imu_calibration.json"


def test_load_default_calibration_order(tmp_path, monkeypatch):
    monkeypatch.setenv("POLARIS_HOME", str(tmp_path / "home"))
    folder = tmp_path / "robot"
    folder.mkdir()
    spec = SimpleNamespace(name="bot", root=folder)
    # 4. nothing anywhere: defaults, with a warning
    with pytest.warns(UserWarning, match="calibrate-imu"):
        cal = load_default_calibration(spec)
    assert cal.thresholds.source == "default"
    # 3. the robot folder's shipped file
    shipped = ImuCalibration.identity(DetectorThresholds(onset=0.3, source="shipped"))
    shipped.save(folder / "imu_calibration.json")
    assert load_default_calibration(spec).thresholds.source == "shipped"
    # 2. the user's file wins over the shipped one
    mine = ImuCalibration.identity(DetectorThresholds(onset=0.4, source="home"))
    mine.save(default_calibration_path("bot"))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert load_default_calibration(spec).thresholds.source == "home"
    # 1. an explicit file wins over everything; a missing one is a ConfigError
    other = tmp_path / "other.json"
    ImuCalibration.identity(DetectorThresholds(source="explicit")).save(other)
    assert load_default_calibration(spec, other).thresholds.source == "explicit"
    assert find_calibration(spec, other) == other
    with pytest.raises(ConfigError, match="not found"):
        load_default_calibration(spec, tmp_path / "missing.json")


def test_calibrations_of_another_backend_are_skipped(tmp_path, monkeypatch):
    monkeypatch.setenv("POLARIS_HOME", str(tmp_path / "home"))
    folder = tmp_path / "robot"
    folder.mkdir()
    spec = SimpleNamespace(name="bot", root=folder)
    cal = ImuCalibration.identity(DetectorThresholds(source="pyb"))
    from dataclasses import replace

    replace(cal, device="pybullet:mpu6050").save(folder / "imu_calibration.json")
    assert load_default_calibration(spec, backend="pybullet").thresholds.source == "pyb"
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        assert load_default_calibration(spec, backend="fake").thresholds.source == "default"
    text = " ".join(str(w.message) for w in rec)
    assert "made on the pybullet backend" in text and "on the fake backend" in text
    # explicit files are always used
    assert load_default_calibration(spec, folder / "imu_calibration.json",
                                    backend="fake").thresholds.source == "pyb"


def test_shipped_polaris_calibration_loads(polaris_spec):
    path = Path(polaris_spec.root) / "imu_calibration.json"
    if not path.is_file():
        pytest.skip("robots/polaris/imu_calibration.json not generated yet")
    cal = ImuCalibration.load(path)
    assert cal.walk_template is not None and cal.thresholds.n_pushes > 0
    assert "calibrate-imu" in cal.source


# --------------------------------------------------------------------------- template


def _walk_signal(t: np.ndarray) -> np.ndarray:
    """A walk in place: lateral weight shift that jumps ±2 m/s² every step (0.33 s)."""
    step = np.floor(t / 0.33).astype(int)
    ay = np.where(step % 2 == 0, 2.0, -2.0) * (1.0 - 0.3 * ((t % 0.33) / 0.33))
    ax = 0.3 * np.sin(2 * np.pi * t / 0.33)
    return np.stack([ax, ay], axis=1)


def _samples(t, xy, rng, push=None):
    acc = np.zeros((len(t), 3))
    acc[:, :2] = xy
    acc[:, 2] = 9.81
    if push is not None:
        t0, vec = push
        on = (t >= t0) & (t < t0 + 0.1)
        acc[on, :2] += vec
    acc += rng.normal(0, 0.01, acc.shape)
    return [ImuSample(float(t[i]), acc[i], np.zeros(3)) for i in range(len(t))]


def test_template_removes_the_walk_and_keeps_the_push():
    rate, period = 500.0, 0.66
    t = np.arange(int(8 * rate)) / rate
    xy = _walk_signal(t)
    n = int(period * rate)
    tm = WalkTemplate(rate, period, xy[: 2 * n], xy[2 * n: 3 * n])
    th = DetectorThresholds(onset=0.8, lowpass_tau_s=0.02, template_shift_s=0.01)
    rng = np.random.default_rng(0)
    walking = _samples(t, xy, rng)
    assert AccelDetector(thresholds=th).run(walking)  # without the template it fires
    cal = ImuCalibration.identity(th).with_walk_template(tm)
    assert AccelDetector(cal).run(walking) == []  # with it: silent for 8 s
    pushed = _samples(t, xy, rng, push=(3.1, np.array([0.0, 2.0])))  # hit on the right
    events = AccelDetector(cal).run(pushed)
    assert len(events) == 1 and events[0].state.direction.label == "right"
    assert 3.1 < events[0].t < 3.2


def test_template_json_round_trip_and_errors(tmp_path):
    tm = WalkTemplate(100.0, 0.5, np.ones((3, 2)), np.arange(100.0).reshape(50, 2))
    assert tm.expected(0.0) == (1.0, 1.0)
    assert tm.expected(0.03) == (0.0, 1.0)  # steady[0]
    assert tm.expected(0.03 + 0.5) == (0.0, 1.0)  # one stride later
    assert tm.expected(-1.0) == (0.0, 0.0)
    cal = ImuCalibration.identity().with_walk_template(tm)
    p = cal.save(tmp_path / "c.json")
    back = ImuCalibration.load(p)
    assert np.allclose(back.walk_template.steady, tm.steady)
    assert back.walk_template.period == 0.5
    d = json.loads(p.read_text())
    d["walk_template"]["steady"] = [[1.0]]
    p.write_text(json.dumps(d))
    with pytest.raises(ConfigError, match="walk_template.steady"):
        ImuCalibration.load(p)
    with pytest.raises(ParameterError):
        WalkTemplate(0.0, 0.5, np.ones((1, 2)), np.ones((1, 2)))


def test_build_template_and_stride_period():
    assert stride_period([0.01, 0.34, 0.67, 1.00, 1.33], 0.65) == pytest.approx(0.66)
    assert stride_period([0.01], 0.65) == 0.65
    t = np.arange(0, 3.0, 0.01)
    s = np.zeros((len(t), 7))
    s[:, 0] = t
    s[:, 1] = 1.0 + np.sin(t)
    s[:, 2] = 2.0
    job = RunJob("polaris", "fake", "concrete", 0, 3.0)
    recs = [RunRecord(job, [], 0.0, 0.0, [], s), RunRecord(job, [], 0.0, 0.0, [], s)]
    tm = build_template(recs, np.array([1.0, 0.5, 0.0]), 0.66, 2)
    assert tm.rate == 100.0 and len(tm.steady) == 66 and len(tm.startup) == 132
    assert tm.startup[10] == pytest.approx([np.sin(0.1), 1.5])
    with pytest.raises(ParameterError, match="shorter"):
        build_template(recs, np.zeros(3), 0.66, 10)


# --------------------------------------------------------------------------- end to end


def test_small_push_calibration_on_the_fake_backend():
    cs = CalibrationSettings(backend="fake", pushes=2, samples=300, onset_walk_s=5.0,
                             fp_seconds=5.0, template_strides=2, command="test")
    rep = calibrate(cs)
    r = rep.result
    p = r["pushes"]
    assert p["n_total"] == 24 and p["n_test"] == 12  # held-out half only
    assert "odd-indexed half" in p["split"]
    assert p["direction_accuracy"]["rate"] == 1.0
    assert p["false_positives_before_push"] == 0
    assert r["false_positives"]["count"] == 0 and r["false_positives"]["seconds"] == 5.0
    assert 0 < p["latency_ms"]["median"] < 200
    assert rep.thresholds_fit and rep.calibration.thresholds.n_pushes == 12
    assert rep.calibration.walk_template is not None and rep.calibration.source == "test"
    for key in ("robot", "backend", "surface", "seed", "version", "wall_s", "stationary"):
        assert key in r
    # the same seed gives the same result
    again = calibrate(cs).result
    assert again["thresholds"] == r["thresholds"]


def test_given_thresholds_are_evaluated_not_refitted():
    cs = CalibrationSettings(backend="fake", pushes=1, samples=300, onset_walk_s=3.0,
                             fp_seconds=0.0, template_strides=2)
    first = calibrate(cs)
    cs2 = CalibrationSettings(backend="fake", pushes=1, samples=300, fp_seconds=0.0,
                              template_strides=2, seed=1, thresholds_from=first.calibration)
    rep = calibrate(cs2)
    assert not rep.thresholds_fit
    assert rep.result["pushes"]["n_test"] == 12  # every push is a test push
    assert rep.calibration.thresholds.to_dict() == first.calibration.thresholds.to_dict()
    assert "false_positives" not in rep.result


def test_a_few_pushes_on_pybullet():
    """The real loop on pybullet, small: detected, right side, nothing before the push."""
    cs = CalibrationSettings(backend="pybullet", pushes=1, samples=300, onset_walk_s=3.0,
                             onset_walks=1, template_walks=1, fp_seconds=3.0,
                             template_strides=5)
    r = calibrate(cs).result
    p = r["pushes"]
    assert p["detected"]["rate"] == 1.0
    assert p["direction_accuracy"]["rate"] >= 5 / 6
    assert p["false_positives_before_push"] == 0
    assert r["false_positives"]["count"] == 0
    assert r["walk"]["period_s"] == pytest.approx(0.66)


def test_run_walk_records_samples_on_fake():
    rec = run_walk(RunJob("polaris", "fake", "concrete", 3, 0.5, keep_samples=True))
    assert rec.samples is not None and rec.samples.shape[1] == 7
    assert rec.step_times and rec.events == []


def test_a_calibration_for_the_surface_comes_first(tmp_path, monkeypatch):
    """imu_calibration.<surface>.json beats the generic file in the same folder; the
    user's folder still beats the shipped one."""
    monkeypatch.setenv("POLARIS_HOME", str(tmp_path / "home"))
    folder = tmp_path / "robot"
    folder.mkdir()
    spec = SimpleNamespace(name="bot", root=folder)
    ImuCalibration.identity(DetectorThresholds(source="generic")).save(
        folder / "imu_calibration.json")
    ImuCalibration.identity(DetectorThresholds(source="turf")).save(
        folder / "imu_calibration.turf.json")
    assert load_default_calibration(spec, surface="turf").thresholds.source == "turf"
    assert load_default_calibration(spec, surface="concrete").thresholds.source == "generic"
    assert load_default_calibration(spec).thresholds.source == "generic"
    assert find_calibration(spec, surface="turf") == folder / "imu_calibration.turf.json"
    ImuCalibration.identity(DetectorThresholds(source="home")).save(
        default_calibration_path("bot"))
    assert load_default_calibration(spec, surface="turf").thresholds.source == "home"


def test_a_simulators_own_calibration_sits_beside_pybullets(tmp_path, monkeypatch):
    """imu_calibration.mujoco[.<surface>].json serve MuJoCo; pybullet's plain-named files
    stay pybullet's (a MuJoCo run skips them, made on another backend)."""
    monkeypatch.setenv("POLARIS_HOME", str(tmp_path / "home"))
    folder = tmp_path / "robot"
    folder.mkdir()
    spec = SimpleNamespace(name="bot", root=folder)
    for name, device in (("imu_calibration.json", "pybullet:x"),
                         ("imu_calibration.turf.json", "pybullet:x"),
                         ("imu_calibration.mujoco.json", "mujoco:x"),
                         ("imu_calibration.mujoco.turf.json", "mujoco:x")):
        replace(ImuCalibration.identity(DetectorThresholds(source=name)),
                device=device).save(folder / name)

    def used(backend: str, surface: str) -> str:
        return load_default_calibration(spec, backend=backend, surface=surface).thresholds.source

    assert used("mujoco", "turf") == "imu_calibration.mujoco.turf.json"
    assert used("mujoco", "concrete") == "imu_calibration.mujoco.json"
    assert used("pybullet", "turf") == "imu_calibration.turf.json"
    assert used("pybullet", "concrete") == "imu_calibration.json"
    assert surface_calibration_name("turf", "mujoco") == "imu_calibration.mujoco.turf.json"
    assert surface_calibration_name("turf", "serial") == "imu_calibration.turf.json"
    assert surface_calibration_name(None, "mujoco") == "imu_calibration.mujoco.json"


def test_polaris_ships_a_calibration_per_engine_and_surface(polaris_spec):
    """pybullet's and MuJoCo's walks differ: each engine finds its own file."""
    for backend, surface, name in (("pybullet", "concrete", "imu_calibration.json"),
                                   ("pybullet", "turf", "imu_calibration.turf.json"),
                                   ("mujoco", "concrete", "imu_calibration.mujoco.json"),
                                   ("mujoco", "turf", "imu_calibration.mujoco.turf.json")):
        with warnings.catch_warnings():
            warnings.simplefilter("error")  # no file made on another backend is passed over
            cal, path = resolve_calibration(polaris_spec, backend=backend, surface=surface)
        assert path is not None and path.name == name
        assert cal.device.startswith(f"{backend}:")
