"""DCM stepping: footholds and timing from the estimated DCM, never a cross-over."""

from __future__ import annotations

import numpy as np
import pytest

from polaris_cli.estimation import Estimate
from polaris_cli.types import Direction, ImuSample, Observation, PushEvent, State, Strength
from polaris_plugins.dcm_step import DcmStep


def _obs(spec, dcm, swing="left", step_left=0.2, ds=False,  # noqa: ANN001
         soonest=(0.0, 0.0), t=0.0) -> Observation:
    stance = "right" if swing == "left" else "left"
    soles = {"left": np.array([0.0, 0.055, -0.42]), "right": np.array([0.0, -0.055, -0.42])}
    est = Estimate(t, np.eye(3), 0.0, 0.0, stance, soles, np.zeros(3), np.zeros(3),
                   np.asarray(dcm, dtype=float), 4.85, (True, not ds), swing, step_left, ds,
                   soonest)
    imu = ImuSample(0.0, np.array([0.0, 0.0, 9.81]), np.zeros(3))
    return Observation(t, spec.home_q, np.zeros(spec.dof), imu, estimate=est)


BACK_STRONG = State("push", Direction.BACK, Strength.STRONG)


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


def test_a_step_out_by_the_foot_in_the_air_counts_on_the_faster_swing(polaris_spec):
    """outer_swing: the foot in the air stepping out (the DCM past the stance sole on
    its side) plans as far as the faster swing reaches in the time left; a foot that
    must land narrow (the DCM on the other side) plans as before."""
    def plan(k: float, dcm: list[float]):  # noqa: ANN202
        s = DcmStep(outer_swing=k)
        s.reset(polaris_spec)
        return s.replan(_obs(polaris_spec, dcm, step_left=0.15))

    slow, fast = plan(1.0, [0.0, 0.20]), plan(1.2, [0.0, 0.20])
    assert fast.first_foot == slow.first_foot == "left"
    assert fast.foothold[1] > slow.foothold[1] + 0.005  # farther out in the same time
    inner = [plan(k, [0.0, -0.10]) for k in (1.0, 1.2)]
    assert inner[0].foothold == inner[1].foothold
    assert inner[0].swing_time == inner[1].swing_time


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


def test_the_ankle_moves_the_cop_toward_the_dcm_while_the_push_lasts(polaris_spec, dcm):
    """For ``ankle`` s after the push is detected the stance foot pushes through the point
    of its sole nearest the DCM (``ankle_margin`` inside the edge); then under the ankle.
    The foothold is planned with the CoP there: the DCM diverges from it, not from the
    ankle, so the step is shorter than with the CoP under the ankle."""

    foot, m = polaris_spec.foot, dcm.ankle_margin
    event = PushEvent(0.0, BACK_STRONG, 9.0, 0.0)
    plan = dcm.react(event, _obs(polaris_spec, [0.20, 0.01]))
    assert plan.cop == pytest.approx((foot.toe - m, 0.01))
    no_ankle = DcmStep(ankle=0.0)
    no_ankle.reset(polaris_spec)
    flat = no_ankle.react(event, _obs(polaris_spec, [0.20, 0.01]))
    assert flat.cop is None
    assert plan.foothold[0] <= flat.foothold[0]
    later = dcm.replan(_obs(polaris_spec, [0.20, 0.01], t=dcm.ankle + 0.01))
    assert later.cop is None


def test_capture_point_keeps_the_cop_under_the_ankle(polaris_spec):
    from polaris_plugins.capture_point import CapturePoint

    cp = CapturePoint()
    cp.reset(polaris_spec)
    plan = cp.react(PushEvent(0.0, BACK_STRONG, 9.0, 0.0),
                    _obs(polaris_spec, [0.20, 0.01]))
    assert plan.cop is None


def test_the_ankle_strategy_puts_the_measured_cop_at_the_toe(polaris_spec):
    """pybullet, sim truth: after a back push of 2.7 N·s the stance foot's centre of
    pressure (contact forces) reaches the toe with the ankle strategy and stays near the
    ankle without it, on the same push."""
    from polaris_cli.experiment import TrialSpec
    from polaris_cli.trial import build_rig, push_time

    def max_cop_x(ankle: float) -> float:
        spec = TrialSpec("dcm_step", direction="back", impulse_ns=2.7, seed=1,
                         push_phase=0.25)
        strat = DcmStep(ankle=ankle)
        strat.reset(polaris_spec)
        t_push = push_time(polaris_spec, spec)
        state = {"reacted": False}

        def hook(seen, burst):  # noqa: ANN001, ANN202, ARG001  (the reactor, detection at 50 ms)
            if seen.t < t_push + 0.05:
                return None
            if not state["reacted"]:
                state["reacted"] = True
                return strat.react(PushEvent(seen.t, BACK_STRONG, 9.0, 0.0), seen)
            return strat.replan(seen)

        rig = build_rig(spec, polaris_spec, [hook])
        be, best = rig.backend, -1.0
        try:
            while rig.loop.obs is None or rig.loop.obs.t < t_push + 0.12:
                rig.loop.tick()
                if rig.loop.obs.t < t_push + 0.06:
                    continue
                stance = rig.gait.stance_foot
                k = 0 if stance == "left" else 1
                pts = [c for c in be.p.getContactPoints(be.body, be.ground,
                                                        physicsClientId=be.cid)
                       if c[3] == be.foot_links[k]]
                f = sum(c[9] for c in pts)
                if f > 1.0:
                    cop = sum(c[9] * np.array(c[6]) for c in pts) / f
                    best = max(best, float(cop[0] - be.sole_positions()[k][0]))
        finally:
            rig.close()
        return best

    assert max_cop_x(0.15) > polaris_spec.foot.toe - 0.02
    assert max_cop_x(0.0) < 0.06
