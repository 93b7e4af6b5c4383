"""capture_point: a step onto the instantaneous capture point, at the walk's own timing."""

from __future__ import annotations

import numpy as np
import pytest

from polaris_cli.estimation import Estimate
from polaris_cli.types import ImuSample, Observation
from polaris_plugins.capture_point import CapturePoint
from polaris_plugins.dcm_step import DcmStep


def _obs(spec, dcm, swing="left", step_left=0.2, ds=False) -> Observation:  # noqa: ANN001
    stance = "right" if swing == "left" else "left"
    soles = {"left": np.array([0.0, 0.055, -0.42]), "right": np.array([0.0, -0.055, -0.42])}
    est = Estimate(0.0, np.eye(3), 0.0, 0.0, stance, soles, np.zeros(3), np.zeros(3),
                   np.asarray(dcm, dtype=float), 4.85, (True, not ds), swing, step_left, ds,
                   (0.0, 0.0))
    imu = ImuSample(0.0, np.array([0.0, 0.0, 9.81]), np.zeros(3))
    return Observation(0.0, spec.home_q, np.zeros(spec.dof), imu, estimate=est)


def _both(spec):  # noqa: ANN001, ANN202
    cp, dcm = CapturePoint(), DcmStep()
    cp.reset(spec)
    dcm.reset(spec)
    return cp, dcm


def test_the_foot_lands_when_the_walk_would_and_where_the_dcm_is(polaris_spec):
    cp, dcm = _both(polaris_spec)
    obs = _obs(polaris_spec, [0.05, 0.03], step_left=0.2)  # pushed forward, left in the air
    plan = cp.replan(obs)
    assert plan.first_foot == "left"
    assert plan.swing_time == pytest.approx(0.2)  # the swing's own touchdown
    assert plan.foothold[0] == pytest.approx(0.05, abs=0.002)  # onto the DCM as it is
    # a later touchdown changes neither the timing rule nor the foothold
    late = cp.replan(_obs(polaris_spec, [0.05, 0.03], step_left=0.3))
    assert late.swing_time == pytest.approx(0.3)
    assert late.foothold == pytest.approx(plan.foothold)
    # dcm_step aims where the DCM will be at touchdown: further ahead
    assert dcm.replan(obs).foothold[0] > plan.foothold[0] + 0.02


def test_in_double_support_the_step_keeps_its_touchdown(polaris_spec):
    cp, _ = _both(polaris_spec)
    plan = cp.replan(_obs(polaris_spec, [0.0, 0.05], ds=True, step_left=0.3))
    assert plan.first_foot == "left"  # between the feet in double support: feet alternate
    assert plan.swing_time == pytest.approx(0.3)  # the step about to lift, as planned


def test_no_cross_over(polaris_spec):
    cp, _ = _both(polaris_spec)
    plan = cp.replan(_obs(polaris_spec, [0.0, -0.10], step_left=0.2))
    assert plan.first_foot == "left"
    assert plan.foothold[1] == pytest.approx(polaris_spec.foot.width)
