"""State estimator: it reads only the robot's own sensors, and it tracks sim truth."""

from __future__ import annotations

import math

import numpy as np
import pytest

from polaris_cli.estimation import StateEstimator
from polaris_cli.experiment import TrialSpec
from polaris_cli.trial import build_rig
from polaris_cli.types import ImuSample, Observation


class _Poison:
    """Sim truth that fails the test the moment anything reads it."""

    def __getattr__(self, name: str) -> None:
        raise AssertionError(f"the estimator read sim truth ({name})")


def test_the_estimator_never_reads_truth(polaris_spec, polaris_kin):
    est = StateEstimator(polaris_spec, kinematics=polaris_kin)
    for k in range(5):
        imu = ImuSample(0.002 * k, np.array([0.0, 0.0, 9.81]), np.zeros(3))
        obs = Observation(0.01 * k, polaris_spec.home_q.copy(), np.zeros(polaris_spec.dof), imu,
                          truth=_Poison())  # type: ignore[arg-type]
        e = est.update(obs, (imu,), "right")
    assert abs(e.roll) < 1e-6 and abs(e.pitch) < 1e-6
    np.testing.assert_allclose(e.com_vel, 0.0, atol=1e-9)


def test_a_level_still_imu_gives_a_level_frame_and_a_static_dcm(polaris_spec, polaris_kin):
    est = StateEstimator(polaris_spec, kinematics=polaris_kin)
    pitch = math.radians(10)
    # a torso pitched 10 deg forward reads gravity tilted back in its own frame
    acc = 9.81 * np.array([-math.sin(pitch), 0.0, math.cos(pitch)])
    for k in range(200):
        imu = ImuSample(0.002 * k, acc, np.zeros(3))
        obs = Observation(0.002 * k, polaris_spec.home_q.copy(), np.zeros(polaris_spec.dof), imu)
        e = est.update(obs, (imu,), "left")
    assert e.pitch == pytest.approx(pitch, abs=1e-3)
    assert e.roll == pytest.approx(0.0, abs=1e-6)
    # the DCM of a robot at rest is its CoM, relative to the stance (left) sole
    np.testing.assert_allclose(e.dcm, e.com[:2], atol=1e-6)
    assert e.com[1] < 0  # the CoM is right of the left sole
    assert e.soles["left"][1] > e.soles["right"][1]


def test_the_estimate_tracks_truth_through_a_push(polaris_spec):
    """A 2.5 N·s back push while walking (feedback gait): attitude within 2 deg and the DCM
    within 3 cm of sim truth in every tick of the push's first half second."""
    spec = TrialSpec("open_loop", direction="back", impulse_ns=2.5, seed=3, push_phase=0.3)
    rig = build_rig(spec, polaris_spec, [])
    worst = [0.0, 0.0]
    try:
        for _ in range(round((rig.t_push + 0.5) / rig.backend.dt)):
            obs = rig.loop.tick()
            if obs.t < rig.t_push:
                continue
            e, tr = rig.loop.estimator.last, obs.truth
            x, y, z, w = tr.base_quat
            pitch = math.asin(2 * (w * y - z * x))
            sole = rig.backend.sole_positions()[0 if e.stance == "left" else 1]
            yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
            c, s = math.cos(yaw), math.sin(yaw)
            rot = np.array([[c, s], [-s, c]])
            dcm = rot @ (tr.com[:2] - sole[:2]) + rot @ tr.com_vel[:2] / e.omega
            worst[0] = max(worst[0], abs(math.degrees(e.pitch - pitch)))
            worst[1] = max(worst[1], float(np.hypot(*(e.dcm - dcm))))
    finally:
        rig.close()
    assert worst[0] < 2.0
    assert worst[1] < 0.03
