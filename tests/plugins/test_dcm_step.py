"""DCM stepping: footholds and timing from the estimated DCM, never a cross-over."""

from __future__ import annotations

import numpy as np
import pytest

from polaris_cli.estimation import Estimate
from polaris_cli.types import ImuSample, Observation
from polaris_plugins.dcm_step import DcmStep


def _obs(spec, dcm, swing="left", step_left=0.2, ds=False,  # noqa: ANN001
         soonest=(0.0, 0.0)) -> Observation:
    stance = "right" if swing == "left" else "left"
    soles = {"left": np.array([0.0, 0.055, -0.42]), "right": np.array([0.0, -0.055, -0.42])}
    est = Estimate(0.0, np.eye(3), 0.0, 0.0, stance, soles, np.zeros(3), np.zeros(3),
                   np.asarray(dcm, dtype=float), 4.85, (True, not ds), swing, step_left, ds,
                   soonest)
    imu = ImuSample(0.0, np.array([0.0, 0.0, 9.81]), np.zeros(3))
    return Observation(0.0, spec.home_q, np.zeros(spec.dof), imu, estimate=est)


@pytest.fixture
def dcm(polaris_spec) -> DcmStep:
    s = DcmStep()
    s.reset(polaris_spec)
    return s


def test_a_dcm_ahead_puts_the_foot_ahead_sooner(polaris_spec, dcm):
    # the left foot swings; the DCM is 6 cm ahead of the right (stance) sole
    plan = dcm.replan(_obs(polaris_spec, [0.06, 0.03]))
    assert plan.first_foot == "left" and plan.foothold is not None
    x, y = plan.foothold
    assert 0.06 < x <= polaris_spec.step_range("step_x")[1] + 1e-9
    assert y >= polaris_spec.foot.width - 1e-9  # left of the stance foot
    calm = dcm.replan(_obs(polaris_spec, [0.0, 0.03]))
    assert abs(calm.foothold[0]) < 0.02
    assert plan.swing_time <= calm.swing_time


def test_no_cross_over_the_swing_foot_lands_narrow_and_soon(polaris_spec, dcm):
    # pushed right while the right foot stands and the left swings: the left foot cannot
    # step to the right of the right foot; it lands at the narrowest stance, at once
    plan = dcm.replan(_obs(polaris_spec, [0.0, -0.10], step_left=0.2))
    assert plan.first_foot == "left"
    assert plan.foothold[1] == pytest.approx(polaris_spec.foot.width)
    assert plan.swing_time == pytest.approx(dcm.min_swing)


def test_in_double_support_the_foot_on_the_dcm_side_steps(polaris_spec, dcm):
    plan = dcm.replan(_obs(polaris_spec, [0.0, -0.12], swing="left", ds=True))
    assert plan.first_foot == "right"  # the DCM left past the right foot: it steps out
    assert plan.foothold[1] < -polaris_spec.foot.width
    # between the feet, walking alternates: the gait's next foot steps
    plan = dcm.replan(_obs(polaris_spec, [0.0, 0.05], swing="left", ds=True))
    assert plan.first_foot == "left"


def test_steps_are_timed_as_the_gait_can_run_them(polaris_spec, dcm):
    # in double support either foot can touch down 0.145 s from now at
    # the soonest (the gait's double support, then its least swing): the plan is timed no
    # sooner, and the foot travels only in the air, so the foothold is nearer the stance
    fast = dcm.replan(_obs(polaris_spec, [0.0, -0.12], swing="left", ds=True))
    slow = dcm.replan(_obs(polaris_spec, [0.0, -0.12], swing="left", ds=True,
                           soonest=(0.145, 0.145)))
    assert fast.first_foot == slow.first_foot == "right"
    assert fast.swing_time < 0.145 <= slow.swing_time + 1e-9


def test_without_an_estimate_it_does_nothing(polaris_spec, dcm):
    imu = ImuSample(0.0, np.array([0.0, 0.0, 9.81]), np.zeros(3))
    obs = Observation(0.0, polaris_spec.home_q, np.zeros(polaris_spec.dof), imu)
    assert dcm.replan(obs) is None
