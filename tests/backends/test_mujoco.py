"""The MuJoCo backend: stance, walk, pushes, the truth seam, and the servo model it
shares with pybullet (skipped without the optional mujoco package)."""

from __future__ import annotations

import sys

import numpy as np
import pytest

pytest.importorskip("mujoco", reason="the mujoco backend needs mujoco: "
                    "pip install 'polaris-cli[mujoco]'")

from polaris_cli.backends.base import Pushable  # noqa: E402
from polaris_cli.backends.mujoco import MujocoBackend, MujocoMissing, soft_contact  # noqa: E402
from polaris_cli.control import ControlLoop, WalkJudge  # noqa: E402
from polaris_cli.errors import DeviceError, ParameterError  # noqa: E402
from polaris_cli.gait import SingleStepEngine  # noqa: E402
from polaris_cli.servos import ServoBank  # noqa: E402
from polaris_cli.surfaces import load_surface  # noqa: E402
from polaris_cli.types import JointTargets, Push  # noqa: E402


def _standing(spec, surface="concrete", seconds=0.5, **kw):
    be = MujocoBackend(**kw)
    be.reset(spec, load_surface(surface), 0)
    gait = SingleStepEngine.for_backend(spec, be)
    gait.walking = False
    loop = ControlLoop(be, spec, gait)
    loop.run(seconds)
    return be, loop


@pytest.mark.parametrize("surface", ["concrete", "turf"])
def test_reset_puts_the_soles_on_the_ground_and_the_robot_stands(polaris_spec, surface):
    be = MujocoBackend(imu_model="ideal")
    obs = be.reset(polaris_spec, load_surface(surface), 0)
    assert obs.t == 0.0 and obs.truth is not None
    soles = be.sole_positions()
    assert np.all(soles[:, 2] < 0.0) and np.all(soles[:, 2] > -0.004)  # mm of sinkage
    assert np.allclose(soles[:, 1], [0.055, -0.055], atol=0.005)
    assert be.contacts() == ((True, True), False)
    assert be.tilt() < np.radians(3.0)
    assert obs.imu.acc[2] == pytest.approx(9.81, abs=0.3)  # still: reads gravity
    assert np.linalg.norm(obs.imu.gyro) < 0.1
    gait = SingleStepEngine.for_backend(polaris_spec, be)
    gait.walking = False
    ControlLoop(be, polaris_spec, gait).run(1.0)
    assert not be.fallen() and be.contacts()[0] == (True, True)
    be.close()


@pytest.mark.parametrize("surface", ["concrete", "carpet", "turf"])
def test_five_seconds_walking_in_place_does_not_fall(polaris_spec, surface):
    be = MujocoBackend()
    be.reset(polaris_spec, load_surface(surface), 0)
    gait = SingleStepEngine.for_backend(polaris_spec, be)
    judge = WalkJudge(polaris_spec.fall_tilt)
    ControlLoop(be, polaris_spec, gait, judges=[judge]).run(5.0)
    s = judge.summary()
    assert not s["fell"] and gait.steps_taken >= 14
    assert s["torso_tilt_rms_deg"] < 5.0
    be.close()


@pytest.mark.parametrize("angle,axis", [(90.0, 1), (0.0, 0)])
def test_a_push_moves_the_torso_in_the_push_direction(polaris_spec, angle, axis):
    be, loop = _standing(polaris_spec, seconds=0.3, imu_model="ideal")
    assert isinstance(be, Pushable)
    v0 = be.truth().base_lin_vel
    be.apply_push(Push(angle_deg=angle, force=27.0, duration=0.1, t_start=be.t))
    acc = []
    for _ in range(10):
        loop.tick()
        acc += [s.acc[axis] for s in be.imu_burst()]
    dv = be.truth().base_lin_vel - v0
    assert dv[axis] > 0.05  # hit on the right pushes +y, on the back +x
    assert abs(dv[axis]) > 3 * abs(dv[1 - axis])
    assert max(acc) > 1.0  # the accelerometer felt it (F/m = 3.9 m/s^2)
    be.close()


def test_a_strong_push_is_a_fall_in_sim_truth(polaris_spec):
    be, loop = _standing(polaris_spec, seconds=0.3)
    be.apply_push(Push(angle_deg=180.0, force=150.0, duration=0.2, t_start=be.t))
    judge = WalkJudge(polaris_spec.fall_tilt)
    loop.judges = [judge]
    loop.run(3.0, stop_on_fall=True, fallen=lambda: judge.fell)
    assert judge.fell and be.fallen()
    be.close()


def test_truth_never_reaches_what_strategies_see(polaris_spec):
    be = MujocoBackend()
    obs = be.reset(polaris_spec, load_surface("concrete"), 0)
    assert obs.truth is not None and obs.without_truth().truth is None
    seen = []

    def hook(o, burst):
        assert o.truth is None  # the loop hands strategies Observation.without_truth()
        seen.append(len(burst))

    ControlLoop(be, polaris_spec, SingleStepEngine.for_backend(polaris_spec, be),
                hooks=[hook]).run(0.5)
    assert set(seen[1:]) == {5}  # 500 Hz physics: 5 IMU samples per 100 Hz tick
    be.close()


def test_servo_torque_is_the_pybullet_backends_for_the_same_state(polaris_spec):
    pytest.importorskip("pybullet")
    from polaris_cli.backends.pybullet import PybulletBackend

    mj, pb = MujocoBackend(), PybulletBackend()
    mj.reset(polaris_spec, load_surface("concrete"), 0)
    pb.reset(polaris_spec, load_surface("concrete"), 0)
    assert type(mj.servos) is type(pb.servos) is ServoBank  # one implementation
    for name in ("kp", "kd", "stall", "w0", "duty_gain"):
        np.testing.assert_array_equal(getattr(mj.servos, name), getattr(pb.servos, name))
    rng = np.random.default_rng(1)
    for _ in range(20):
        goal = rng.uniform(-1, 1, polaris_spec.dof)
        mj.goal = pb.goal = goal
        q, dq = rng.uniform(-1, 1, polaris_spec.dof), rng.uniform(-8, 8, polaris_spec.dof)
        np.testing.assert_array_equal(mj.servo_torque(q, dq), pb.servo_torque(q, dq))
    # and the physics loop drives the joints with it, every sub-step
    calls = []
    inner = mj.servos.torque_into

    def spy(goal, q, dq, tau):
        out = inner(goal, q, dq, tau)
        calls.append(out.copy())
        np.testing.assert_array_equal(out, pb.servos.torque(goal, q, dq))
        return out

    mj.servos.torque_into = spy
    mj.write(JointTargets(polaris_spec.home_q))
    mj.step()
    assert len(calls) == mj.substeps == 5
    np.testing.assert_array_equal(mj.d.qfrc_applied[mj.vadr], calls[-1])
    mj.close()
    pb.close()


def test_soft_ground_is_bullets_implicit_spring_damper(polaris_spec):
    """turf: MuJoCo's contact rows carry R = 1/(h(c'+hk')), B = 1/h, K·d = k'/(h(c'+hk'))
    with k' = k/2, c' = 2c (Bullet's combination of ground and sole)."""
    import mujoco

    turf = load_surface("turf")
    be = MujocoBackend()
    be.reset(polaris_spec, turf, 0)
    mujoco.mj_forward(be.m, be.d)
    k, c, h = turf.contact_stiffness / 2, 2 * turf.contact_damping, be.h
    d = be.d
    normal = [i for i in range(d.nefc)
              if d.efc_type[i] == mujoco.mjtConstraint.mjCNSTR_CONTACT_ELLIPTIC
              and (i == 0 or d.efc_id[i] != d.efc_id[i - 1])]
    assert len(normal) == 8  # 4 corners per sole
    for i in normal:
        stiff, damp, imp = d.efc_KBIP[i, 0], d.efc_KBIP[i, 1], d.efc_KBIP[i, 2]
        assert d.efc_R[i] == pytest.approx(1 / (h * (c + h * k)), rel=1e-9)
        assert damp == pytest.approx(1 / h, rel=1e-9)
        assert stiff * imp == pytest.approx(k / (h * (c + h * k)), rel=1e-9)
    # standing sinkage: the robot's weight on 8 springs of k' (70 N / 8 / 4e3 N/m)
    expected = be.mass * 9.81 / (8 * k)
    assert -be.sole_positions()[:, 2].mean() == pytest.approx(expected, rel=0.2)
    with pytest.raises(ParameterError):
        soft_contact(1e3, 10.0, 1e-7, 1.0)  # an impedance MuJoCo cannot take
    be.close()


def test_reset_restores_the_settled_world_bit_for_bit(polaris_spec):
    be = MujocoBackend()
    runs = []
    for _ in range(2):
        be.reset(polaris_spec, load_surface("carpet"), 7)
        be.apply_push(Push(90.0, 20.0, 0.1, 0.05))
        for _ in range(20):
            be.write(JointTargets(polaris_spec.home_q))
            be.step()
        o = be.read()
        runs.append(np.concatenate([o.q, o.dq, o.imu.acc, o.truth.com]))
    np.testing.assert_array_equal(runs[0], runs[1])
    be.close()


def test_misuse_and_a_missing_package_are_clear_errors(polaris_spec, monkeypatch):
    be = MujocoBackend()
    with pytest.raises(DeviceError):
        be.read()
    be.reset(polaris_spec, load_surface("concrete"), 0)
    with pytest.raises(ParameterError):
        be.write(JointTargets(np.zeros(3)))
    with pytest.raises(ParameterError):
        be.apply_push(Push(0.0, 10.0, duration=0.0))
    with pytest.raises(ParameterError):
        MujocoBackend(physics_hz=0)
    with pytest.raises(ParameterError, match="pybullet"):
        MujocoBackend(gui=True)
    be.close()
    monkeypatch.setitem(sys.modules, "mujoco", None)  # as if not installed
    with pytest.raises(MujocoMissing, match=r"pip install 'polaris-cli\[mujoco\]'") as exc:
        MujocoBackend()
    assert exc.value.exit_code == 2 and "\n" not in str(exc.value)


def test_link_armature_moves_the_rotor_inertia_from_the_joints_onto_the_bodies(polaris_spec):
    """armature="link" (pybullet's approximation, for engine comparisons): no joint
    armature, and each servo's reflected inertia on its child body instead."""
    from polaris_cli.servos import ARMATURE

    concrete = load_surface("concrete")
    exact, link = MujocoBackend(settle=0.0), MujocoBackend(settle=0.0, armature="link")
    exact.reset(polaris_spec, concrete, 0)
    link.reset(polaris_spec, concrete, 0)
    try:
        j = polaris_spec.joints[0]
        jid = exact.m.joint(j.name).id
        dof, body = exact.m.jnt_dofadr[jid], exact.m.jnt_bodyid[jid]
        ia = ARMATURE[j.servo_model]
        assert exact.m.dof_armature[dof] == pytest.approx(ia)
        assert link.m.dof_armature[dof] == 0.0
        # the axial value, plus at most half of it about each other axis (a light link
        # with the axial value alone would break A + B >= C, which MuJoCo refuses)
        gained = link.m.body_inertia[body].sum() - exact.m.body_inertia[body].sum()
        assert ia < gained <= 2.0 * ia * (1.0 + 1e-6)
    finally:
        exact.close()
        link.close()
    with pytest.raises(ParameterError, match="joint, link"):
        MujocoBackend(armature="rotor")


def test_registered_as_a_backend_plugin():
    from polaris_cli.plugins import get_registry

    assert get_registry().get("backend", "mujoco") is MujocoBackend
    assert MujocoBackend.servo_sag and MujocoBackend.name == "mujoco"


def test_imu_unit_is_drawn_from_the_seed(polaris_spec):
    a, b = MujocoBackend(), MujocoBackend()
    oa = a.reset(polaris_spec, load_surface("concrete"), 3)
    ob = b.reset(polaris_spec, load_surface("concrete"), 3)
    np.testing.assert_array_equal(oa.imu.acc, ob.imu.acc)
    assert not np.array_equal(a.imu_bias[0], np.zeros(3))
    oc = a.reset(polaris_spec, load_surface("concrete"), 4)
    assert not np.array_equal(oa.imu.acc, oc.imu.acc)
    a.close()
    b.close()


# open loop: nothing to detect, so no MuJoCo IMU calibration is needed (none is shipped)
@pytest.mark.filterwarnings("ignore:no IMU calibration")
@pytest.mark.filterwarnings("ignore:IMU calibration .* was made on the pybullet backend")
@pytest.mark.parametrize(("side", "dist"), [("front", 0.3), ("right", 0.4)])
def test_pendulum_body_delivers_about_its_momentum(side: str, dist: float) -> None:
    """The 2 kg ball on its 1.4 m rope (a rigid rod on a ball joint) hits when the force
    model's push would start and hands over about its m·v (measured 1.29 and 2.14 N·s
    for 1.60 and 2.14 N·s balls; pybullet 1.42 and 1.93)."""
    from polaris_cli.experiment import TrialSpec
    from polaris_cli.push import pendulum_impulse
    from polaris_cli.trial import run_trial

    r = run_trial(TrialSpec(strategy="open_loop", backend="mujoco", direction=side,
                            distance_m=dist, seed=0, options=(("push_model", "pendulum"),)),
                  window=0.5)
    assert r.delivered_impulse_ns is not None
    assert 0.5 * pendulum_impulse(dist) < r.delivered_impulse_ns < 1.5 * pendulum_impulse(dist)
    assert any("pendulum body delivered" in e for _, e in r.timeline)


def test_a_reset_after_the_pendulum_rebuilds_the_world(polaris_spec):
    be = MujocoBackend(imu_model="ideal")
    be.reset(polaris_spec, load_surface("concrete"), 0)
    nbody = be.m.nbody
    be.apply_pendulum(Push(90.0, 0.0, 0.1, 0.45), 0.3)
    for _ in range(60):
        be.write(JointTargets(polaris_spec.home_q))
        be.step()
    assert be.m.nbody == nbody + 1 and be.pendulum_impulse is not None
    be.reset(polaris_spec, load_surface("concrete"), 0)
    assert be.m.nbody == nbody and be.pendulum_impulse is None
    be.close()
