"""Every robot folder is complete, and a generated URDF matches its generator."""

from __future__ import annotations

import importlib.util
import tomllib
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

ROBOTS = Path(__file__).resolve().parents[2] / "robots"
FOLDERS = sorted(p.parent for p in ROBOTS.glob("*/robot.toml"))


def test_polaris_is_found() -> None:
    assert ROBOTS / "polaris" in FOLDERS


@pytest.mark.parametrize("folder", FOLDERS, ids=lambda p: p.name)
def test_every_declared_path_exists(folder: Path) -> None:
    """robot.toml's urdf, and every mesh / file the URDF names, are in the folder."""
    data = tomllib.loads((folder / "robot.toml").read_text())
    urdf = folder / data["robot"]["urdf"]
    assert urdf.is_file(), f"{urdf} named by robot.toml is missing"
    for el in ET.parse(urdf).getroot().iter("mesh"):
        ref = el.get("filename", "")
        rel = ref.removeprefix("file://")
        if rel.startswith("package://"):
            rel = rel.split("/", 3)[-1]
        assert (folder / rel).is_file() or Path(rel).is_file(), f"{ref} in {urdf.name} missing"
    for key in ("imu", "torso", "left_sole", "right_sole"):
        assert key in data["frames"]


@pytest.mark.parametrize("folder", [f for f in FOLDERS if (f / "build_urdf.py").is_file()],
                         ids=lambda p: p.name)
def test_committed_urdf_equals_generator_output(folder: Path) -> None:
    spec = importlib.util.spec_from_file_location(f"build_urdf_{folder.name}",
                                                  folder / "build_urdf.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    urdf = folder / tomllib.loads((folder / "robot.toml").read_text())["robot"]["urdf"]
    assert urdf.read_text() == mod.build(), (
        f"{urdf} is stale: run python {folder / 'build_urdf.py'}")


def test_polaris_generator_mass_matches_urdf() -> None:
    """build_urdf.total_mass() (what it prints) is the sum of the URDF's masses."""
    folder = ROBOTS / "polaris"
    spec = importlib.util.spec_from_file_location("build_urdf_mass", folder / "build_urdf.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    root = ET.parse(folder / "polaris.urdf").getroot()
    urdf_mass = sum(float(m.get("value", 0)) for m in root.iter("mass"))
    assert urdf_mass == pytest.approx(mod.total_mass(), abs=1e-9)
    assert urdf_mass == pytest.approx(6.90, abs=0.005)


def test_polaris_robot_toml_ik_and_foot_match_the_urdf() -> None:
    """robot.toml's [ik] and [foot] describe the same geometry as the URDF (zero pose)."""
    import numpy as np

    from polaris_cli.kinematics import Kinematics
    from polaris_cli.robot import load_robot_folder

    spec = load_robot_folder(ROBOTS / "polaris")
    kin = Kinematics(spec)
    d = spec.ik
    fk = kin.fk(np.zeros(spec.dof))
    data = kin.data
    for side, s, p in (("left", 1, "l"), ("right", -1, "r")):
        joint = {n: data.oMi[kin.model.getJointId(f"{p}_{n}")].translation
                 for n in ("hip_yaw", "hip_roll", "hip_pitch", "knee", "ankle_pitch",
                           "ankle_roll")}
        assert np.allclose(joint["hip_yaw"], [0, s * d.thdy, -d.thdz])
        assert np.allclose(joint["hip_roll"], [0, s * d.thdy, -d.thdz - d.hthfz])
        assert np.allclose(joint["hip_pitch"], joint["hip_roll"])
        assert np.allclose(joint["hip_pitch"] - joint["knee"], [0, 0, d.thigh])
        assert np.allclose(joint["knee"] - joint["ankle_pitch"], [0, 0, d.shank])
        assert np.allclose(joint["ankle_roll"], joint["ankle_pitch"])
        sole = fk[f"{side}_sole"].translation
        assert np.allclose(joint["ankle_roll"] - sole, [0, 0, d.ankle_height])
    # the foot collision box spans [-heel, toe] x [-width/2, width/2] around the ankle
    root = ET.parse(spec.urdf_path).getroot()
    link = next(lk for lk in root.iter("link") if lk.get("name") == "l_foot")
    size = [float(v) for v in link.find("collision/geometry/box").get("size").split()]
    cx = float(link.find("collision/origin").get("xyz").split()[0])
    f = spec.foot
    assert size[0] == pytest.approx(f.length)
    assert size[1] == pytest.approx(f.width)
    assert cx + size[0] / 2 == pytest.approx(f.toe)
    assert size[0] / 2 - cx == pytest.approx(f.heel)
