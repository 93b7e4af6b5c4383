"""The fake backend: a reduced-order (LIPM) robot that stands, gets pushed, steps, falls.

Impulses are measured against the 0-step capturability bound ``m ω d`` of lipm.py
(``max_recoverable_impulse(0, …)``) with the robot's own numbers: mass and home CoM
height from the backend, ``d`` the distance from the home CoM to the edge of the
support polygon in the push direction.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

import numpy as np
import pytest

from polaris_cli.backends.base import Pushable
from polaris_cli.backends.fake import FakeBackend, _edges, _hull, _outside
from polaris_cli.errors import DeviceError, ParameterError
from polaris_cli.kinematics import Kinematics
from polaris_cli.lipm import (
    Lipm3D,
    convex_hull,
    foot_rectangle,
    max_recoverable_impulse,
    signed_distance,
)
from polaris_cli.robot import RobotSpec
from polaris_cli.types import G, JointTargets, Observation, Push, Surface, push_unit_vector

SURFACE = Surface("flat")
PUSH_T = 0.5  # s, when the pushes in these tests start


def make(spec: RobotSpec, seed: int = 1, **kw: object) -> FakeBackend:
    b = FakeBackend(**kw)  # type: ignore[arg-type]
    b.reset(spec, SURFACE, seed)
    return b


def run(b: FakeBackend, seconds: float,
        control: Callable[[Observation], np.ndarray | None] | None = None,
        each: Callable[[Observation], None] | None = None) -> list[Observation]:
    """Tick for ``seconds``: read, optionally write ``control(obs)``, step."""
    out = []
    for _ in range(round(seconds / b.dt)):
        obs = b.read()
        if control is not None:
            q = control(obs)
            if q is not None:
                b.write(JointTargets(q))
        b.step()
        obs = b.read()
        out.append(obs)
        if each is not None:
            each(obs)
    return out


def edge_distance(b: FakeBackend, angle_deg: float) -> float:
    """Distance from the current CoM to the support polygon's edge along the push."""
    u = push_unit_vector(angle_deg)[:2]
    com = b.read().truth.com[:2]
    poly = b.support_polygon()
    lo, hi = 0.0, 1.0
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if signed_distance(com + mid * u, poly) <= 0 else (lo, mid)
    return lo


def bound(b: FakeBackend, angle_deg: float) -> float:
    """0-step capturability bound (N·s) for an impulse in that direction, from rest."""
    return max_recoverable_impulse(0, b.mass, b.z0, edge_distance(b, angle_deg), 0.0, 0.3)


def tilt_of(quat: np.ndarray) -> float:
    x, y = float(quat[0]), float(quat[1])
    return math.acos(max(-1.0, min(1.0, 1.0 - 2.0 * (x * x + y * y))))


def z_axis(quat: np.ndarray) -> np.ndarray:
    """The torso z axis in the world, from a quaternion xyzw."""
    x, y, z, w = (float(v) for v in quat)
    return np.array([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)])


# --------------------------------------------------------------------------- basics


def test_label_protocol_and_model_numbers(polaris_spec: RobotSpec,
                                          polaris_kin: Kinematics) -> None:
    assert FakeBackend.model_label == "reduced-order LIPM (fake backend)"
    assert "LIPM" in FakeBackend.description
    b = make(polaris_spec)
    assert isinstance(b, Pushable)
    assert b.dt == pytest.approx(1.0 / polaris_spec.control_hz)
    assert b.mass == pytest.approx(polaris_kin.total_mass())
    home = polaris_spec.home_q
    soles = polaris_kin.sole_poses(home)
    lowest = min(float(s.translation[2]) for s in soles.values())
    assert b.z0 == pytest.approx(float(polaris_kin.com(home)[2]) - lowest)
    assert b.w == pytest.approx(math.sqrt(G / b.z0))
    # at home both soles are down: the polygon is the kinematics' support polygon
    poly = b.support_polygon()
    expect = polaris_kin.support_polygon(home)
    assert sorted(map(tuple, poly.round(12))) == sorted(map(tuple, expect.round(12)))


def test_errors(polaris_spec: RobotSpec) -> None:
    b = FakeBackend()
    with pytest.raises(DeviceError, match="before reset"):
        b.read()
    with pytest.raises(DeviceError, match="before reset"):
        b.apply_push(Push(0.0, 10.0))
    b.reset(polaris_spec, SURFACE, 0)
    with pytest.raises(ParameterError, match="shape"):
        b.write(JointTargets(np.zeros(3)))
    with pytest.raises(ParameterError, match="duration"):
        b.apply_push(Push(0.0, 10.0, duration=0.0))
    with pytest.raises(ParameterError, match="whole multiple"):
        FakeBackend(imu_rate=150.0).reset(polaris_spec, SURFACE, 0)
    with pytest.raises(ParameterError, match="ankle_gain"):
        FakeBackend(ankle_gain=-1.0)


def test_targets_are_clamped_and_speed_limited(polaris_spec: RobotSpec) -> None:
    b = make(polaris_spec)
    q = polaris_spec.home_q.copy()
    q[:] = polaris_spec.upper + 1.0
    b.write(JointTargets(q))
    assert np.all(b.goal <= polaris_spec.upper)
    vmax = np.array([polaris_spec.servo_models[j.servo_model].no_load_speed
                     for j in polaris_spec.joints])
    before = b.read().q
    b.step()
    after = b.read()
    assert np.all(np.abs(after.q - before) <= vmax * b.dt + 1e-12)
    assert np.allclose(after.dq, (after.q - before) / b.dt)


# --------------------------------------------------------------------------- standing


def test_standing_still_for_10_s_reads_gravity(polaris_spec: RobotSpec) -> None:
    b = make(polaris_spec, seed=3)
    start = b.read().truth
    obs = run(b, 10.0)
    assert not b.fallen
    n = b.noise
    assert n is not None and n.sample_rate == pytest.approx(100.0)  # one sample per tick
    tol_acc = np.array(n.acc_bias_range) + 6 * np.array(n.acc_noise)
    tol_gyro = np.array(n.gyro_bias_range) + 6 * np.array(n.gyro_noise)
    acc = np.array([o.imu.acc for o in obs])
    gyro = np.array([o.imu.gyro for o in obs])
    assert np.all(np.abs(acc - [0.0, 0.0, G]) <= tol_acc)
    assert np.all(np.abs(gyro) <= tol_gyro)
    # the noise is there (not an ideal sensor) and averages to the unit's bias
    assert acc[:, 0].std() > 0.5 * n.acc_noise[0]
    assert np.allclose(acc.mean(axis=0) - [0.0, 0.0, G], n.acc_bias, atol=4 * n.acc_noise[0])
    for o in obs:
        tr = o.truth
        assert tr.foot_contacts == (True, True) and not tr.other_contact
        assert tilt_of(tr.base_quat) == 0.0
        assert np.array_equal(tr.com, start.com)
        assert np.array_equal(tr.base_pos, start.base_pos)


def test_ideal_imu_reads_exact_gravity(polaris_spec: RobotSpec) -> None:
    b = make(polaris_spec, imu_model="ideal")
    obs = run(b, 0.5)
    assert all(np.array_equal(o.imu.acc, [0.0, 0.0, G]) for o in obs)
    assert all(np.array_equal(o.imu.gyro, [0.0, 0.0, 0.0]) for o in obs)


# --------------------------------------------------------------------------- pushes


def test_tiny_push_is_survived_without_stepping(polaris_spec: RobotSpec) -> None:
    b = make(polaris_spec)
    j0 = bound(b, 0.0)
    j = 0.25 * j0
    com0 = b.read().truth.com.copy()
    b.apply_push(Push(0.0, j / 0.1, 0.1, PUSH_T))
    obs = run(b, 4.0)
    assert not b.fallen
    assert all(o.truth.foot_contacts == (True, True) for o in obs)
    assert b.touchdowns == 0
    peak = max(o.truth.com[0] for o in obs) - com0[0]
    assert peak > 0.005  # it was pushed forward ...
    assert np.allclose(obs[-1].truth.com, com0, atol=1e-4)  # ... and came back
    assert b.capture_margin < 0


@pytest.mark.parametrize("angle", [0.0, 90.0, 180.0, 270.0])
def test_push_below_the_bound_survives_far_above_falls_that_way(polaris_spec: RobotSpec,
                                                                angle: float) -> None:
    probe = make(polaris_spec)
    j0 = bound(probe, angle)
    u = push_unit_vector(angle)[:2]

    below = make(polaris_spec)
    below.apply_push(Push(angle, 0.9 * j0 / 0.1, 0.1, PUSH_T))
    run(below, 3.0)
    assert not below.fallen

    b = make(polaris_spec)
    com0 = b.read().truth.com[:2].copy()
    b.apply_push(Push(angle, 2.0 * j0 / 0.1, 0.1, PUSH_T))
    seen: dict[str, object] = {}

    def watch(o: Observation) -> None:
        if b.fallen and "xi" not in seen:
            seen["xi"], seen["t"] = b.capture_point, o.t

    obs = run(b, 3.0, each=watch)
    assert b.fallen and b.fall_t is not None and PUSH_T < b.fall_t < PUSH_T + 1.0
    assert float(b.fall_direction @ u) > 0.99
    # when it fell the capture point was outside the polygon, on the pushed side
    xi = np.asarray(seen["xi"])
    assert float((xi - com0) @ u) > edge_distance(probe, angle) + 0.02
    last = obs[-1].truth
    assert last.other_contact
    assert tilt_of(last.base_quat) > polaris_spec.fall_tilt
    assert float(z_axis(last.base_quat)[:2] @ u) > 0.7  # the torso leans the pushed way
    assert float((last.com[:2] - com0) @ u) > 0.1


def step_controller(b: FakeBackend, kin: Kinematics, start: float, lift: float = 0.04,
                    reach: float = 0.2, speed: float = 1.5) -> Callable[[Observation],
                                                                        np.ndarray]:
    """An oracle step-out with the right foot: lift it, swing it toward the capture point
    (sim truth), set it down; the left leg pushes the hips forward as it does.

    The fake backend lands a foot where the legs put it relative to the stance foot, so
    the aim is ξ relative to the left foot, split between the two legs (each sole at
    most ``reach`` from its home x in the torso frame).  The targets move at most
    ``speed`` m/s so that the speed-limited servos keep the soles on their paths.
    """
    spec = b.robot
    assert spec is not None
    idx = {s: spec.leg_indices(s) for s in ("left", "right")}
    home = kin.sole_poses(spec.home_q)
    left0, right0 = home["left"].translation.copy(), home["right"].translation.copy()
    cur = {"left": left0.copy(), "right": right0.copy()}
    mode = ["wait"]

    def move(side: str, aim: np.ndarray) -> None:
        d = aim - cur[side]
        n = float(np.linalg.norm(d))
        cur[side] = aim.copy() if n <= speed * b.dt else cur[side] + d * (speed * b.dt / n)

    def control(obs: Observation) -> np.ndarray:
        q = obs.q.copy()
        if obs.t < start:
            return q
        if mode[0] == "wait":
            mode[0] = "lift"
        aim_r, aim_l = cur["right"].copy(), cur["left"].copy()
        if mode[0] == "lift":
            aim_r[2] = right0[2] + lift
            if cur["right"][2] >= aim_r[2] - 1e-9:
                mode[0] = "swing"
        if mode[0] == "swing":
            left_w = b.sole_positions()[0]
            split = min(0.5 * float(b.capture_point[0] - left_w[0]), reach)
            aim_r[0], aim_l[0] = right0[0] + split, left0[0] - split
            if (abs(cur["right"][0] - aim_r[0]) < 0.005
                    and abs(cur["left"][0] - aim_l[0]) < 0.005):
                mode[0] = "down"
        if mode[0] == "down":
            aim_r[2] = right0[2]
        move("right", aim_r)
        move("left", aim_l)
        for side in ("left", "right"):
            q[idx[side]] = kin.sole_ik(side, cur[side])
        return q

    return control


def test_strong_push_with_a_step_under_the_capture_point_survives(
        polaris_spec: RobotSpec, polaris_kin: Kinematics) -> None:
    probe = make(polaris_spec)
    j = 2.0 * bound(probe, 0.0)  # twice the 0-step bound: the ankle alone cannot

    no_step = make(polaris_spec)
    no_step.apply_push(Push(0.0, j / 0.1, 0.1, PUSH_T))
    run(no_step, 3.0)
    assert no_step.fallen

    b = make(polaris_spec)
    front0 = float(b.support_polygon()[:, 0].max())
    b.apply_push(Push(0.0, j / 0.1, 0.1, PUSH_T))
    obs = run(b, 3.0, control=step_controller(b, polaris_kin, start=PUSH_T + 0.05))
    assert not b.fallen, b.fall_reason
    assert b.touchdowns >= 1
    assert any(o.truth.foot_contacts == (True, False) for o in obs)  # the foot was up
    assert obs[-1].truth.foot_contacts == (True, True)
    # the support moved forward under the capture point, which ends inside it
    assert float(b.support_polygon()[:, 0].max()) > front0 + 0.15
    assert b.capture_margin < -0.01
    assert np.linalg.norm(obs[-1].truth.com_vel) < 0.01
    # the landed foot stays where it landed
    soles = b.sole_positions()
    run(b, 0.5)
    assert np.allclose(b.sole_positions()[:, :2], soles[:, :2])


def test_capture_point_timer_rule(polaris_spec: RobotSpec) -> None:
    """With the CoM rule out of the way, a fall is ξ outside by > margin for fall_time."""
    b = make(polaris_spec, fall_distance=10.0, fall_time=0.3)
    j = 2.0 * bound(b, 0.0)
    b.apply_push(Push(0.0, j / 0.1, 0.1, PUSH_T))
    first_out: list[float] = []

    def watch(o: Observation) -> None:
        if not first_out and b.capture_margin > b.fall_margin:
            first_out.append(o.t)

    run(b, 2.0, each=watch)
    assert b.fallen and b.fall_reason.startswith("capture point")
    assert b.fall_t == pytest.approx(first_out[0] + 0.3 - b.dt, abs=1e-9)


def test_fallen_robot_ends_lying_face_down(polaris_spec: RobotSpec) -> None:
    b = make(polaris_spec, seed=5)
    b.apply_push(Push(0.0, 3.0 * bound(b, 0.0) / 0.1, 0.1, PUSH_T))
    obs = run(b, 4.0)
    assert b.fallen
    last = obs[-1]
    assert tilt_of(last.truth.base_quat) == pytest.approx(math.pi / 2)
    assert np.allclose(last.truth.base_ang_vel, 0.0)
    # the torso's +x axis points down: the accelerometer reads gravity on -x
    n = b.noise
    assert n is not None
    tol = n.acc_bias_range[0] + 6 * n.acc_noise[0]
    assert np.allclose(last.imu.acc, [-G, 0.0, 0.0], atol=tol)
    # while tipping the gyro saw the forward pitch (+y)
    assert max(o.imu.gyro[1] for o in obs) > 1.0


# --------------------------------------------------------------------------- IMU


@pytest.mark.parametrize(("angle", "axis"), [(0.0, 0), (90.0, 1), (180.0, 0), (270.0, 1)])
def test_imu_sees_the_push_direction(polaris_spec: RobotSpec, angle: float, axis: int) -> None:
    b = make(polaris_spec, imu_model="ideal")  # no unit bias on top of F/m
    force = 20.0
    b.apply_push(Push(angle, force, 0.1, PUSH_T))
    obs = run(b, PUSH_T + 0.1)
    sign = float(push_unit_vector(angle)[axis])
    during = [o.imu.acc[axis] * sign for o in obs if PUSH_T < o.t <= PUSH_T + 0.1 + 1e-9]
    assert len(during) == 10
    assert min(during) > 0.0
    assert during[0] == pytest.approx(force / b.mass, rel=0.01)  # first tick: F/m
    assert np.mean(during) > 0.3 * force / b.mass


def test_imu_rate_bursts(polaris_spec: RobotSpec) -> None:
    b = make(polaris_spec, imu_rate=1000.0)
    assert b.noise is not None and b.noise.sample_rate == 1000.0
    assert len(b.imu_burst()) == 1  # the reset's sample
    b.step()
    obs = b.read()
    burst = b.imu_burst()
    assert len(burst) == 10 and b.imu_samples() == burst
    assert burst[-1] is obs.imu
    assert np.allclose(np.diff([s.t for s in burst]), 1e-3)
    assert burst[-1].t == pytest.approx(obs.t)
    b.read()
    assert b.imu_burst() == ()  # nothing new since the last read
    b.step()
    b.step()
    b.read()
    assert len(b.imu_burst()) == 20 and len(b.imu_samples()) == 10


def test_imu_rate_does_not_change_the_dynamics_much(polaris_spec: RobotSpec) -> None:
    coarse = make(polaris_spec, imu_model="ideal")
    fine = make(polaris_spec, imu_model="ideal", imu_rate=1000.0)
    for b in (coarse, fine):
        b.apply_push(Push(0.0, 25.0, 0.1, PUSH_T))
    a, c = run(coarse, 2.0), run(fine, 2.0)
    err = max(np.abs(x.truth.com - y.truth.com).max() for x, y in zip(a, c, strict=True))
    assert err < 2e-3


# --------------------------------------------------------------------------- consistency


def test_one_tick_is_a_lipm3d_step(polaris_spec: RobotSpec) -> None:
    b = make(polaris_spec)
    force = 25.0
    b.apply_push(Push(90.0, force, 0.5, 0.0))
    run(b, 0.2)
    for _ in range(20):
        ref = b.lipm
        b.step()
        ref.set_cop(b.cop)
        ref.step(b.dt, force=force * push_unit_vector(90.0)[:2])
        got = b.lipm
        assert np.allclose(got.com, ref.com, atol=1e-12, rtol=0)
        assert np.allclose(got.com_vel, ref.com_vel, atol=1e-12, rtol=0)
        assert isinstance(got, Lipm3D)


def test_truth_is_consistent_with_kinematics(polaris_spec: RobotSpec,
                                             polaris_kin: Kinematics) -> None:
    b = make(polaris_spec)
    b.apply_push(Push(180.0, 15.0, 0.1, PUSH_T))
    prev: list[Observation] = []

    def check(o: Observation) -> None:
        tr = o.truth
        assert np.allclose(tr.com - tr.base_pos, polaris_kin.com(o.q), atol=1e-12)
        soles = polaris_kin.sole_poses(o.q)
        assert tr.base_pos[2] == pytest.approx(-min(s.translation[2] for s in soles.values()))
        if prev:
            assert np.allclose(tr.base_lin_vel, (tr.base_pos - prev[-1].truth.base_pos) / b.dt)
        prev.append(o)

    run(b, 2.0, control=march(b, polaris_kin), each=check)
    assert not b.fallen


def march(b: FakeBackend, kin: Kinematics, lift: float = 0.03) -> Callable[[Observation],
                                                                           np.ndarray]:
    """Marching in place: each foot in turn lifted ``lift`` for one step pace."""
    spec = b.robot
    assert spec is not None
    pace = spec.walk.step_pace
    home = kin.sole_poses(spec.home_q)
    left0, right0 = home["left"].translation.copy(), home["right"].translation.copy()

    def control(obs: Observation) -> np.ndarray:
        k, phase = divmod(obs.t / pace, 1.0)
        up = lift * math.sin(math.pi * phase)
        left, right = left0.copy(), right0.copy()
        (left if int(k) % 2 == 0 else right)[2] += up
        q = obs.q.copy()
        q[spec.leg_indices("left")] = kin.sole_ik("left", left)
        q[spec.leg_indices("right")] = kin.sole_ik("right", right)
        return q

    return control


def test_marching_in_place_moves_the_support_and_does_not_fall(
        polaris_spec: RobotSpec, polaris_kin: Kinematics) -> None:
    b = make(polaris_spec)
    foot = polaris_spec.foot
    one_foot = foot.length * foot.width
    contacts: list[tuple[bool, bool]] = []
    soles: list[np.ndarray] = []

    def watch(o: Observation) -> None:
        c = o.truth.foot_contacts
        poly = b.support_polygon()
        x, y = poly[:, 0], poly[:, 1]
        area = 0.5 * abs(float(x @ np.roll(y, -1) - y @ np.roll(x, -1)))
        if c in ((True, False), (False, True)):
            assert area == pytest.approx(one_foot)  # single support: one sole
        else:
            assert area >= 2 * one_foot - 1e-12
        now = b.sole_positions()
        if contacts:  # a foot on the ground in two ticks running has not moved
            for i in (0, 1):
                if c[i] and contacts[-1][i]:
                    assert np.array_equal(now[i, :2], soles[-1][i, :2])
        contacts.append(c)
        soles.append(now)

    run(b, 5.0, control=march(b, polaris_kin), each=watch)
    assert not b.fallen, b.fall_reason
    assert b.touchdowns >= 14
    assert (True, False) in contacts and (False, True) in contacts
    com = b.read().truth.com
    assert abs(com[1]) < 1e-9  # symmetric march: no lateral drift


def test_same_seed_same_observations(polaris_spec: RobotSpec, polaris_kin: Kinematics) -> None:
    def trace(seed: int) -> list[np.ndarray]:
        b = make(polaris_spec, seed=seed, imu_rate=200.0)
        b.apply_push(Push(45.0, 30.0, 0.1, 1.0))
        out = []

        def rec(o: Observation) -> None:
            tr = o.truth
            out.append(np.concatenate([[o.t], o.q, o.dq, o.imu.acc, o.imu.gyro, tr.base_pos,
                                       tr.base_quat, tr.base_lin_vel, tr.com, tr.com_vel,
                                       tr.foot_contacts, [tr.other_contact]]))
            out.extend(np.concatenate([s.acc, s.gyro]) for s in b.imu_burst())

        run(b, 2.5, control=march(b, polaris_kin), each=rec)
        return out

    a, b, c = trace(7), trace(7), trace(8)
    assert len(a) == len(b)
    assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
    assert not all(np.array_equal(x, y) for x, y in zip(a, c, strict=True))


def test_reset_starts_over(polaris_spec: RobotSpec) -> None:
    b = make(polaris_spec, seed=2)
    first = b.read()
    b.apply_push(Push(0.0, 100.0, 0.1, 0.1))
    run(b, 2.0)
    assert b.fallen
    again = b.reset(polaris_spec, SURFACE, 2)
    assert not b.fallen and b.touchdowns == 0 and b.t == 0.0
    assert np.array_equal(again.imu.acc, first.imu.acc)
    assert np.array_equal(again.truth.com, first.truth.com)
    run(b, 1.0)
    assert not b.fallen  # the old push is gone


# --------------------------------------------------------------------------- geometry


def test_fast_geometry_matches_lipm() -> None:
    rng = np.random.default_rng(0)
    for _ in range(80):
        feet = [foot_rectangle(rng.uniform(-0.2, 0.2, 2), rng.uniform(-0.5, 0.5),
                               0.11, 0.08, 0.055, 0.055) for _ in range(rng.integers(1, 3))]
        pts = np.vstack(feet)
        poly = _hull([(float(x), float(y)) for x, y in pts])
        ref = convex_hull(pts)
        assert len(poly) == len(ref)
        assert np.allclose(sorted(poly), sorted(map(tuple, ref.round(9))), atol=1e-9, rtol=0)
        edges = _edges(poly)
        for p in rng.uniform(-0.5, 0.5, (10, 2)):
            d, nx, ny = _outside(edges, float(p[0]), float(p[1]))
            sd = signed_distance(p, ref)
            assert d == pytest.approx(max(sd, 0.0), abs=1e-9)
            if sd > 0:
                assert math.hypot(p[0] - nx, p[1] - ny) == pytest.approx(sd, abs=1e-9)
                assert abs(signed_distance((nx, ny), ref)) < 1e-9
            else:
                assert (nx, ny) == (p[0], p[1])


def test_hull_keeps_corners_that_differ_by_float_noise() -> None:
    """Side-by-side soles whose back edges differ by 1e-17 m in x (FK noise)."""
    pts = (foot_rectangle((-2.498e-18, 0.055), 0.0, 0.11, 0.08, 0.055, 0.055).tolist()
           + foot_rectangle((4.413e-17, -0.055), 0.0, 0.11, 0.08, 0.055, 0.055).tolist())
    poly = np.array(_hull([(float(x), float(y)) for x, y in pts]))
    x, y = poly[:, 0], poly[:, 1]
    area = 0.5 * abs(float(x @ np.roll(y, -1) - y @ np.roll(x, -1)))
    assert area == pytest.approx(0.19 * 0.22)


# --------------------------------------------------------------------------- speed


def test_a_five_second_trial_is_fast(polaris_spec: RobotSpec) -> None:
    b = make(polaris_spec)
    targets = [JointTargets(polaris_spec.home_q + 0.01 * math.sin(i / 10)) for i in range(500)]
    t0 = time.perf_counter()
    b.reset(polaris_spec, SURFACE, 1)
    b.apply_push(Push(0.0, 16.0, 0.1, 1.0))
    for tg in targets:
        b.read()
        b.write(tg)
        b.step()
    elapsed = time.perf_counter() - t0
    assert elapsed < 0.25  # ~0.015 s on one core of the development machine
