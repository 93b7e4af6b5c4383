"""A second robot (tests/robots/kid): another team's legs, names, servos and IMU.

It differs from Polaris in joint and link names, the right leg's pitch axes (flipped,
``0 -1 0``), hip pitch axes below the hip roll axes, Dynamixel X series servos, a BNO055
and ``ik = "numerical"``.  The walking engine must serve it with no code of its own.
"""

from __future__ import annotations

import importlib.util
import re
import shutil
from pathlib import Path

import numpy as np
import pytest

from polaris_cli.errors import RobotSpecError
from polaris_cli.gait import SingleStepEngine
from polaris_cli.kinematics import Kinematics
from polaris_cli.robot import LEG_ROLES, RobotSpec, load_robot, load_robot_folder
from polaris_cli.testing import run_cli

KID = Path(__file__).resolve().parent / "kid"
POLARIS = Path(__file__).resolve().parents[2] / "robots" / "polaris"
FLIPPED = ("r_hip_pitch", "r_knee", "r_ankle_pitch")


@pytest.fixture(scope="module")
def kid() -> RobotSpec:
    return load_robot(KID)


def test_committed_urdf_equals_generator_output() -> None:
    spec = importlib.util.spec_from_file_location("build_kid", KID / "build_urdf.py")
    assert spec and spec.loader
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    assert (KID / "kid.urdf").read_text() == mod.build()


def test_axes_are_read_from_the_urdf(kid: RobotSpec) -> None:
    signs = {j.role: j.axis_sign for j in kid.joints}
    for r in ("hip_pitch", "knee", "ankle_pitch"):
        assert signs[f"left_{r}"] == 1 and signs[f"right_{r}"] == -1
    assert signs["right_hip_roll"] == 1 and signs["right_hip_yaw"] == 1
    assert kid.ik_kind == "numerical" and kid.ik is None


def test_home_pose_comes_from_the_walk_stance(kid: RobotSpec) -> None:
    """No leg joint in [home_deg]: the legs stand in the [walk] stance, soles flat."""
    kin = Kinematics(kid)
    soles = kin.sole_poses(kid.home_q)
    ankle_h = kin.geometry.ankle_height
    for side, s in (("left", 1), ("right", -1)):
        p = soles[side]
        assert np.allclose(p.translation, [0.0, s * kid.walk.y_offset,
                                           -kid.walk.z_offset - ankle_h], atol=1e-5)
        assert np.allclose(p.rotation, np.eye(3), atol=1e-5)
    knees = kid.home_q[[kid.index("left_knee"), kid.index("right_knee")]]
    assert knees[0] > 0.3 and np.isclose(knees[1], -knees[0], atol=1e-6)  # mirrored by the axis


def test_numerical_gait_ticks_put_the_feet_where_told(kid: RobotSpec) -> None:
    """The single-step engine walks the numerical leg in place: every tick's IK pose
    keeps the soles ``2 y_offset`` apart and parallel (FK of the joint targets)."""
    import pinocchio as pin

    eng = SingleStepEngine(kid, sag_compensation=None)
    kin = Kinematics(kid)
    for _ in range(200):
        eng.tick(0.01)
        soles = kin.sole_poses(eng.q_ik)
        gap = soles["left"].translation[1] - soles["right"].translation[1]
        assert abs(gap - 2 * kid.walk.y_offset) < 1e-6
        assert np.linalg.norm(pin.log3(soles["left"].rotation.T @ soles["right"].rotation)) < 1e-6
    assert eng.steps_taken >= 5 and eng.ik_clamped == 0


def _flip_right_pitch(dst: Path) -> Path:
    """robots/polaris with its right leg's pitch axes turned round in the URDF (limits
    negated): the same robot, described the ROBOTIS-OP way."""
    dst.mkdir()
    for name in ("robot.toml", "polaris.urdf"):
        shutil.copy(POLARIS / name, dst / name)
    text = (dst / "polaris.urdf").read_text()
    for joint in FLIPPED:
        m = re.search(rf'<joint name="{joint}".*?</joint>', text)
        assert m
        el = m.group(0).replace('<axis xyz="0 1 0"/>', '<axis xyz="0 -1 0"/>')
        lo, hi = (float(v) for v in re.search(r'lower="([-\d.]+)" upper="([-\d.]+)"',
                                              el).groups())
        el = re.sub(r'lower="[-\d.]+" upper="[-\d.]+"', f'lower="{-hi:.6f}" upper="{-lo:.6f}"',
                    el)
        text = text.replace(m.group(0), el)
    (dst / "polaris.urdf").write_text(text)
    toml = (dst / "robot.toml").read_text()
    for joint in FLIPPED:  # the hand-written home pose follows the axis
        toml = re.sub(rf"^{joint} = ([-\d.]+)$", lambda m: f"{m.group(0).split('=')[0]}= "
                      f"{-float(m.group(1))}", toml, flags=re.M)
    (dst / "robot.toml").write_text(toml)
    return dst


@pytest.mark.parametrize("ik", ["analytic", "numerical"])
def test_a_flipped_axis_walks_the_same_robot(tmp_path: Path, polaris_spec: RobotSpec,
                                             ik: str) -> None:
    """Flipping a joint's axis in the URDF changes the sign of its angle, nothing else:
    the engine's targets are Polaris's with those joints negated (analytic IK with the
    axis signs; numerical IK from the URDF itself)."""
    folder = _flip_right_pitch(tmp_path / "flipped")
    toml = folder / "robot.toml"
    toml.write_text(toml.read_text().replace('ik = "analytic"', f'ik = "{ik}"'))
    flipped = load_robot_folder(folder)
    sign = np.array([j.axis_sign for j in flipped.joints], dtype=float)
    assert sorted(j.name for j in flipped.joints if j.axis_sign < 0) == sorted(FLIPPED)
    a, b = SingleStepEngine(polaris_spec), SingleStepEngine(flipped)
    for _ in range(120):
        qa, qb = a.tick(0.01), b.tick(0.01)
        assert np.abs(qa * sign - qb).max() < (1e-12 if ik == "analytic" else 1e-4)


def test_an_axis_that_does_not_fit_its_role_is_refused(tmp_path: Path) -> None:
    folder = tmp_path / "bad"
    folder.mkdir()
    shutil.copy(POLARIS / "robot.toml", folder / "robot.toml")
    text = (POLARIS / "polaris.urdf").read_text()
    m = re.search(r'<joint name="l_hip_pitch".*?</joint>', text)
    assert m
    (folder / "polaris.urdf").write_text(
        text.replace(m.group(0), m.group(0).replace('xyz="0 1 0"', 'xyz="1 0 0"')))
    with pytest.raises(RobotSpecError, match="l_hip_pitch.*not about y.*left_hip_pitch"):
        load_robot_folder(folder)
    res = run_cli("robot", "show", "--robot", str(folder))
    assert res.returncode == 2
    assert len(res.stderr.strip().splitlines()) == 1 and "l_hip_pitch" in res.stderr


def test_every_leg_role_is_there(kid: RobotSpec) -> None:
    for side in ("left", "right"):
        assert [kid.joints[i].role for i in kid.leg_indices(side)] == [
            f"{side}_{r}" for r in LEG_ROLES]


def _walk(*args: str) -> dict:
    import json

    res = run_cli("walk", "--robot", str(KID), "--json", *args)
    assert res.returncode == 0, res.stderr
    return json.loads(res.stdout)


def test_the_kid_walks_in_pybullet() -> None:
    """Five seconds in place in the embedded simulator: upright, not fallen."""
    out = _walk("--seconds", "5")
    assert not out["fell"] and out["torso_tilt_max_deg"] < 10.0 and out["steps"] >= 15


@pytest.mark.slow
@pytest.mark.parametrize("surface", ["concrete", "turf", "carpet"])
def test_the_kid_walks_a_minute_in_place_and_20_s_forward(surface: str) -> None:
    """Issue 17's acceptance: 60 s in place and 20 s forward (2 cm steps), no fall."""
    still = _walk("--seconds", "60", "--surface", surface)
    assert not still["fell"] and still["torso_tilt_max_deg"] < 10.0
    ahead = _walk("--seconds", "20", "--step-x", "2", "--surface", surface)
    assert not ahead["fell"] and ahead["forward_m"] > 0.2
