"""The two push detectors (polaris_cli/detectors.py) on synthetic walking and pushes."""

from __future__ import annotations

import math

import numpy as np
import pytest
from imu_signals import (  # tests/imu_signals.py
    ROBOT_MASS,
    STRENGTHS_IDX,
    _stationary_poses,
    add_push,
    push_trial,
    stream,
    walking,
)

from polaris_cli.detectors import (
    AccelDetector,
    PushDetector,
    VelocityDetector,
    angle_of,
    make_detector,
)
from polaris_cli.errors import ParameterError, UnknownNameError
from polaris_cli.imu import (
    DetectorThresholds,
    calibrate_stationary,
    gravity_direction,
    holding_orientations,
)
from polaris_cli.imu_noise import (
    MPU6050,
)
from polaris_cli.push import pendulum_force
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


def test_rearm_lets_a_push_in_the_hold_of_an_ignored_event_be_seen() -> None:
    """A start-up false positive (ignored by the live trial, which arms later) must not
    hold the detector through the push: without rearm the push in its refractory is
    missed and the rebound read as the opposite side; with rearm the push is named."""
    rng = np.random.default_rng(5)
    t, acc, gyro = walking(1.5, rng)
    acc = add_push(t, acc, 90.0, 2.5, t0=0.3, duration=0.05, rebound=0.0)  # start-up spike
    acc = add_push(t, acc, Direction.FRONT.value, 3.9, t0=0.6, rebound=0.0)  # the push
    acc = add_push(t, acc, Direction.BACK.value, 2.5, t0=0.95, rebound=0.0)  # its rebound
    samples = stream(acc, gyro, rng)
    armed_at = int(0.5 * 1000)
    for rearm in (False, True):
        det = AccelDetector(refractory=0.5)
        before = det.run(samples[:armed_at])
        assert [e.state.direction for e in before] == [Direction.RIGHT]
        if rearm:
            det.rearm()
        after = det.run(samples[armed_at:])
        assert after, rearm
        side = after[0].state.direction
        assert side == (Direction.FRONT if rearm else Direction.BACK), (rearm, after)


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




def test_onset_trigger_reports_the_crossing_a_window_sooner() -> None:
    """The same push, the same crossing: "onset" reports at it, "classified" one window
    later with the class; a minute of walking stays silent either way."""
    rng = np.random.default_rng(11)
    samples = push_trial(Direction.BACK.value, Strength.MEDIUM, rng)
    classified = make_detector("accel")
    onset = make_detector("accel", trigger="onset")
    (late,) = classified.run(samples)
    (early,) = onset.run(samples)
    assert early.t == pytest.approx(classified.last_onset_t)
    assert late.t - early.t == pytest.approx(classified.window, abs=2e-3)
    assert 0.3 <= early.t < 0.3 + 0.02  # within 20 ms of the push's start
    assert early.state.direction == Direction.BACK
    rng = np.random.default_rng(42)
    _, acc, gyro = walking(60.0, rng)
    assert make_detector("accel", trigger="onset").run(stream(acc, gyro, rng)) == []
    with pytest.raises(UnknownNameError, match="classified"):
        make_detector("accel", trigger="soon")
