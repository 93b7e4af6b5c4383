"""The push protocol sized to the robot (issue 17, item 5): the pendulum, its contact
point and standoff, the protocol's distances, the detector's default strength cuts,
the fall tilt, the fake backend's fall time and the CMP table all come from the robot
in use; on Polaris every figure stays what it was (the thesis's)."""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import pytest

from polaris_cli.errors import PolicyError, RobotSpecError
from polaris_cli.experiment import protocol_distances, thesis_protocol
from polaris_cli.imu import DetectorThresholds, ImuCalibration, _default_strength_cuts
from polaris_cli.push import (
    THESIS_PENDULUM,
    THESIS_ROBOT_MASS,
    contact_height,
    force_height,
    make_push,
    pendulum_force,
    pendulum_impulse,
    robot_mass,
    robot_pendulum,
    torso_box,
)
from polaris_cli.robot import PushSpec, RobotSpec, load_robot
from polaris_cli.testing import run_cli
from polaris_cli.types import THESIS_DISTANCES, Push, Strength

TORSO_COLLISION = ('<collision><origin xyz="0 0 0.13" rpy="0 0 0"/><geometry>'
                   '<box size="0.12 0.2 0.26"/></geometry></collision>')


def _robot(folder: Path, *, name: str = "mini", push: str = "", torso: str | None = None,
           fall_deg: float | None = None, torso_com_z: float | None = None) -> RobotSpec:
    """The robot_copy folder renamed, with a [push] table, another torso collision, a
    fall tilt and the torso's CoM moved (each optional)."""
    toml = (folder / "robot.toml").read_text().replace('name = "polaris"', f'name = "{name}"')
    if fall_deg is not None:
        toml = toml.replace("tilt_deg = 50", f"tilt_deg = {fall_deg}")
    (folder / "robot.toml").write_text(toml + ("\n[push]\n" + push if push else ""))
    urdf = (folder / "polaris.urdf").read_text()
    if torso is not None:
        assert urdf.count(TORSO_COLLISION) == 1
        urdf = urdf.replace(TORSO_COLLISION, torso)
    if torso_com_z is not None:
        old = '<inertial><origin xyz="0 0 0.13" rpy="0 0 0"/><mass value="1.75"/>'
        assert urdf.count(old) == 1
        urdf = urdf.replace(old, old.replace("0.13", f"{torso_com_z}"))
    (folder / "polaris.urdf").write_text(urdf)
    return load_robot(folder)


def _box(size: str, z: float, xyz: str | None = None) -> str:
    return (f'<collision><origin xyz="{xyz or f"0 0 {z}"}" rpy="0 0 0"/><geometry>'
            f'<box size="{size}"/></geometry></collision>')


# ------------------------------------------------------------------ Polaris unchanged


def test_polaris_pendulum_and_torso_are_todays_numbers(polaris_spec: RobotSpec) -> None:
    """From its URDF torso box, Polaris gets exactly the figures that were constants."""
    assert polaris_spec.push == PushSpec()
    assert robot_pendulum(polaris_spec) is THESIS_PENDULUM
    assert (THESIS_PENDULUM.mass, THESIS_PENDULUM.rope) == (2.0, 1.4)
    assert THESIS_PENDULUM.distances == THESIS_DISTANCES == tuple(s.value for s in Strength)
    box = torso_box(polaris_spec)
    assert box is not None
    assert box.size == (0.12, 0.2, 0.26) and box.center == (0.0, 0.0, 0.13)
    assert contact_height(polaris_spec) == 0.13
    assert force_height(polaris_spec) == 0.0
    for angle in (0.0, 180.0, 30.0, 135.0, 315.0):
        assert box.standoff(angle) == 0.5 * 0.12
    for angle in (90.0, 270.0, 60.0, 250.0):
        assert box.standoff(angle) == 0.5 * 0.20


@pytest.mark.parametrize("angle", [0.0, 45.0, 90.0, 180.0, 222.5, 270.0])
@pytest.mark.parametrize("height", [0.0, 0.017, -0.019])
def test_polaris_pendulum_release_is_bit_identical(polaris_spec: RobotSpec, angle: float,
                                                   height: float) -> None:
    from polaris_cli.backends.sim_common import pendulum_release

    push = Push(angle, 21.0, 0.1, 1.3, height=height)
    pd = pendulum_release(push, 0.4, None, None, None, 0.05, polaris_spec)
    # what backends/sim_common.py computed before the torso came from the URDF
    depth = 0.5 * (0.12 if abs(math.cos(math.radians(angle))) > 0.7 else 0.20)
    assert pd["standoff"] == depth + 0.05
    assert pd["hit_height"] == 0.13 + height
    assert (pd["mass"], pd["rope"]) == (2.0, 1.4)
    assert pendulum_release(push, 0.4, 2.0, 1.4, 0.2, 0.05, polaris_spec)["hit_height"] == 0.2


def test_polaris_pushes_and_cuts(polaris_spec: RobotSpec) -> None:
    for d in THESIS_DISTANCES:
        assert make_push("front", d, 1.0, robot=polaris_spec) == make_push("front", d, 1.0)
        assert make_push("front", d, robot="polaris").force == pendulum_force(d)
    assert protocol_distances("polaris") == THESIS_DISTANCES
    args = (["cmp"], ["concrete"], 2, 3)
    assert thesis_protocol(*args) == thesis_protocol(*args, distances=THESIS_DISTANCES)
    # the bare defaults are the thesis's 6.9 kg; built for Polaris they use its URDF mass
    assert _default_strength_cuts(6.9, THESIS_PENDULUM) == _default_strength_cuts(6.9)
    mass = robot_mass(polaris_spec)
    assert mass == pytest.approx(6.902, abs=1e-9)
    th = DetectorThresholds.for_robot(polaris_spec)
    assert th.strength_cuts == DetectorThresholds.for_robot_mass(mass).strength_cuts
    for lo_hi in th.strength_cuts.values():
        assert lo_hi == pytest.approx(DetectorThresholds().strength_cuts["back"], rel=5e-4)
    assert th.fall_tilt_deg == 50.0 == DetectorThresholds().fall_tilt_deg


def test_polaris_calibrated_thresholds_do_not_depend_on_the_defaults(
        polaris_dir: Path) -> None:
    """The shipped calibrations give every side's cuts: the defaults never show."""
    for name in ("imu_calibration.json", "imu_calibration.turf.json",
                 "imu_calibration.mujoco.json", "imu_calibration.mujoco.turf.json"):
        path = polaris_dir / name
        raw = json.loads(path.read_text())["thresholds"]
        th = ImuCalibration.load(path).thresholds
        assert {k: list(v) for k, v in th.strength_cuts.items()} == raw["strength_cuts"]
        assert th.fall_tilt_deg == raw["fall_tilt_deg"] == 50.0


def test_polaris_bounds_pushes_and_fake_fall_time(polaris_spec: RobotSpec) -> None:
    from polaris_cli.backends.fake import FakeBackend
    from polaris_cli.bounds import robot_bounds
    from polaris_cli.surfaces import load_surface

    b = robot_bounds(polaris_spec)
    assert b.pushes == {f"{round(d * 100)}cm": pendulum_impulse(d) for d in THESIS_DISTANCES}
    be = FakeBackend()
    be.reset(polaris_spec, load_surface("concrete"), 0)
    assert be.fall_time == 0.5  # exactly, as the constant it was
    be = FakeBackend(fall_time=0.3)
    be.reset(polaris_spec, load_surface("concrete"), 0)
    assert be.fall_time == 0.3


# ------------------------------------------------------------------ another robot


def test_torso_geometry_from_the_urdf(robot_copy: Path) -> None:
    spec = _robot(robot_copy, torso=_box("0.10 0.16 0.20", 0.15))
    box = torso_box(spec)
    assert box is not None and box.size == (0.10, 0.16, 0.20)
    assert contact_height(spec) == 0.15
    assert force_height(spec) == pytest.approx(0.05)  # the box's bottom
    assert box.standoff(180.0) == 0.05 and box.standoff(90.0) == 0.08
    from polaris_cli.backends.sim_common import pendulum_release

    pd = pendulum_release(Push(270.0, 10.0, 0.1, 1.0, height=0.01), 0.3, None, None, None,
                          0.05, spec)
    assert pd["standoff"] == pytest.approx(0.08 + 0.05)
    assert pd["hit_height"] == pytest.approx(0.16)


def test_offset_and_several_collision_shapes(robot_copy: Path) -> None:
    shapes = (_box("0.10 0.16 0.20", 0.0, xyz="0.02 0 0.10")
              + '<collision><origin xyz="0 0 0.25"/><geometry><sphere radius="0.03"/>'
                "</geometry></collision>")
    spec = _robot(robot_copy, torso=shapes)
    box = torso_box(spec)
    assert box is not None
    assert box.size == pytest.approx((0.10, 0.16, 0.28))  # z from 0.0 to the ball's 0.28
    assert box.center == pytest.approx((0.02, 0.0, 0.14))
    assert box.standoff(180.0) == pytest.approx(0.07)  # front face at x = 0.07
    assert box.standoff(0.0) == pytest.approx(0.03)  # back face at x = -0.03


def test_a_torso_without_a_collision_box(robot_copy: Path) -> None:
    spec = _robot(robot_copy, torso="")
    assert torso_box(spec, required=False) is None
    assert force_height(spec) == 0.0  # the torso origin
    with pytest.raises(RobotSpecError, match="collision"):
        contact_height(spec)

def test_a_declared_contact_height_needs_no_box(robot_copy: Path) -> None:
    spec = _robot(robot_copy, torso="", push="hit_height_m = 0.12\n")
    assert contact_height(spec) == 0.12


def test_a_declared_pendulum_sizes_every_push(robot_copy: Path) -> None:
    spec = _robot(robot_copy, push="mass_kg = 1.0\nrope_m = 1.0\ndistances_m = [0.2, 0.25, "
                                    "0.3]\nhit_height_m = 0.1\n", fall_deg=40)
    pend = robot_pendulum(spec)
    assert (pend.mass, pend.rope, pend.distances, pend.hit_height) == (1.0, 1.0,
                                                                       (0.2, 0.25, 0.3), 0.1)
    assert pend.distance("strong") == 0.3 and pend.strength_of(0.26) is Strength.MEDIUM
    p = make_push("front", 0.25, robot=spec)
    assert p.force == pendulum_force(0.25, 1.0, 1.0)
    assert p.impulse == pytest.approx(pendulum_impulse(0.25, 1.0, 1.0))
    # the protocol's grid, bounds and the detector's default cuts use it
    assert protocol_distances(str(robot_copy)) == (0.2, 0.25, 0.3)
    specs = thesis_protocol(["cmp"], ["concrete"], 1, 0, robot=str(robot_copy))
    assert sorted({s.distance_m for s in specs}) == [0.2, 0.25, 0.3]
    from polaris_cli.bounds import robot_bounds

    assert set(robot_bounds(spec).pushes) == {"20cm", "25cm", "30cm"}
    th = DetectorThresholds.for_robot(spec)
    m = robot_mass(spec)
    a = [pendulum_force(d, 1.0, 1.0) / m for d in (0.2, 0.25, 0.3)]
    assert th.strength_cuts["left"] == pytest.approx((0.5 * (a[0] + a[1]), 0.5 * (a[1] + a[2])))
    assert th.fall_tilt_deg == 40.0
    from polaris_cli.backends.sim_common import pendulum_release

    pd = pendulum_release(Push(0.0, 1.0, 0.1, 1.0, height=0.01), 0.3, None, None, None, 0.05,
                          spec)
    assert (pd["mass"], pd["rope"], pd["hit_height"]) == (1.0, 1.0, pytest.approx(0.11))


def test_delta_v_scaling_gives_polaris_velocity_change(robot_copy: Path) -> None:
    spec = _robot(robot_copy, push='scale = "delta_v"\n')  # Polaris renamed: 6.902 kg
    pend = robot_pendulum(spec)
    m = robot_mass(spec)
    assert pend.mass == pytest.approx(2.0 * m / THESIS_ROBOT_MASS)
    assert pend.distances == THESIS_DISTANCES and pend.rope == 1.4
    for d in THESIS_DISTANCES:  # Δv = m v / M: what the thesis's push gives 6.9 kg
        assert pend.impulse(d) / m == pytest.approx(pendulum_impulse(d) / THESIS_ROBOT_MASS)
    # equal Δv means the same acceleration, so the same default cuts as the bare ones
    assert DetectorThresholds.for_robot(spec).strength_cuts["front"] == pytest.approx(
        DetectorThresholds().strength_cuts["front"])


def test_fake_fall_time_follows_the_com_height(robot_copy: Path) -> None:
    from polaris_cli.backends.fake import FALL_TIME_OMEGA, FakeBackend
    from polaris_cli.surfaces import load_surface

    spec = _robot(robot_copy, torso_com_z=0.30)  # a higher CoM: slower LIPM, later fall
    be = FakeBackend()
    be.reset(spec, load_surface("concrete"), 0)
    assert be.z0 > 0.42 and be.fall_time == pytest.approx(FALL_TIME_OMEGA / be.w)
    assert be.fall_time > 0.5


@pytest.mark.parametrize(("push", "key"), [
    ("distances_m = [0.4, 0.3, 0.5]\n", "push.distances_m"),
    ("distances_m = [0.3, 0.4]\n", "push.distances_m"),
    ("rope_m = 0.45\n", "push.distances_m"),
    ("mass_kg = -1\n", "push.mass_kg"),
    ('scale = "impulse"\n', "push.scale"),
    ("height_m = 0.1\n", "push.height_m"),
])
def test_bad_push_table_names_the_key(robot_copy: Path, push: str, key: str) -> None:
    with pytest.raises(RobotSpecError, match=re.escape(f"[{key}]")):
        _robot(robot_copy, push=push)


# ------------------------------------------------------------------ cmp table per robot


def test_cmp_table_of_another_robot_is_refused(robot_copy: Path, polaris_spec: RobotSpec,
                                               tmp_path: Path) -> None:
    from polaris_plugins.cmp import CmpStrategy

    CmpStrategy().reset(polaris_spec)  # the shipped table is Polaris's
    mini = _robot(robot_copy)
    with pytest.raises(PolicyError) as err:
        CmpStrategy().reset(mini)
    msg = str(err.value)
    assert "'polaris'" in msg and "'mini'" in msg and "polaris tune-cmp --robot mini" in msg
    # a table that names no robot, or this one, is used
    text = (Path(CmpStrategy().table_path).read_text())
    for i, meta in enumerate(("", '[meta]\nrobot = "mini"\n')):
        own = tmp_path / f"own{i}.toml"
        own.write_text(meta + re.sub(r"(?s)\[meta\].*?\n\n", "", text, count=1))
        CmpStrategy(own).reset(mini)


def test_cmp_refusal_on_the_command_line(robot_copy: Path) -> None:
    _robot(robot_copy)
    out = run_cli("push", "--robot", str(robot_copy), "--strategy", "cmp", "--backend", "fake")
    assert out.returncode == 2, out.stderr
    lines = [ln for ln in out.stderr.splitlines() if ln.startswith("polaris: error")]
    assert len(lines) == 1 and "'polaris', not 'mini'" in lines[0]
    assert "polaris tune-cmp --robot mini" in lines[0] and "Traceback" not in out.stderr


def test_bounds_and_push_flags_use_the_robots_pendulum(robot_copy: Path) -> None:
    _robot(robot_copy, push="mass_kg = 1.0\nrope_m = 1.0\ndistances_m = [0.2, 0.25, 0.3]\n")
    out = run_cli("bounds", "--robot", str(robot_copy), "--json")
    assert out.returncode == 0, out.stderr
    doc = json.loads(out.stdout)
    assert doc["pendulum"]["mass_kg"] == 1.0 and doc["pendulum"]["rope_m"] == 1.0
    assert set(doc["protocol_pushes"]) == {"20cm", "25cm", "30cm"}
    assert doc["protocol_pushes"]["30cm"]["impulse_ns"] == pytest.approx(
        pendulum_impulse(0.3, 1.0, 1.0))
    assert doc["thesis_push_impulses_ns"]["50cm"] == pytest.approx(pendulum_impulse(0.5))
    out = run_cli("push", "--robot", str(robot_copy), "--dist", "120", "--backend", "fake")
    assert out.returncode == 2
    assert "(0, 100) cm" in out.stderr and "rope of robot" in out.stderr
