"""Walking engines: validation, footholds, step queue and StepPlan, LIPM CoM, swing, stride."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from polaris_cli.errors import ParameterError
from polaris_cli.gait import (
    MIN_SWING,
    MIN_SWING_LEFT,
    SingleStepEngine,
    StrideEngine,
    StrideParams,
    _lipm_between,
)
from polaris_cli.lipm import lipm_state, omega
from polaris_cli.types import StepPlan, WalkParams

DT = 0.01


@pytest.fixture
def engine(polaris_spec, polaris_kin):
    return SingleStepEngine(polaris_spec, kinematics=polaris_kin)


@pytest.fixture
def thesis_engine(polaris_spec, polaris_kin):
    """The thesis's open-loop engine: a plan waits for the next step boundary."""
    return SingleStepEngine(polaris_spec, kinematics=polaris_kin, mode="thesis")


def _run_steps(eng, n):
    """Tick until ``n`` more steps have finished; the swing sides in order."""
    sides = []
    start = eng.steps_taken
    while eng.steps_taken < start + n:
        eng.tick(DT)
        if eng.step is not None and (not sides or sides[-1][1] != eng.step.t0):
            sides.append((eng.step.swing, eng.step.t0))
    return [s for s, _ in sides]


def test_out_of_range_parameters_are_clear_errors(polaris_spec, engine):
    with pytest.raises(ParameterError, match="step_x"):
        engine.push(replace(polaris_spec.walk, step_x=0.30))
    with pytest.raises(ParameterError, match="hip_pitch"):
        engine.set_default(replace(polaris_spec.walk, hip_pitch=math.radians(20)))
    with pytest.raises(ParameterError, match="step_pace"):
        engine.set_plan(StepPlan((replace(polaris_spec.walk, step_pace=0.1),)))
    with pytest.raises(ParameterError):
        SingleStepEngine(polaris_spec, default=WalkParams(z_offset=0.30))
    with pytest.raises(ParameterError):
        engine.set_plan(StepPlan((polaris_spec.walk,), first_foot="middle"))


def test_first_targets_are_the_home_stance(polaris_spec, engine):
    engine.walking = False
    q = engine.tick(DT)
    assert np.max(np.abs(q - polaris_spec.home_q)) < math.radians(8)  # sag offsets incl.
    np.testing.assert_allclose(engine.q_ik[:12], engine.q_ik[:12])
    legs = polaris_spec.leg_indices("left") + polaris_spec.leg_indices("right")
    # the pose without the sag feed-forward is the IK of the stance: within 2 deg of home
    assert np.max(np.abs(engine.q_ik[legs] - polaris_spec.home_q[legs])) < math.radians(2)


def test_feet_alternate_and_walk_forward(polaris_spec, engine):
    engine.set_default(replace(polaris_spec.walk, step_x=0.03))
    sides = _run_steps(engine, 6)
    assert sides[:6] == ["left", "right"] * 3
    # 6 steps of 3 cm done and the 7th begun: the walk centre is 21 cm on; the feet
    # landed at the centre of their own step, y_offset either side
    assert engine.centre[0] == pytest.approx(0.21)
    assert engine.feet["left"][0] == pytest.approx(0.15)
    assert engine.feet["right"][0] == pytest.approx(0.18)
    assert engine.feet["left"][1] - engine.feet["right"][1] == pytest.approx(0.11)


def test_sideways_steps_never_cross_the_feet(polaris_spec, engine):
    engine.set_default(replace(polaris_spec.walk, step_y=-0.04))  # to the right
    _run_steps(engine, 8)
    gap = engine.feet["left"][1] - engine.feet["right"][1]
    assert gap >= polaris_spec.foot.width - 1e-9
    assert engine.clamped_steps > 0
    assert engine.centre[1] < -0.1


def test_step_plan_replaces_the_queue_and_picks_the_foot(polaris_spec, thesis_engine):
    engine = thesis_engine
    engine.extend([polaris_spec.walk] * 5)
    big = replace(polaris_spec.walk, step_y=-0.02, step_pace=0.25)
    _run_steps(engine, 1)  # the left foot stepped; the right would be next
    engine.set_plan(StepPlan((big, polaris_spec.walk), first_foot="left"))
    assert len(engine.queue) == 2
    _run_steps(engine, 1)
    assert engine.step is not None
    done = []
    while len(done) < 2:
        st = engine.step
        engine.tick(DT)
        if engine.step is not st and st is not None:
            done.append((st.swing, st.params))
    assert done[0] == ("left", big)  # the plan's foot, the plan's parameters
    assert done[1][0] == "right"
    assert not engine.queue  # then the default walk goes on
    assert engine.step.params == engine.default


def test_swing_foot_lifts_to_step_height(polaris_spec, polaris_kin):
    eng = SingleStepEngine(polaris_spec, kinematics=polaris_kin, sag_compensation=None)
    eng.set_default(replace(polaris_spec.walk, step_height=0.05))
    lift = []
    for _ in range(int(2 * polaris_spec.walk.step_pace / DT)):
        eng.tick(DT)
        polaris_kin.fk_com_fast(eng.q)
        left, right = (np.array(v) for v in polaris_kin.sole_positions_fast())
        lift.append(abs(left[2] - right[2]))
    assert max(lift) == pytest.approx(0.05, abs=0.003)


def test_lipm_com_sway_stays_between_the_feet(polaris_spec, engine):
    ys = []
    for _ in range(int(4 * polaris_spec.walk.step_pace / DT)):
        engine.tick(DT)
        ys.append(engine.com_ref[1])
    ys = np.array(ys)
    assert ys.max() > 0.005 and ys.min() < -0.005  # it sways toward each stance foot
    assert np.all(np.abs(ys) < polaris_spec.walk.y_offset)  # never past the ankle
    assert np.max(np.abs(np.diff(ys))) < 0.004  # continuous at 100 Hz


def test_lipm_between_is_the_closed_form():
    w = omega(0.42)
    x0, x1, T = -0.01, 0.012, 0.26
    assert _lipm_between(x0, x1, w, T, 0.0) == pytest.approx(x0)
    assert _lipm_between(x0, x1, w, T, T) == pytest.approx(x1)
    v0 = w * (x1 - x0 * math.cosh(w * T)) / math.sinh(w * T)
    for t in (0.05, 0.13, 0.2):
        assert _lipm_between(x0, x1, w, T, t) == pytest.approx(lipm_state(x0, v0, w, t)[0])


def test_sag_feed_forward_bends_less_under_load(polaris_spec, engine):
    k = polaris_spec.index("left_knee")
    both = engine.sag.offsets(polaris_spec.home_q, 0.0, {"left": 0.5, "right": 0.5})
    one = engine.sag.offsets(polaris_spec.home_q, 0.0, {"left": 1.0, "right": 0.0})
    assert both[k] < 0  # the knee sags into more bend: aim less bent
    assert one[k] < both[k]  # single support: twice the load
    arms = [polaris_spec.index("left_elbow")]
    assert one[arms] == 0.0


def test_a_cop_off_the_ankle_is_a_moment_every_stance_joint_carries(polaris_spec, engine):
    """The ankle strategy's feed-forward: the weight pushed through a point 5 cm ahead
    of the ankle is a moment m·g·0.05 that the stance leg's pitch joints hold, so each
    aims that moment / its stiffness further; the unloaded leg and the roll joints keep
    their targets."""
    sag, q = engine.sag, polaris_spec.home_q
    load = {"left": 0.0, "right": 1.0}
    under = sag.offsets(q, 0.0, load)
    ahead = sag.offsets(q, 0.0, load, (0.05, 0.0))
    moment = sag.mass * 9.81 * 0.05
    for name in ("right_hip_pitch", "right_knee", "right_ankle_pitch"):
        i = polaris_spec.index(name)
        inv_k = sag.inv_k[list(sag.leg).index(i)]
        assert ahead[i] - under[i] == pytest.approx(moment * inv_k, rel=1e-6), name
    for name in ("right_ankle_roll", "right_hip_roll", "left_ankle_pitch", "left_knee"):
        i = polaris_spec.index(name)
        assert ahead[i] == pytest.approx(under[i], abs=1e-12), name
    inward = sag.offsets(q, 0.0, load, (0.0, 0.02))  # toward the left: the roll joints
    i = polaris_spec.index("right_ankle_roll")
    assert inward[i] - under[i] == pytest.approx(
        -sag.mass * 9.81 * 0.02 * sag.inv_k[list(sag.leg).index(i)], rel=1e-6)


def test_stride_engine_table_3_3(polaris_spec):
    st = StrideEngine(polaris_spec)
    s = StrideParams(torso_tilt=math.radians(5), hip_height=0.31, step_length=0.02,
                     step_height=0.04, frequency=1 / 0.65)
    p = st.to_walk_params(s)
    assert p.step_pace == pytest.approx(0.325)  # T = 650,000 us is two steps
    assert p.step_x == 0.02 and p.step_height == 0.04
    assert p.hip_pitch == pytest.approx(math.radians(5))
    d = polaris_spec.ik
    assert p.z_offset == pytest.approx(0.31 + d.thdz + d.hthfz)
    st.set_stride(s)
    for _ in range(70):
        q = st.tick(DT)
    assert np.all(np.isfinite(q))
    assert st.engine.steps_taken >= 2
    with pytest.raises(ParameterError):
        st.to_walk_params(replace(s, frequency=0.0))
    with pytest.raises(ParameterError):
        st.to_walk_params(replace(s, frequency=10.0))  # 50 ms steps: out of range


def test_hermite_key_frames_and_lipm_velocities():
    from polaris_cli.gait import _hermite, _lipm_between_vel

    p0, v0 = np.array([0.0, 0.01]), np.array([0.1, -0.2])
    p1, v1 = np.array([0.02, -0.01]), np.array([0.05, 0.3])
    T, e = 0.065, 1e-7
    np.testing.assert_allclose(_hermite(p0, v0, p1, v1, T, 0.0), p0)
    np.testing.assert_allclose(_hermite(p0, v0, p1, v1, T, T), p1)
    np.testing.assert_allclose((_hermite(p0, v0, p1, v1, T, e) - p0) / e, v0, atol=1e-5)
    np.testing.assert_allclose((p1 - _hermite(p0, v0, p1, v1, T, T - e)) / e, v1, atol=1e-5)
    w, Tss = omega(0.42), 0.26
    x0, x1 = np.array([-0.01, 0.05]), np.array([0.012, 0.05])
    a, b = _lipm_between_vel(x0, x1, w, Tss)
    np.testing.assert_allclose(a, (_lipm_between(x0, x1, w, Tss, e) - x0) / e, rtol=1e-4)
    np.testing.assert_allclose(b, (x1 - _lipm_between(x0, x1, w, Tss, Tss - e)) / e, rtol=1e-4)


def test_stop_and_go(polaris_spec, engine):
    engine.set_default(replace(polaris_spec.walk, step_x=0.02))
    _run_steps(engine, 3)
    engine.walking = False
    for _ in range(40):  # the step in progress finishes, then it stands
        q = engine.tick(DT)
    assert engine.step is None and np.all(np.isfinite(q))
    feet = {k: v.copy() for k, v in engine.feet.items()}
    engine.tick(DT)
    assert all(np.array_equal(feet[k], engine.feet[k]) for k in feet)
    engine.walking = True
    before = engine.steps_taken
    refs = []
    for _ in range(70):
        engine.tick(DT)
        refs.append(engine.com_ref.copy())
    assert engine.steps_taken >= before + 1
    assert np.max(np.abs(np.diff(np.array(refs), axis=0))) < 0.004  # no jump on restart


def test_in_range_plans_never_raise_mid_walk(polaris_spec, engine):
    """Table 3.4 allows combinations the leg cannot follow; the engine clamps them to the
    joint limits (as the servos would) instead of raising in the middle of a walk."""
    rng = np.random.default_rng(0)
    names = WalkParams.names()
    lo = np.array([polaris_spec.ranges[n][0] for n in names])
    hi = np.array([polaris_spec.ranges[n][1] for n in names])
    clamped = 0
    for _ in range(60):
        engine.reset()
        plan = [WalkParams.from_array(rng.uniform(lo, hi)) for _ in range(3)]
        engine.extend(plan)
        for _ in range(int(sum(p.step_pace for p in plan) / DT) + 3):
            q = engine.tick(DT)
            assert np.all(np.isfinite(q))
            assert np.all(engine.q_ik >= polaris_spec.lower - 1e-9)
            assert np.all(engine.q_ik <= polaris_spec.upper + 1e-9)
        clamped += engine.ik_clamped > 0
    assert clamped > 0  # some of these plans do need it


def test_a_plan_arriving_mid_step_keeps_its_first_foot(polaris_spec, thesis_engine):
    """The swing foot finishes its step, then the plan's first foot steps, even if it is
    the same foot (two steps in a row); the foot's end of step must not overrule it."""
    engine = thesis_engine
    big = replace(polaris_spec.walk, step_y=-0.03)
    for foot in ("left", "right"):
        engine.reset()
        for _ in range(3):
            engine.tick(DT)
        swinging = engine.step.swing
        first = swinging if foot == "left" else ("right" if swinging == "left" else "left")
        engine.set_plan(StepPlan((big,), first_foot=first))
        st = engine.step
        while engine.step is st:
            engine.tick(DT)
        assert engine.step.swing == first and engine.step.params == big


# ---------------------------------------------------------------- feedback mode


def _tick_until(eng, cond, limit=400):
    for _ in range(limit):
        eng.tick(DT)
        if cond():
            return
    raise AssertionError("condition never met")


def test_a_plan_in_double_support_starts_its_step_now(polaris_spec, polaris_kin):
    eng = SingleStepEngine(polaris_spec, kinematics=polaris_kin)
    _run_steps(eng, 2)
    _tick_until(eng, lambda: eng.step is not None and eng.t - eng.step.t0 < eng.step.t_ds / 2)
    swing_now = eng.step.swing
    other = "left" if swing_now == "right" else "right"
    step = replace(polaris_spec.walk, step_x=0.04, step_pace=0.25)
    t = eng.t
    eng.set_plan(StepPlan((step,), first_foot=other))
    assert eng.plan_start_kind == "now" and eng.plan_started_at == pytest.approx(t)
    assert eng.step.swing == other and eng.step.t0 == pytest.approx(t)
    assert eng.step.land[0] - eng.step.stance[0] == pytest.approx(0.04, abs=1e-9)


def test_a_plan_that_does_not_interrupt_lets_the_step_in_progress_finish(polaris_spec,
                                                                          polaris_kin):
    """interrupt=False (the table strategies'): in double support with the other foot
    named, the step in progress goes on and the plan's foot steps after it lands."""
    eng = SingleStepEngine(polaris_spec, kinematics=polaris_kin)
    _run_steps(eng, 2)
    _tick_until(eng, lambda: eng.step is not None and eng.t - eng.step.t0 < eng.step.t_ds / 2)
    swing_now, t0 = eng.step.swing, eng.step.t0
    other = "left" if swing_now == "right" else "right"
    step = replace(polaris_spec.walk, step_x=0.04, step_pace=0.25)
    eng.set_plan(StepPlan((step,), first_foot=other, interrupt=False))
    assert eng.step.swing == swing_now and eng.step.t0 == t0  # not dropped
    assert eng.plan_started_at is None or eng.plan_start_kind != "now"
    _tick_until(eng, lambda: eng.step is not None and eng.step.t0 > t0)
    assert eng.step.swing == other and eng.plan_start_kind == "boundary"
    assert eng.step.params.step_x == pytest.approx(0.04)


@pytest.mark.parametrize(("when", "which"), [("double support", "swing"),
                                           ("double support", "other"),
                                           ("single support", "swing")])
def test_earliest_touchdown_is_the_touchdown_a_plan_gets(polaris_spec, polaris_kin, when, which):
    # what strategies are told about timing must be what the gait then does: a plan that
    # asks for touchdown at once touches down earliest_touchdown() s later
    eng = SingleStepEngine(polaris_spec, kinematics=polaris_kin)
    _run_steps(eng, 2)
    if when == "double support":
        _tick_until(eng, lambda: eng.step is not None and eng.t - eng.step.t0 < eng.step.t_ds / 2)
    else:
        _tick_until(eng, lambda: eng.step is not None and eng.t - eng.step.t0 > 0.12)
    foot = eng.step.swing if which == "swing" else _other_side(eng.step.swing)
    soonest = eng.earliest_touchdown(foot)
    assert eng.phase()[3][0 if foot == "left" else 1] == soonest
    t = eng.t
    eng.set_plan(StepPlan((polaris_spec.walk, polaris_spec.walk), first_foot=foot,
                          foothold=(0.0, 0.11 if foot == "left" else -0.11), swing_time=0.0))
    st = eng.step
    assert st.swing == foot
    _tick_until(eng, lambda: eng.step is not st)
    assert eng.t - t == pytest.approx(soonest, abs=DT + 1e-9)
    assert soonest >= (MIN_SWING if when == "double support" else MIN_SWING_LEFT) - 1e-9


def _other_side(side: str) -> str:
    return "left" if side == "right" else "right"


def test_a_plan_mid_swing_takes_over_the_foot_in_the_air(polaris_spec, polaris_kin):
    eng = SingleStepEngine(polaris_spec, kinematics=polaris_kin)
    _run_steps(eng, 2)
    _tick_until(eng, lambda: eng.step is not None and eng.t - eng.step.t0 > 0.15)
    st = eng.step
    step = replace(polaris_spec.walk, step_x=0.10, step_pace=0.3)
    eng.set_plan(StepPlan((step, polaris_spec.walk), first_foot=st.swing))
    assert eng.plan_start_kind == "swing" and eng.step is st
    assert st.land[0] - st.stance[0] == pytest.approx(0.10, abs=1e-9)
    before = st.cur.copy()
    eng.tick(DT)
    # the swing blends toward the new foothold: no jump, and it lands there
    assert np.linalg.norm(st.cur - before) < 0.02
    _tick_until(eng, lambda: eng.step is not st)
    assert eng.feet[st.swing][0] - st.stance[0] == pytest.approx(0.10, abs=1e-9)
    # the plan's second step is the other foot's
    assert eng.step.swing != st.swing


def test_a_replan_on_a_swings_last_tick_keeps_the_com_reference_smooth(polaris_spec,
                                                                         polaris_kin):
    """dcm_step re-plans every tick, to the tick the foot lands.  Re-planning the CoM's
    single-support segment over the 0 s left divided by sinh(0): the next step began
    with a 142 m/s reference velocity and its reference swung 1 m (measured, sweep
    seed 31).  Re-plan every tick, short swings, moving footholds: the reference moves
    no faster than a walk's few tenths of a m/s."""
    eng = SingleStepEngine(polaris_spec, kinematics=polaris_kin)
    _run_steps(eng, 2)
    speeds = []
    for k in range(120):
        st = eng.step
        if st is not None:
            sign = 1.0 if st.swing == "left" else -1.0
            eng.set_plan(StepPlan((polaris_spec.walk, polaris_spec.walk), first_foot=st.swing,
                                  foothold=(0.02 * math.sin(k / 5), sign * (0.11 + 0.01 * (k % 3))),
                                  swing_time=0.04))
        before = eng.com_ref.copy()
        eng.tick(DT)
        speeds.append(float(np.linalg.norm(eng.com_ref - before)) / DT)
        assert np.all(np.abs(eng.com_vel) < 2.0), eng.com_vel
    assert eng.steps_taken >= 8  # the short swings did land, many times
    assert max(speeds) < 2.0


def test_the_thesis_mode_waits_for_the_step_boundary(polaris_spec, polaris_kin):
    eng = SingleStepEngine(polaris_spec, kinematics=polaris_kin, mode="thesis")
    _run_steps(eng, 2)
    _tick_until(eng, lambda: eng.step is not None and eng.t - eng.step.t0 > 0.15)
    st = eng.step
    eng.set_plan(StepPlan((replace(polaris_spec.walk, step_x=0.04),), first_foot=st.swing))
    assert eng.plan_started_at is None and eng.step is st
    _tick_until(eng, lambda: eng.step is not st)
    assert eng.plan_start_kind == "boundary" and eng.step.swing == st.swing


def test_an_unknown_gait_mode_names_the_choices(polaris_spec):
    from polaris_cli.errors import UnknownNameError

    with pytest.raises(UnknownNameError, match="feedback, thesis"):
        SingleStepEngine(polaris_spec, mode="closed")


def test_a_retargeted_swing_lands_within_1cm_in_sim(polaris_spec):
    """pybullet, walking in place: mid-swing, the foot in the air is told to land 8 cm
    ahead; sim truth 50 ms after touchdown has it within 1 cm of that, relative to the
    stance sole."""
    from polaris_cli.experiment import TrialSpec
    from polaris_cli.trial import build_rig

    spec = TrialSpec("open_loop", direction="back", impulse_ns=0.0, seed=2)
    rig = build_rig(spec, polaris_spec, [])
    gait, be = rig.gait, rig.backend
    try:
        while gait.steps_taken < 3 or gait.t - gait.step.t0 < 0.12:
            rig.loop.tick()
        st = gait.step
        gait.set_plan(StepPlan((replace(polaris_spec.walk, step_x=0.08, step_pace=0.3),
                                polaris_spec.walk), first_foot=st.swing))
        while rig.loop.obs.t < st.t0 + st.dur + 0.05:
            rig.loop.tick()
        soles = be.sole_positions()
        i, j = (0, 1) if st.swing == "left" else (1, 0)
        got = soles[i, :2] - soles[j, :2]
        want = st.land - st.stance
    finally:
        rig.close()
    assert not rig.judge.fell
    assert np.hypot(*(got - want)) < 0.01, (got, want)


def test_a_plan_for_the_foot_on_the_ground_waits_for_the_swing_to_land(polaris_spec,
                                                                        polaris_kin):
    eng = SingleStepEngine(polaris_spec, kinematics=polaris_kin)
    _run_steps(eng, 2)
    _tick_until(eng, lambda: eng.step is not None and eng.t - eng.step.t0 > 0.15)
    st = eng.step
    grounded = "left" if st.swing == "right" else "right"
    step = replace(polaris_spec.walk, step_x=0.05)
    eng.set_plan(StepPlan((step,), first_foot=grounded))
    assert eng.step is st and eng.plan_started_at is None
    _tick_until(eng, lambda: eng.step is not st)
    assert eng.step.swing == grounded and eng.step.params == step
    assert eng.plan_start_kind == "boundary"


def test_the_feedback_swing_sole_is_level_under_a_tilted_torso(polaris_spec, polaris_kin,
                                                               monkeypatch):
    """With the estimate saying the torso is pitched 10 deg and rolled 5 deg, the swing
    leg's joints put its sole level in the world, at the asked offset from the stance
    (the task-space loop off: it would aim past the target by the measured error)."""
    import polaris_cli.gait as gait_mod
    from polaris_cli.estimation import Estimate, _rot_tilt

    monkeypatch.setattr(gait_mod, "FOOT_KP", 0.0)
    monkeypatch.setattr(gait_mod, "FOOT_KD", 0.0)
    eng = SingleStepEngine(polaris_spec, kinematics=polaris_kin, sag_compensation=None)
    R = _rot_tilt(math.radians(5), math.radians(10))
    polaris_kin.fk_com_fast(polaris_spec.home_q)
    left, right = (np.array(v) for v in polaris_kin.sole_positions_fast())
    soles = {"left": R @ left, "right": R @ right}
    eng.est = Estimate(0.0, R, math.radians(5), math.radians(10), "right", soles,
                       np.zeros(3), np.zeros(3), np.zeros(2), 4.85, (True, True))
    q = polaris_spec.home_q.copy()
    eng._swing_leg(q, "left", np.array([0.06, 0.12]), 0.02)
    poses = polaris_kin.sole_poses(q)
    sole_world = R @ np.array(poses["left"].rotation)
    assert math.degrees(math.acos(min(1.0, sole_world[2, 2]))) < 0.5
    got = R @ np.array(poses["left"].translation) - soles["right"]
    np.testing.assert_allclose(got, [0.06, 0.12, 0.02], atol=2e-3)


def test_the_sag_feed_forward_assumes_the_gains_the_servos_run_at(polaris_spec, polaris_kin):
    """No override: each joint's robot.toml gain; a backend's p_gain option: that one;
    sag_p_gain: what the gait is told to assume; no sag where the servos do not sag."""
    from types import SimpleNamespace

    from polaris_cli.gait import SagCompensation, SingleStepEngine

    def inv_k(engine):  # noqa: ANN001, ANN202
        return engine.sag.inv_k

    own = SagCompensation(polaris_spec, polaris_kin).inv_k
    stiff = SagCompensation(polaris_spec, polaris_kin, 1700.0).inv_k
    np.testing.assert_allclose(stiff, own * 850.0 / 1700.0)
    sim = SimpleNamespace(servo_sag=True, p_gain=None)
    eng = SingleStepEngine.for_backend(polaris_spec, sim)
    np.testing.assert_array_equal(inv_k(eng), own)
    eng = SingleStepEngine.for_backend(polaris_spec, SimpleNamespace(servo_sag=True,
                                                                      p_gain=1700.0))
    np.testing.assert_array_equal(inv_k(eng), stiff)
    eng = SingleStepEngine.for_backend(polaris_spec, SimpleNamespace(servo_sag=True,
                                                                      p_gain=425.0),
                                       sag_p_gain=1700.0)
    np.testing.assert_array_equal(inv_k(eng), stiff)
    assert SingleStepEngine.for_backend(polaris_spec, SimpleNamespace(servo_sag=False),
                                        sag_p_gain=1700.0).sag is None
