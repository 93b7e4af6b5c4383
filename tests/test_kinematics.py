"""Leg IK against Pinocchio FK, analytic vs numerical IK, CoM against pybullet."""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from polaris_cli.errors import KinematicsError
from polaris_cli.kinematics import Kinematics, leg_ik, leg_ik_batch, sole_ik
from polaris_cli.polygon import convex_hull
from polaris_cli.robot import RobotSpec, load_robot, load_robot_folder

SIDES = (("left", 1.0), ("right", -1.0))
N_TARGETS = 1000  # per leg
POS_TOL, ROT_TOL = 1e-4, 1e-2  # 0.1 mm, 0.01 rad


def walking_targets(spec: RobotSpec, sign: float, n: int, seed: int) -> tuple[np.ndarray, ...]:
    """Ankle targets spanning robot.toml's walking workspace (Table 3.4 ranges)."""
    rng = np.random.default_rng(seed)
    r = spec.ranges
    x = rng.uniform(*r["step_x"], n)
    y = sign * rng.uniform(*r["y_offset"], n)
    z = -rng.uniform(*r["z_offset"], n)
    yaw = rng.uniform(-math.radians(20), math.radians(20), n)
    return np.stack([x, y, z], axis=1), yaw


def q_with_leg(spec: RobotSpec, side: str, leg: np.ndarray) -> np.ndarray:
    q = np.zeros(spec.dof)
    q[spec.leg_indices(side)] = leg
    return q


def pose_error(pose: pin.SE3, pos: np.ndarray, yaw: float) -> tuple[float, float]:
    """Position and rotation error of ``pose`` against a flat foot at ``pos``, ``yaw``."""
    rot = pin.rpy.rpyToMatrix(0.0, 0.0, yaw)
    return (float(np.linalg.norm(pose.translation - pos)),
            float(np.linalg.norm(pin.log3(pose.rotation.T @ rot))))


# ------------------------------------------------------------------ analytic IK vs FK


@pytest.mark.parametrize(("side", "sign"), SIDES)
def test_fk_of_ik_lands_on_1000_walking_targets(polaris_kin: Kinematics, side: str,
                                                sign: float) -> None:
    spec = polaris_kin.spec
    dims = spec.ik
    ankles, yaws = walking_targets(spec, sign, N_TARGETS, seed=1 if side == "left" else 2)
    idx = spec.leg_indices(side)
    limits = (spec.lower[idx], spec.upper[idx])
    legs = leg_ik_batch(dims, side, ankles, yaws, limits)
    sole_offset = np.array([0.0, 0.0, dims.ankle_height])
    worst_p = worst_r = 0.0
    for a, yaw, leg in zip(ankles, yaws, legs, strict=True):
        pose = polaris_kin.sole_poses(q_with_leg(spec, side, leg))[side]
        ep, er = pose_error(pose, a - sole_offset, yaw)
        worst_p, worst_r = max(worst_p, ep), max(worst_r, er)
    print(f"{side}: FK(IK) max error {worst_p * 1e3:.2e} mm, {worst_r:.2e} rad")
    assert worst_p < POS_TOL
    assert worst_r < ROT_TOL
    # the other leg's joints are untouched: its sole stays at the zero pose
    other = "right" if side == "left" else "left"
    zero = polaris_kin.sole_poses(np.zeros(spec.dof))[other]
    assert np.allclose(polaris_kin.sole_poses(q_with_leg(spec, side, legs[0]))[other].translation,
                       zero.translation)


def test_scalar_batch_and_kinematics_ik_agree(polaris_kin: Kinematics) -> None:
    spec = polaris_kin.spec
    ankles, yaws = walking_targets(spec, 1.0, 50, seed=3)
    batch = leg_ik_batch(spec.ik, "left", ankles, yaws)
    for a, yaw, b in zip(ankles, yaws, batch, strict=True):
        assert np.allclose(leg_ik(spec.ik, "left", a, yaw), b, atol=1e-12)
        assert np.allclose(polaris_kin.leg_ik("left", a, yaw), b, atol=1e-12)


def test_straight_stance_matches_robot_toml_home(polaris_spec: RobotSpec) -> None:
    """The [home_deg] pose is the [walk] stance (ankle 0.40 m down, y offset 0.055)."""
    spec = polaris_spec
    for side, sign in SIDES:
        leg = leg_ik(spec.ik, side, (0.0, sign * spec.walk.y_offset, -spec.walk.z_offset))
        assert np.allclose(leg, spec.home_q[spec.leg_indices(side)], atol=math.radians(0.01))


def test_sign_conventions(polaris_spec: RobotSpec) -> None:
    """Foot ahead needs negative hip pitch; foot outward needs hip roll away from the body."""
    d = polaris_spec.ik
    ahead = leg_ik(d, "left", (0.05, d.thdy, -0.40))
    behind = leg_ik(d, "left", (-0.05, d.thdy, -0.40))
    assert ahead[2] < behind[2]
    assert ahead[3] > 0 and behind[3] > 0
    assert leg_ik(d, "left", (0.0, d.thdy + 0.03, -0.40))[1] > 0
    assert leg_ik(d, "right", (0.0, -d.thdy - 0.03, -0.40))[1] < 0
    assert leg_ik(d, "left", (0, d.thdy, -0.40), yaw=0.2)[0] == pytest.approx(0.2)
    straight = leg_ik(d, "left", (0.0, d.thdy, -(d.thdz + d.hthfz + d.thigh + d.shank)))
    assert np.allclose(straight, 0.0, atol=1e-6)


def test_sole_ik_is_leg_ik_one_ankle_height_up(polaris_spec: RobotSpec) -> None:
    d = polaris_spec.ik
    a = sole_ik(d, "right", (0.02, -0.06, -0.43), 0.1)
    b = leg_ik(d, "right", (0.02, -0.06, -0.43 + d.ankle_height), 0.1)
    assert np.array_equal(a, b)


# ------------------------------------------------------------------ unreachable targets


@pytest.mark.parametrize("target", [
    (0.0, 0.055, -0.60),   # below the fully stretched leg
    (0.40, 0.055, -0.20),  # far ahead
    (0.0, 0.50, -0.30),    # far to the side
])
def test_beyond_reach_raises_not_nan(polaris_kin: Kinematics, target: tuple) -> None:
    d = polaris_kin.spec.ik
    with pytest.raises(KinematicsError, match="reach"):
        leg_ik(d, "left", target)
    with pytest.raises(KinematicsError, match="reach"):
        leg_ik_batch(d, "left", np.array([[0.0, 0.055, -0.40], target]))
    with pytest.raises(KinematicsError):
        polaris_kin.leg_ik("left", target)


def test_outside_joint_limits_raises(polaris_kin: Kinematics) -> None:
    d = polaris_kin.spec.ik
    # reachable in space, but hip yaw 60 deg > 45 deg limit
    assert np.isfinite(leg_ik(d, "left", (0.0, 0.055, -0.40), math.radians(60))).all()
    with pytest.raises(KinematicsError, match="hip_yaw"):
        polaris_kin.leg_ik("left", (0.0, 0.055, -0.40), math.radians(60))
    # foot far inward crosses under the body: hip roll beyond the -25 deg limit
    with pytest.raises(KinematicsError, match="hip_roll"):
        polaris_kin.leg_ik("left", (0.0, -0.15, -0.35))
    # the message is one line
    try:
        polaris_kin.leg_ik("left", (0.0, -0.15, -0.35))
    except KinematicsError as exc:
        assert "\n" not in str(exc)


def test_bad_inputs_raise(polaris_spec: RobotSpec) -> None:
    d = polaris_spec.ik
    with pytest.raises(KinematicsError, match="not finite"):
        leg_ik(d, "left", (float("nan"), 0.05, -0.4))
    with pytest.raises(KinematicsError, match="side"):
        leg_ik(d, "middle", (0.0, 0.05, -0.4))


# ------------------------------------------------------------------ numerical IK


@pytest.mark.parametrize(("side", "sign"), SIDES)
def test_numerical_ik_agrees_with_analytic(polaris_kin: Kinematics, side: str,
                                           sign: float) -> None:
    spec = polaris_kin.spec
    ankles, yaws = walking_targets(spec, sign, 40, seed=4)
    worst = 0.0
    for a, yaw in zip(ankles, yaws, strict=True):
        analytic = polaris_kin.leg_ik(side, a, yaw)
        sole = polaris_kin.sole_poses(q_with_leg(spec, side, analytic))[side]
        numeric = polaris_kin.numerical_ik(side, sole)
        worst = max(worst, float(np.abs(numeric - analytic).max()))
    print(f"{side}: analytic vs numerical max joint difference {worst:.2e} rad")
    assert worst < 1e-4


def test_numerical_ik_raises_when_unreachable(polaris_kin: Kinematics) -> None:
    target = pin.SE3(np.eye(3), np.array([0.0, 0.055, -0.70]))
    with pytest.raises(KinematicsError, match="not reached"):
        polaris_kin.numerical_ik("left", target, max_iter=60)


def test_numerical_robot_uses_dls(robot_copy: Path) -> None:
    """A robot.toml without [ik] gets numerical IK with the same answers."""
    toml = robot_copy / "robot.toml"
    text = toml.read_text().replace('ik = "analytic"', 'ik = "numerical"')
    toml.write_text(text)
    spec = load_robot_folder(robot_copy)
    assert spec.ik_kind == "numerical"
    kin = Kinematics(spec)
    dims = tomllib.loads(text)["ik"]
    for side, sign in SIDES:
        ankles, yaws = walking_targets(spec, sign, 5, seed=5)
        for a, yaw in zip(ankles, yaws, strict=True):
            leg = kin.leg_ik(side, a, yaw)
            pose = kin.sole_poses(q_with_leg(spec, side, leg))[side]
            ep, er = pose_error(pose, a - [0, 0, dims["ankle_height_m"]], yaw)
            assert ep < POS_TOL and er < ROT_TOL
    # the walking engine's per-tick path gives the analytic answer too, warm-started
    analytic = Kinematics(load_robot("polaris"))
    for x in np.linspace(-0.05, 0.05, 6):
        la, ra = (x, 0.06, -0.39), (-x, -0.05, -0.40)
        q_num = kin.legs_ik_into(spec.home_q.copy(), la, ra)
        q_ana = analytic.legs_ik_into(spec.home_q.copy(), la, ra)
        assert np.abs(q_num - q_ana).max() < 1e-5
    assert 0 < kin.ik_iterations() < 6  # warm starts: a few iterations per solve


# ------------------------------------------------------------------ FK, CoM, mass


def test_total_mass_and_height(polaris_kin: Kinematics) -> None:
    assert polaris_kin.total_mass() == pytest.approx(6.90, abs=0.005)
    assert polaris_kin.standing_height() == pytest.approx(0.95, abs=0.005)


def test_home_com_height_is_the_one_the_models_use(polaris_spec: RobotSpec,
                                                  polaris_kin: Kinematics) -> None:
    """The bounds and the fake backend share one z0 (they each computed it once; this
    pins their copies to Kinematics.home_com_height)."""
    from polaris_cli.backends.fake import _model_for
    from polaris_cli.bounds import robot_bounds

    z0 = polaris_kin.home_com_height()
    assert 0.3 < z0 < 0.5  # Polaris: about 0.42 m
    assert robot_bounds(polaris_spec).z0 == z0
    assert _model_for(polaris_spec).z0 == pytest.approx(z0, abs=1e-12)


def test_com_matches_pybullet(polaris_kin: Kinematics) -> None:
    """Pinocchio's whole-body CoM = mass-weighted link CoMs as pybullet loads the URDF."""
    import pybullet as pb

    spec = polaris_kin.spec
    cid = pb.connect(pb.DIRECT)
    try:
        free = pb.loadURDF(str(spec.urdf_path), physicsClientId=cid)
        base_mass = pb.getDynamicsInfo(free, -1, physicsClientId=cid)[0]  # fixed base reads 0
        pb.removeBody(free, physicsClientId=cid)
        body = pb.loadURDF(str(spec.urdf_path), useFixedBase=True, physicsClientId=cid)
        n = pb.getNumJoints(body, physicsClientId=cid)
        by_name = {pb.getJointInfo(body, i, physicsClientId=cid)[1].decode(): i for i in range(n)}
        masses = [base_mass] + [pb.getDynamicsInfo(body, i, physicsClientId=cid)[0]
                                for i in range(n)]
        assert sum(masses) == pytest.approx(polaris_kin.total_mass(), abs=1e-9)
        rng = np.random.default_rng(7)
        worst = 0.0
        for _ in range(10):
            q = rng.uniform(spec.lower, spec.upper)
            for name, v in zip(spec.joint_names, q, strict=True):
                pb.resetJointState(body, by_name[name], float(v), physicsClientId=cid)
            pos = [pb.getBasePositionAndOrientation(body, physicsClientId=cid)[0]]
            pos += [pb.getLinkState(body, i, computeForwardKinematics=True,
                                    physicsClientId=cid)[0] for i in range(n)]
            com_pb = np.average(np.array(pos), axis=0, weights=masses)
            worst = max(worst, float(np.linalg.norm(com_pb - polaris_kin.com(q))))
    finally:
        pb.disconnect(cid)
    print(f"CoM Pinocchio vs pybullet: max difference {worst * 1e3:.2e} mm")
    assert worst < 1e-3


def test_com_with_base_pose_is_transformed(polaris_kin: Kinematics) -> None:
    q = polaris_kin.spec.home_q
    base = pin.SE3(pin.rpy.rpyToMatrix(0.1, -0.2, 0.3), np.array([0.5, -0.2, 0.45]))
    assert np.allclose(polaris_kin.com(q, base), base.act(polaris_kin.com(q)), atol=1e-12)
    xyzquat = pin.SE3ToXYZQUAT(base)
    assert np.allclose(polaris_kin.com(q, xyzquat), base.act(polaris_kin.com(q)), atol=1e-12)
    fk = polaris_kin.fk(q, base)
    assert np.allclose(fk["torso"].homogeneous, base.homogeneous)
    assert np.allclose(fk["left_sole"].translation, fk["l_sole"].translation)


def test_com_reflects_battery_on_the_back(polaris_kin: Kinematics) -> None:
    """Batteries on the back put the zero-pose CoM behind the centre line, on it in y."""
    c = polaris_kin.com(np.zeros(polaris_kin.spec.dof))
    assert c[0] < 0
    assert abs(c[1]) < 1e-9


def test_fast_path_equals_checked_path(polaris_kin: Kinematics) -> None:
    spec = polaris_kin.spec
    q = spec.home_q.copy()
    polaris_kin.legs_ik_into(q, (0.02, 0.06, -0.39), (-0.01, -0.05, -0.41), 0.1, -0.05)
    assert np.allclose(q[spec.leg_indices("left")],
                       polaris_kin.leg_ik("left", (0.02, 0.06, -0.39), 0.1))
    com = polaris_kin.fk_com_fast(q).copy()
    left, right = (p.copy() for p in polaris_kin.sole_positions_fast())
    assert np.allclose(com, polaris_kin.com(q))
    soles = polaris_kin.sole_poses(q)
    assert np.allclose(left, soles["left"].translation)
    assert np.allclose(right, soles["right"].translation)
    assert np.allclose(polaris_kin.com_fast(q), com)
    assert np.allclose(polaris_kin.from_pin(polaris_kin.to_pin(q)), q)


def test_frame_pose_and_errors(polaris_kin: Kinematics) -> None:
    q = np.zeros(polaris_kin.spec.dof)
    imu = polaris_kin.frame_pose(q, "imu")
    assert np.allclose(imu.translation, [0.0, 0.0, 0.06])
    d = polaris_kin.spec.ik
    sole = polaris_kin.frame_pose(q, "r_sole").translation
    legs = d.thdz + d.hthfz + d.thigh + d.shank + d.ankle_height
    assert np.allclose(sole, [0.0, -d.thdy, -legs])
    with pytest.raises(KinematicsError, match="frame"):
        polaris_kin.frame_pose(q, "no_such_frame")
    with pytest.raises(KinematicsError, match="shape"):
        polaris_kin.com(np.zeros(3))


# ------------------------------------------------------------------ support polygon


def test_support_polygon(polaris_kin: Kinematics) -> None:
    spec = polaris_kin.spec
    f = spec.foot
    q = spec.home_q
    left = polaris_kin.support_polygon(q, (True, False))
    assert len(left) == 4
    assert polygon_area(left) == pytest.approx((f.toe + f.heel) * f.width)
    y = spec.walk.y_offset
    assert left[:, 1].min() == pytest.approx(y - f.width / 2)
    assert left[:, 0].max() == pytest.approx(f.toe)
    both = polaris_kin.support_polygon(q)
    assert polygon_area(both) == pytest.approx((f.toe + f.heel) * (2 * y + f.width))
    assert polaris_kin.support_polygon(q, (False, False)).shape == (0, 2)
    # one foot forward: the hull is a hexagon larger than the two soles
    q2 = q.copy()
    polaris_kin.legs_ik_into(q2, (0.05, y, -0.40), (-0.05, -y, -0.40))
    hull = polaris_kin.support_polygon(q2)
    assert len(hull) == 6
    assert polygon_area(hull) > 2 * (f.toe + f.heel) * f.width


def polygon_area(p: np.ndarray) -> float:
    x, y = p[:, 0], p[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))


def test_convex_hull_drops_interior_and_collinear_points() -> None:
    pts = np.array([[0, 0], [1, 0], [1, 1], [0, 1], [0.5, 0.5], [0.5, 0.0]])
    hull = convex_hull(pts)
    assert len(hull) == 4
    assert polygon_area(hull) == pytest.approx(1.0)  # counter-clockwise: positive


def test_summary_keys(polaris_kin: Kinematics) -> None:
    s = polaris_kin.summary()
    assert set(s) == {"mass_kg", "standing_height_m", "com_home_m", "com_zero_m",
                      "support_polygon_home_m"}
    assert len(s["com_home_m"]) == 3
    assert all(len(p) == 2 for p in s["support_polygon_home_m"])
