"""Calibration procedures: stationary through the backends, walk template, file lookup,
and a small push calibration end to end (fake backend; a handful on pybullet)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from polaris_cli.calibration import (
    CalibrationSettings,
    RunJob,
    RunRecord,
    build_template,
    calibrate,
    run_walk,
    stride_period,
)
from polaris_cli.detectors import AccelDetector
from polaris_cli.errors import ConfigError, ParameterError
from polaris_cli.imu import DetectorThresholds, ImuCalibration, WalkTemplate
from polaris_cli.types import ImuSample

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
