"""The pybullet backend: servo model, IMU, sim truth, pushes, falls, and the CI walk."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

pytest.importorskip("pybullet")

from polaris_cli.backends.base import Pushable  # noqa: E402
from polaris_cli.backends.pybullet import (  # noqa: E402
    P_GAIN_DEFAULT,
    TICKS_PER_RAD,
    PybulletBackend,
    servo_gains,
)
from polaris_cli.control import ControlLoop, WalkJudge, tilt_of  # noqa: E402
from polaris_cli.errors import DeviceError, ParameterError  # noqa: E402
from polaris_cli.gait import SingleStepEngine  # noqa: E402
from polaris_cli.lipm import convex_hull, signed_distance  # noqa: E402
from polaris_cli.surfaces import load_surface  # noqa: E402
from polaris_cli.types import JointTargets, Push  # noqa: E402


def _standing(spec, surface="concrete", seed=0, seconds=1.0, **kw):
    be = PybulletBackend(**kw)
    be.reset(spec, load_surface(surface), seed)
    gait = SingleStepEngine(spec)
    gait.walking = False
    loop = ControlLoop(be, spec, gait)
    loop.run(seconds)
    return be, loop


def _walk(spec, seconds, surface="concrete", **params):
    be = PybulletBackend()
    be.reset(spec, load_surface(surface), 0)
    gait = SingleStepEngine(spec, default=replace(spec.walk, **params))
    judge = WalkJudge(spec.fall_tilt)
    loop = ControlLoop(be, spec, gait, judges=[judge])
    loop.run(seconds, stop_on_fall=True, fallen=lambda: judge.fell)
    be.close()
    return judge.summary(), gait


# ----------------------------------------------------------------------- servo model


def test_servo_gains_follow_the_mx_control_table():
    # KPP = P/128 PWM per pulse, 885 = 100 % duty: stiffness = stall * KPP * ticks/rad / 885
    kp, kd = servo_gains(10.0, 850.0)
    assert kp == pytest.approx(10.0 * 850 / 128 * TICKS_PER_RAD / 885, rel=1e-12)
    assert kp == pytest.approx(48.9, abs=0.1)
    assert kd == 0.0
    assert P_GAIN_DEFAULT == 850.0


def test_servo_torque_stays_inside_the_torque_speed_line(polaris_spec):
    be = PybulletBackend()
    be.reset(polaris_spec, load_surface("concrete"), 0)
    rng = np.random.default_rng(1)
    for _ in range(200):
        be.goal = rng.uniform(-3, 3, polaris_spec.dof)
        q = rng.uniform(-3, 3, polaris_spec.dof)
        dq = rng.uniform(-12, 12, polaris_spec.dof)
        tau = be.servo_torque(q, dq)
        lim = be.stall * np.maximum(0.0, 1.0 - np.abs(dq) / be.w0)
        assert np.all(np.abs(tau) <= lim + 1e-12)
    # at rest with a large error it gives its stall torque, at no-load speed nothing
    be.goal = np.full(polaris_spec.dof, 1.0)
    tau = be.servo_torque(np.zeros(polaris_spec.dof), np.zeros(polaris_spec.dof))
    np.testing.assert_allclose(tau, be.stall)
    assert np.all(be.servo_torque(np.zeros(polaris_spec.dof), be.w0 * 1.0) == 0.0)
    be.close()


def test_servo_speed_is_limited_by_the_no_load_speed(polaris_spec):
    # a free arm joint asked to move far never exceeds its servo's no-load speed
    be = PybulletBackend()
    be.reset(polaris_spec, load_surface("concrete"), 0)
    i = polaris_spec.index("left_shoulder_pitch")
    goal = be.q.copy()
    goal[i] = -2.5
    top = 0.0
    for _ in range(60):
        be.write(JointTargets(goal))
        be.step()
        top = max(top, abs(be.dq[i]))
    w0 = polaris_spec.servo_models["MX-64"].no_load_speed
    assert 0.5 * w0 < top <= w0 * 1.01
    be.close()


# ----------------------------------------------------------------------- standing


def test_standing_com_inside_support_polygon_and_imu_reads_gravity(polaris_spec):
    be, loop = _standing(polaris_spec, seconds=1.0)
    f = polaris_spec.foot
    corners = np.array([[f.toe, f.width / 2], [f.toe, -f.width / 2],
                        [-f.heel, -f.width / 2], [-f.heel, f.width / 2]])
    acc = []
    margin = []
    for _ in range(100):
        obs = loop.tick()
        soles = be.sole_positions()
        poly = convex_hull(np.vstack([corners + s[:2] for s in soles]))
        margin.append(signed_distance(obs.truth.com[:2], poly))
        acc += [s.acc for s in be.imu_burst()]
    assert obs.truth.foot_contacts == (True, True) and not obs.truth.other_contact
    # lipm.signed_distance is negative inside: the CoM stays > 3 cm inside the two feet
    assert max(margin) < -0.03
    bias, _ = be.imu_bias
    g = np.linalg.norm(np.mean(acc, axis=0) - bias)
    assert abs(g - 9.81) < 0.05
    assert not be.fallen()
    be.close()


@pytest.mark.parametrize("model", ["phidget_spatial_precision", "mpu6050"])
def test_imu_noise_models_are_seeded(polaris_spec, model):
    def samples(seed, unit="robot"):
        be, loop = _standing(polaris_spec, seconds=0.05, seed=seed, imu_model=model,
                             imu_unit=unit)
        out = np.array([s.acc for s in be.imu_samples()])
        bias = be.imu_bias
        be.close()
        return out, bias

    a1, b1 = samples(7)
    a2, b2 = samples(7)
    a3, b3 = samples(8)
    np.testing.assert_array_equal(a1, a2)
    assert not np.array_equal(a1, a3)  # the noise is the trial's
    # the robot's one unit: the bias its calibration measured, whatever the trial
    np.testing.assert_array_equal(b1[0], b3[0])
    t7, t8 = samples(7, "trial")[1], samples(8, "trial")[1]
    assert not np.array_equal(t7[0], t8[0]) and not np.array_equal(t7[0], b1[0])
    # the same noise either way: only the bias differs
    a7 = samples(7, "trial")[0]
    np.testing.assert_allclose(a7 - t7[0], a1 - b1[0], atol=1e-12)


def test_imu_unit_is_checked():
    with pytest.raises(ParameterError, match="imu_unit = 'mine'; give one of robot, trial"):
        PybulletBackend(imu_unit="mine")


def test_imu_rate_gives_several_samples_per_tick(polaris_spec):
    be = PybulletBackend(physics_hz=1000, imu_rate=1000)
    be.reset(polaris_spec, load_surface("concrete"), 0)
    be.read()
    be.step()
    be.read()
    burst = be.imu_burst()
    assert len(burst) == 10
    assert np.all(np.diff([s.t for s in burst]) > 0)
    assert burst[-1].t == pytest.approx(be.t)
    be.close()


# ----------------------------------------------------------------------- truth, pushes


def test_push_moves_the_torso_in_the_push_direction(polaris_spec):
    be, loop = _standing(polaris_spec, seconds=0.5, imu_model="ideal")
    assert isinstance(be, Pushable)
    t0 = be.t
    be.apply_push(Push(angle_deg=90.0, force=27.0, duration=0.1, t_start=t0))  # hit right
    ay = []
    for _ in range(10):
        loop.tick()
        ay += [s.acc[1] for s in be.imu_burst()]
    v = be.truth().base_lin_vel
    assert v[1] > 0.05  # pushed to the left (+y)
    assert abs(v[1]) > 3 * abs(v[0])
    # the accelerometer saw it: specific force along +y, of the order of F/m = 3.9 m/s^2
    assert max(ay) > 1.0
    be.close()


def test_a_strong_push_is_a_fall_in_sim_truth(polaris_spec):
    be, loop = _standing(polaris_spec, seconds=0.3)
    be.apply_push(Push(angle_deg=180.0, force=150.0, duration=0.2, t_start=be.t))
    judge = WalkJudge(polaris_spec.fall_tilt)
    loop.judges = [judge]
    loop.run(3.0, stop_on_fall=True, fallen=lambda: judge.fell)
    assert judge.fell and be.fallen()
    tr = be.truth()
    assert tr.other_contact or tilt_of(tr.base_quat) > polaris_spec.fall_tilt
    assert tr.base_lin_vel is not None
    be.close()


def test_misuse_is_a_clear_error(polaris_spec):
    be = PybulletBackend()
    with pytest.raises(DeviceError):
        be.read()
    be.reset(polaris_spec, load_surface("concrete"), 0)
    with pytest.raises(ParameterError):
        be.write(JointTargets(np.zeros(3)))
    with pytest.raises(ParameterError):
        be.apply_push(Push(0.0, 10.0, duration=0.0))
    with pytest.raises(ParameterError):
        PybulletBackend(physics_hz=0)
    with pytest.raises(ParameterError, match="no joint armature"):
        PybulletBackend(armature="joint")
    be.close()


def test_stable_armature_puts_only_what_the_servo_law_needs_on_the_links(polaris_spec):
    """armature="stable": each link's inertia about its joint axis is lifted to
    STABLE_MARGIN x B x h (no more than the servo's rotor inertia), less than "link"
    adds, and standing still the joints do not chatter."""
    from polaris_cli.backends.pybullet import STABLE_MARGIN
    from polaris_cli.servos import ARMATURE

    full, stable = PybulletBackend(), PybulletBackend(armature="stable")
    full.reset(polaris_spec, load_surface("concrete"), 0)
    stable.reset(polaris_spec, load_surface("concrete"), 0)
    try:
        names = {full.p.getJointInfo(full.body, k, physicsClientId=full.cid)[1].decode(): k
                 for k in range(full.nlinks)}
        damping = stable.servos.stall / stable.servos.w0 + stable.servos.kd
        totals = [0.0, 0.0]
        for i, j in enumerate(polaris_spec.joints):
            k = names[j.name]
            axis = np.abs(full.p.getJointInfo(full.body, k, physicsClientId=full.cid)[13])
            about = [float(np.dot(b.p.getDynamicsInfo(b.body, k, physicsClientId=b.cid)[2],
                                  axis)) for b in (full, stable)]
            assert about[1] >= STABLE_MARGIN * damping[i] * stable.h * (1 - 1e-9)
            assert about[1] <= about[0] + 1e-12
            totals = [totals[0] + about[0], totals[1] + about[1]]
        rotors = sum(ARMATURE[j.servo_model] for j in polaris_spec.joints)
        assert totals[0] - totals[1] > 0.5 * rotors  # most of the rotors' inertia is gone
    finally:
        full.close()
        stable.close()
    be, loop = _standing(polaris_spec, seconds=1.0, armature="stable")
    st = be.p.getJointStates(be.body, list(range(be.nlinks)), physicsClientId=be.cid)
    assert max(abs(s[1]) for s in st) < 0.1  # rad/s: at rest, not chattering
    be.close()


def test_targets_are_clamped_to_joint_limits(polaris_spec):
    be = PybulletBackend()
    be.reset(polaris_spec, load_surface("concrete"), 0)
    be.write(JointTargets(np.full(polaris_spec.dof, 100.0)))
    np.testing.assert_array_equal(be.goal, polaris_spec.upper)
    be.close()


# ----------------------------------------------------------------------- the CI walk


def test_ci_walk_five_seconds_forward_no_fall(polaris_spec):
    res, gait = _walk(polaris_spec, 5.0, step_x=0.03)
    assert not res["fell"]
    assert res["forward_m"] > 0.15  # 15 steps of 3 cm, minus the start-up
    assert abs(res["left_m"]) < 0.1
    assert res["torso_tilt_max_deg"] < 15
    assert gait.steps_taken >= 15


# ----------------------------------------------------------------------- acceptance (slow)


@pytest.mark.slow
@pytest.mark.parametrize("surface", ["concrete", "carpet", "turf"])
def test_walk_in_place_sixty_seconds(polaris_spec, surface):
    res, _ = _walk(polaris_spec, 60.0, surface=surface)
    assert not res["fell"], res


@pytest.mark.slow
def test_walk_forward_two_metres_on_concrete(polaris_spec):
    res, _ = _walk(polaris_spec, 40.0, step_x=0.03)
    assert not res["fell"] and res["forward_m"] >= 2.0, res


@pytest.mark.slow
@pytest.mark.parametrize("params,axis,sign", [({"step_y": 0.03}, "left_m", 1),
                                              ({"step_y": -0.03}, "left_m", -1),
                                              ({"step_x": -0.03}, "forward_m", -1)])
def test_walk_sideways_and_backwards(polaris_spec, params, axis, sign):
    res, _ = _walk(polaris_spec, 20.0, **params)
    assert not res["fell"], res
    assert sign * res[axis] > 0.3, res
    assert math.isfinite(res["foot_slip_m"])


def test_control_loop_seam_hides_truth_and_passes_plans(polaris_spec):
    from polaris_cli.types import StepPlan

    be = PybulletBackend()
    be.reset(polaris_spec, load_surface("concrete"), 0)
    gait = SingleStepEngine(polaris_spec)
    seen = []
    big = replace(polaris_spec.walk, step_y=-0.02)

    def hook(obs, burst):
        assert obs.truth is None  # strategies never see sim truth
        seen.append(len(burst))
        if len(seen) == 5:
            return StepPlan((big,), first_foot="right")
        return None

    loop = ControlLoop(be, polaris_spec, gait, hooks=[hook])
    loop.run(1.0)
    assert set(seen[1:]) == {5}  # 500 Hz physics: 5 IMU samples per 100 Hz tick
    assert gait.steps_taken >= 2
    assert loop.timing.ticks == 100 and 0 < loop.timing.control_share < 1
    be.close()


def test_gui_without_a_display_is_a_clear_error(polaris_spec, monkeypatch):
    import sys

    if not sys.platform.startswith("linux"):
        pytest.skip("the DISPLAY check is for X11/Wayland")
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    with pytest.raises(DeviceError, match="display"):
        PybulletBackend(gui=True).reset(polaris_spec, load_surface("concrete"), 0)


def test_imu_saturates_at_its_full_scale(polaris_spec):
    from polaris_cli.backends.pybullet import FULL_SCALE

    be, loop = _standing(polaris_spec, seconds=0.2, imu_model="mpu6050")
    be.apply_push(Push(angle_deg=0.0, force=400.0, duration=0.05, t_start=be.t))
    acc = []
    for _ in range(10):
        loop.tick()
        acc += [s.acc for s in be.imu_burst()]
    acc = np.array(acc)
    limit = FULL_SCALE["mpu6050"][0]
    assert np.max(np.abs(acc)) <= limit + 1e-9
    assert np.isclose(np.max(np.abs(acc[:, 0])), limit)  # 58 m/s^2 push: clipped at 2 g
    be.close()


def test_reset_restores_the_settled_world_bit_for_bit(polaris_spec):
    import time

    def episode(be, seed):
        be.reset(polaris_spec, load_surface("concrete"), seed)
        gait = SingleStepEngine(polaris_spec, default=replace(polaris_spec.walk, step_x=0.03))
        loop = ControlLoop(be, polaris_spec, gait)
        loop.run(1.0)
        return be.truth().base_pos.copy(), np.array([s.acc for s in be.imu_samples()])

    fresh = PybulletBackend()
    p1, a1 = episode(fresh, 4)
    fresh.close()
    reused = PybulletBackend()
    episode(reused, 9)  # a different episode first
    t0 = time.perf_counter()
    reused.reset(polaris_spec, load_surface("concrete"), 4)
    fast = time.perf_counter() - t0
    p2, a2 = episode(reused, 4)
    np.testing.assert_array_equal(p1, p2)
    np.testing.assert_array_equal(a1, a2)
    assert fast < 0.02
    # another surface rebuilds the world
    reused.reset(polaris_spec, load_surface("turf"), 4)
    assert reused.surface.name == "turf"
    reused.close()


def test_randomised_masses_and_servo_torque_reach_the_physics() -> None:
    from polaris_cli.backends.pybullet import PybulletBackend
    from polaris_cli.robot import load_robot
    from polaris_cli.surfaces import load_surface

    spec = load_robot("polaris")
    plain = PybulletBackend(settle=0.0)
    plain.reset(spec, load_surface("concrete"), 0)
    heavy = PybulletBackend(settle=0.0, mass_scale=[1.1] * 40, torque_scale=[0.8] * 20)
    heavy.reset(spec, load_surface("concrete"), 0)
    try:
        assert abs(heavy.mass - 1.1 * plain.mass) < 1e-6
        assert np.allclose(heavy.stall, 0.8 * plain.stall)
    finally:
        plain.close()
        heavy.close()


@pytest.mark.parametrize(("side", "dist"), [("front", 0.3), ("right", 0.5)])
def test_pendulum_body_delivers_about_its_momentum(side: str, dist: float) -> None:
    """A 2 kg ball on the rope hits the walking robot: the impulse it hands over is of the
    order of its m·v (what the force model assumes), less for a heavier robot moving
    away, more when the torso's sway carries it toward the ball (measured 3.1 N·s for a
    2.7 N·s ball on the right, where the torso sways into it at the push time)."""
    from polaris_cli.experiment import TrialSpec
    from polaris_cli.push import pendulum_impulse
    from polaris_cli.trial import run_trial

    r = run_trial(TrialSpec(strategy="open_loop", direction=side, distance_m=dist, seed=0,
                            options=(("push_model", "pendulum"),)), window=0.5)
    assert r.delivered_impulse_ns is not None
    assert 0.3 * pendulum_impulse(dist) < r.delivered_impulse_ns < 1.5 * pendulum_impulse(dist)
    assert any("pendulum body delivered" in e for _, e in r.timeline)


def test_the_pendulum_body_records_when_it_first_touches() -> None:
    """The ball is released to hit at the push time, but the walking torso sways toward
    or away from it: the backend keeps the moment of first contact, which the detector's
    calibration times the push from (measured 28 ms before the nominal moment here)."""
    from polaris_cli.experiment import TrialSpec
    from polaris_cli.robot import load_robot
    from polaris_cli.trial import build_rig

    spec = TrialSpec("open_loop", direction="back", distance_m=0.4, seed=1,
                     options=(("push_model", "pendulum"),))
    rig = build_rig(spec, load_robot("polaris"), [])
    try:
        assert rig.backend.pendulum_contact_t is None
        while rig.loop.obs is None or rig.loop.obs.t < rig.t_push + 0.2:
            rig.loop.tick()
        t = rig.backend.pendulum_contact_t
        assert t is not None and abs(t - rig.t_push) < 0.06 and t != rig.t_push
        assert rig.backend.pendulum_impulse > 0.5
    finally:
        rig.close()
