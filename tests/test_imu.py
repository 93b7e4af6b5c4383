"""The IMU calibration (polaris_cli/imu.py): stationary fit, the file, threshold fitting."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from imu_signals import (  # tests/imu_signals.py
    ROBOT_MASS,
    _stationary_poses,
    push_trial,
)

from polaris_cli.detectors import (
    AccelDetector,
)
from polaris_cli.errors import ConfigError, ParameterError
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
)
from polaris_cli.imu_noise import (
    MPU6050,
    PHIDGET_SPATIAL_PRECISION,
    ImuNoiseModel,
)
from polaris_cli.push import pendulum_force
from polaris_cli.types import (
    Direction,
    G,
    ImuSample,
    State,
    Strength,
)

# --------------------------------------------------------------------------- calibration


def test_gravity_direction_signs() -> None:
    np.testing.assert_allclose(gravity_direction(0, 0), [0, 0, 1])
    # tilted forward: reads negative x; rolled (left side up): reads +y
    np.testing.assert_allclose(gravity_direction(0, math.pi / 2), [-1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(gravity_direction(math.pi / 2, 0), [0, 1, 0], atol=1e-12)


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


def _offset_walk(offset: tuple[float, float], strides: int = 12, rate: float = 100.0,
                 period: float = 0.6) -> tuple[ImuCalibration, list[ImuSample]]:
    """A walk whose steps switch the lateral reading by 3 m/s^2 within one sample and
    jolt it fore-aft by 3 m/s^2 at each touchdown, read by a unit whose bias is
    ``offset`` more than the calibration's; its template (two strides as they come, then
    the steady one) was recorded on a unit without that offset."""
    from polaris_cli.imu import WalkTemplate

    n = int(round(period * rate))
    k = np.arange(n)
    stride = np.zeros((n, 2))
    stride[:, 1] = np.where(k < n // 2, 1.5, -1.5)  # weight on one foot, then the other
    stride[[0, n // 2], 0] = 3.0  # touchdown jolts
    th = DetectorThresholds(onset=1e9, lowpass_tau_s=0.02, template_shift_s=0.01,
                            template_adapt=1.0)
    cal = ImuCalibration.identity(th).with_walk_template(
        WalkTemplate(rate, period, np.tile(stride, (2, 1)), stride))
    walk = np.tile(stride, (strides, 1))
    acc = np.zeros((len(walk), 3))
    acc[:, :2] = walk + np.asarray(offset)
    acc[:, 2] = G
    return cal, [ImuSample(i / rate, acc[i], np.zeros(3)) for i in range(len(walk))]


@pytest.mark.parametrize("offset", [(0.0, 0.0), (0.0, -1.2), (0.8, 0.8)])
def test_a_units_bias_is_not_a_feature_at_footfalls_or_after_the_template_adapts(
        offset: tuple[float, float]) -> None:
    """The kid's BNO055 (±0.78 m/s^2 per unit) left 1.2 m/s^2 after the calibration
    unit's bias: the footfall search matched the template to the raw reading and picked
    the sample that cancels the offset (0.5 m/s^2 features in the startup), and the
    adapted steady stride took the offset over in its first stride, a 1.07 m/s^2
    feature decaying with the gravity estimate (2.8x the walk's own) set the onset.  The
    offset is the gravity estimate's to remove: features stay at the walk's level
    (here none) with or without it, in the startup and after the steady stride adapts."""
    cal, samples = _offset_walk(offset)
    det = AccelDetector(cal)
    feats = []
    for s in samples:
        det.update(s)
        feats.append((s.t, det.last_features[0]))
    f = np.array(feats)
    startup = f[(f[:, 0] > 0.1) & (f[:, 0] < 1.2), 1]
    steady = f[f[:, 0] >= 1.2, 1]
    assert startup.max() < 0.05 and steady.max() < 0.05, (startup.max(), steady.max())


def test_the_steady_stride_still_follows_a_walk_that_differs_from_it() -> None:
    """Adapting toward the reading less the gravity estimate's offset still learns the
    walk: a steady stride 20% wider and with harder touchdowns than the template's is
    a feature in its first stride and none a few strides later, offset or not."""
    for offset in ((0.0, 0.0), (0.0, -1.2)):
        cal, samples = _offset_walk(offset, strides=16)
        rate = cal.walk_template.rate
        changed = []
        for s in samples:
            acc = s.acc.copy()
            if s.t >= 1.2 - 1e-9:  # the steady strides: wider sway, harder touchdowns
                acc[1] = offset[1] + 1.2 * (acc[1] - offset[1])
                acc[0] = offset[0] + 1.5 * (acc[0] - offset[0])
            changed.append(ImuSample(s.t, acc, s.gyro))
        det = AccelDetector(cal)
        feats = []
        for s in changed:
            det.update(s)
            feats.append(det.last_features[0])
        f = np.array(feats)
        n = int(round(0.6 * rate))
        first = f[2 * n:3 * n].max()
        late = f[-3 * n:].max()
        assert first > 0.2 and late < 0.05, (offset, first, late)
