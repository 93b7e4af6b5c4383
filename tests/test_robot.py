"""robot.toml validation through the real CLI: exit status 2 and one line naming file and key."""

from __future__ import annotations

import json
import re
import subprocess
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from polaris_cli.errors import RobotSpecError
from polaris_cli.robot import load_robot_folder
from polaris_cli.testing import run_cli


def run_show(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    """``polaris robot show`` in a fresh interpreter, so the exit status is the real one."""
    return run_cli("robot", "show", *args, cwd=cwd, timeout=120)


def _edit(old: str, new: str, count: int = 1) -> Callable[[Path], None]:
    def apply(folder: Path) -> None:
        toml = folder / "robot.toml"
        text = toml.read_text()
        assert old in text, f"fixture drifted: {old!r} not in robot.toml"
        toml.write_text(text.replace(old, new, count))
    return apply


def _remove_urdf(folder: Path) -> None:
    (folder / "polaris.urdf").unlink()


def _edit_urdf(old: str, new: str) -> Callable[[Path], None]:
    def apply(folder: Path) -> None:
        urdf = folder / "polaris.urdf"
        text = urdf.read_text()
        assert old in text, f"fixture drifted: {old!r} not in polaris.urdf"
        urdf.write_text(text.replace(old, new, 1))
    return apply


# (defect, file the message names, key the message names, words it contains)
DEFECTS = {
    "malformed_toml": (_edit('name = "polaris"', 'name = "polaris'), "robot.toml", None,
                       r"malformed TOML .*line \d+"),
    "missing_urdf": (_remove_urdf, "robot.toml", "[robot.urdf]", r"polaris.urdf not found"),
    "joint_not_in_urdf": (_edit('name = "l_knee"', 'name = "l_kneee"'), "robot.toml",
                          "[joints[3].name]", r"'l_kneee' is not a revolute joint"),
    "range_min_gt_max": (_edit("z_offset_m = [0.34, 0.44]", "z_offset_m = [0.44, 0.34]"),
                         "robot.toml", "[ranges.z_offset_m]", r"min 0.44 > max 0.34"),
    "unknown_servo": (_edit('servo = "MX-64"', 'servo = "MX-65"'), "robot.toml",
                      "[joints[12].servo]", r"unknown servo model 'MX-65'.*MX-106"),
    "unknown_role": (_edit('role = "neck_yaw"', 'role = "neck_twist"'), "robot.toml",
                     "[joints[18].role]", r"unknown role 'neck_twist'"),
    "reach_min_gt_max": (_edit("step_y_m = [-0.15, 0.15]", "step_y_m = [0.15, -0.15]"),
                         "robot.toml", "[reach.step_y_m]", r"min 0.15 > max -0.15"),
    "reach_unknown_key": (_edit("swing_speed_m_s = 0.6", "swing_speed = 0.6"), "robot.toml",
                          "[reach.swing_speed]", r"not a reach key"),
    # URDF defects that Pinocchio or pybullet would report with a traceback
    "urdf_negative_effort": (_edit_urdf('effort="3.1"', 'effort="-3.1"'), "polaris.urdf",
                             "[joint neck_yaw limit]", r"effort=-3.1 is negative"),
    "urdf_negative_mass": (_edit_urdf('<mass value="0.7"/>', '<mass value="-0.7"/>'),
                           "polaris.urdf", "inertial]", r"mass -0.7 kg is negative"),
    "urdf_no_mass": (_edit_urdf('<mass value="0.7"/>', ''), "polaris.urdf", "inertial]",
                     r"has no <mass>"),
    "urdf_nan_limit": (_edit_urdf('lower="-2.094395"', 'lower="abc"'), "polaris.urdf",
                       "[joint neck_yaw limit]", r"lower='abc' is not a finite number"),
}


def test_reach_widens_the_engine_range_not_the_learning_range(polaris_spec) -> None:
    assert polaris_spec.ranges["step_x"] == pytest.approx((-0.05, 0.05))  # Table 3.4
    assert polaris_spec.step_range("step_x") == pytest.approx((-0.15, 0.20))
    assert polaris_spec.step_range("step_height") == polaris_spec.ranges["step_height"]
    assert polaris_spec.swing_speed == pytest.approx(0.6)


@pytest.mark.parametrize("defect", sorted(DEFECTS))
def test_defect_exits_2_with_one_line(robot_copy: Path, tmp_path: Path, defect: str) -> None:
    breaker, fname, key, words = DEFECTS[defect]
    breaker(robot_copy)
    res = run_show("--robot", str(robot_copy), cwd=tmp_path)
    assert res.returncode == 2, res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1, res.stderr
    line = lines[0]
    assert line.startswith("polaris: error: ")
    assert "Traceback" not in res.stderr
    assert str(robot_copy / fname) in line
    if key is not None:
        assert key in line
    assert re.search(words, line), line
    assert res.stdout == ""


def test_loader_raises_robot_spec_error_with_key(robot_copy: Path) -> None:
    DEFECTS["unknown_role"][0](robot_copy)
    with pytest.raises(RobotSpecError) as info:
        load_robot_folder(robot_copy)
    assert info.value.key == "joints[18].role"
    assert Path(str(info.value.path)) == robot_copy / "robot.toml"


def test_missing_folder_names_the_folder(tmp_path: Path) -> None:
    res = run_show("--robot", str(tmp_path / "nowhere"))
    assert res.returncode == 2
    assert str(tmp_path / "nowhere") in res.stderr
    assert "robot.toml not found" in res.stderr


def test_unbroken_copy_loads(robot_copy: Path) -> None:
    """The fixture itself is valid, so each defect above is the only thing wrong."""
    assert load_robot_folder(robot_copy).dof == 20


def test_show_json_mass_and_height() -> None:
    res = run_show("--json")
    assert res.returncode == 0, res.stderr
    info = json.loads(res.stdout)
    assert info["mass_kg"] == pytest.approx(6.9, rel=0.02)
    assert info["standing_height_m"] == pytest.approx(0.95, abs=0.03)
    assert len(info["joints"]) == 20
    com = info["com_home_m"]
    assert abs(com[1]) < 1e-6  # left/right symmetric
    poly = info["support_polygon_home_m"]
    assert len(poly) == 4


def test_show_human_output() -> None:
    """People read rich output on stderr (stdout is kept for --json documents)."""
    res = run_show()
    assert res.returncode == 0, res.stderr
    assert "6.902 kg" in res.stderr
    assert "0.950 m" in res.stderr


def test_servo_gains_come_from_the_robot_toml_else_the_servos_factory(robot_copy) -> None:  # noqa: ANN001
    """[servo_gains] sets every joint, a joint's p_gain / d_gain wins, and without
    either each joint runs at its servo model's factory value (MX-106: P 850, D 0)."""
    toml = robot_copy / "robot.toml"
    shipped = "[servo_gains]\np = 850\nd = 0\n"
    assert shipped in toml.read_text()  # Polaris's own, which the copy starts without
    base = toml.read_text().replace(shipped, "")
    toml.write_text(base)
    spec = load_robot_folder(robot_copy)
    assert {j.p_gain for j in spec.joints} == {850.0} and {j.d_gain for j in spec.joints} == {0.0}
    toml.write_text(base.replace('servo_id = 4\nservo = "MX-106"\n',
                                 'servo_id = 4\nservo = "MX-106"\np_gain = 1700\nd_gain = 8\n')
                    + "\n[servo_gains]\np = 1200\n")
    spec = load_robot_folder(robot_copy)
    p, d = spec.position_gains()
    knee = spec.index("left_knee")
    assert p[knee] == 1700 and d[knee] == 8
    assert set(np.delete(p, knee)) == {1200.0} and set(np.delete(d, knee)) == {0.0}
    assert set(spec.position_gains(p_gain=900)[0]) == {900.0}  # a backend's override
    for bad, where in (("p = -1", "servo_gains.p"), ("p = 900\nq = 1", "servo_gains.q"),
                       ('p = "high"', "servo_gains.p")):
        toml.write_text(base + f"\n[servo_gains]\n{bad}\n")
        with pytest.raises(RobotSpecError, match=where.replace(".", r"\.")):
            load_robot_folder(robot_copy)
