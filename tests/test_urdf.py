"""URDF meshes named ``package://``, relative or absolute, found from the robot folder
(polaris_cli/urdf.py) for Pinocchio (``robot show``), pybullet and MuJoCo; a missing
mesh is one line and exit 2."""

from __future__ import annotations

import json
import os
import shutil
import struct
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from polaris_cli.errors import RobotSpecError
from polaris_cli.paths import cache_dir
from polaris_cli.robot import RobotSpec, load_robot_folder
from polaris_cli.testing import run_cli
from polaris_cli.urdf import check_meshes, package_dirs, resolved_urdf

ROBOT_FILES = ("robot.toml", "polaris.urdf", "imu_calibration.json",
               "imu_calibration.turf.json")
#: link -> the size of its box (visual and collision), m; each becomes a mesh box
MESH_LINKS = {"l_foot": (0.19, 0.11, 0.02), "head": (0.11, 0.12, 0.13)}
REFS = {"package": "package://{pkg}/meshes/{file}", "relative": "meshes/{file}"}


# ------------------------------------------------------------------- mesh files


def _box(size: tuple[float, float, float]) -> tuple[np.ndarray, list[tuple[int, int, int]]]:
    """Corners (index 4 sx + 2 sy + sz) and 12 outward-facing triangles of a box."""
    half = np.asarray(size) / 2
    v = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * half
    quads = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    return v, [t for a, b, c, d in quads for t in ((a, b, c), (a, c, d))]


def box_stl(size: tuple[float, float, float]) -> bytes:
    """A binary STL box: 80-byte header, count, 50 bytes per triangle."""
    v, tris = _box(size)
    out = bytearray(b"polaris test box".ljust(80)) + struct.pack("<I", len(tris))
    for t in tris:
        p = v[list(t)]
        n = np.cross(p[1] - p[0], p[2] - p[0])
        out += struct.pack("<12fH", *(n / np.linalg.norm(n)), *p.ravel(), 0)
    return bytes(out)


def box_stl_ascii(size: tuple[float, float, float]) -> bytes:
    v, tris = _box(size)
    lines = ["solid box"]
    for t in tris:
        p = v[list(t)]
        n = np.cross(p[1] - p[0], p[2] - p[0])
        lines += [" facet normal {:e} {:e} {:e}".format(*n / np.linalg.norm(n)), "  outer loop"]
        lines += ["   vertex {:e} {:e} {:e}".format(*x) for x in p]
        lines += ["  endloop", " endfacet"]
    return ("\n".join([*lines, "endsolid box"]) + "\n").encode()


def box_obj(size: tuple[float, float, float]) -> bytes:
    v, tris = _box(size)
    return ("".join(f"v {x} {y} {z}\n" for x, y, z in v)
            + "".join(f"f {a + 1} {b + 1} {c + 1}\n" for a, b, c in tris)).encode()


FORMATS = {"stl": (".stl", box_stl), "ascii_stl": (".stl", box_stl_ascii),
           "obj": (".obj", box_obj)}


def make_robot(parent: Path, polaris_dir: Path, ref: str, name: str = "meshbot",
               fmt: str = "stl", links: tuple[str, ...] = tuple(MESH_LINKS)) -> Path:
    """A copy of robots/polaris in ``parent/name`` whose ``links`` (l_foot and head)
    boxes are mesh files of the same boxes in ``meshes/``, named by ``ref`` ({pkg},
    {file})."""
    dst = parent / name
    (dst / "meshes").mkdir(parents=True)
    for f in ROBOT_FILES:
        shutil.copy(polaris_dir / f, dst / f)
    ext, write = FORMATS[fmt]
    urdf = dst / "polaris.urdf"
    text = urdf.read_text()
    for link in links:
        size = MESH_LINKS[link]
        (dst / "meshes" / f"{link}{ext}").write_bytes(write(size))
        box = '<box size="{} {} {}"/>'.format(*(f"{s:g}" for s in size))
        start = text.index(f'<link name="{link}">')
        end = text.index("</link>", start)
        block = text[start:end]
        assert block.count(box) == 2, f"fixture drifted: {link} has no visual+collision {box}"
        filename = ref.format(pkg=name, file=f"{link}{ext}")
        text = text[:start] + block.replace(box, f'<mesh filename="{filename}"/>') + text[end:]
    urdf.write_text(text)
    return dst


def _mesh_filenames(urdf: Path) -> list[str]:
    return [m.get("filename", "") for m in ET.parse(urdf).getroot().iter("mesh")]


@pytest.fixture(params=list(REFS))
def mesh_robot(request: pytest.FixtureRequest, tmp_path: Path, polaris_dir: Path) -> Path:
    return make_robot(tmp_path, polaris_dir, REFS[request.param])


# ------------------------------------------------------------------------ the CLI


def test_robot_show_reports_the_standing_height_of_a_robot_with_meshes(
        mesh_robot: Path) -> None:
    """Pinocchio's geometry finds the meshes; the head mesh is the head box, so the
    height is the committed robot's 0.95 m (the top of a mesh is its highest vertex)."""
    out = run_cli("robot", "show", "--robot", str(mesh_robot), "--json", timeout=120)
    assert out.returncode == 0, out.stderr
    assert json.loads(out.stdout)["standing_height_m"] == pytest.approx(0.95, abs=1e-4)


def test_a_missing_mesh_is_one_line_and_exit_2(tmp_path: Path, polaris_dir: Path) -> None:
    robot = make_robot(tmp_path, polaris_dir, REFS["relative"])
    (robot / "meshes" / "l_foot.stl").unlink()
    out = run_cli("robot", "show", "--robot", str(robot), timeout=120)
    assert out.returncode == 2, out.stderr
    lines = [ln for ln in out.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "Traceback" not in out.stderr, out.stderr
    line = lines[0]
    for word in (str(robot / "polaris.urdf"), "link l_foot", "'meshes/l_foot.stl'",
                 str(robot / "meshes"), "fix the filename"):
        assert word in line, line


# --------------------------------------------------------------- resolving paths


def test_a_urdf_without_meshes_or_with_absolute_ones_is_used_as_it_is(
        polaris_spec: RobotSpec, tmp_path: Path, polaris_dir: Path) -> None:
    assert resolved_urdf(polaris_spec) == polaris_spec.urdf_path
    assert resolved_urdf(polaris_spec, "pybullet") == polaris_spec.urdf_path
    assert resolved_urdf(polaris_spec, "mujoco") == polaris_spec.urdf_path
    robot = make_robot(tmp_path, polaris_dir, str(tmp_path / "meshbot" / "meshes" / "{file}"))
    spec = load_robot_folder(robot)
    assert resolved_urdf(spec) == spec.urdf_path
    assert not cache_dir().exists()


def test_the_copy_has_absolute_mesh_paths_in_the_cache_not_in_the_robot_folder(
        mesh_robot: Path, isolated_home: Path) -> None:
    before = sorted(p.relative_to(mesh_robot) for p in mesh_robot.rglob("*"))
    spec = load_robot_folder(mesh_robot)
    out = resolved_urdf(spec)
    assert out != spec.urdf_path and out.name == "polaris.urdf"
    assert out.is_relative_to(isolated_home / ".cache" / "urdf")
    names = _mesh_filenames(out)
    assert len(names) == 4  # visual and collision of two links
    assert {Path(n) for n in names} == {mesh_robot / "meshes" / f"{link}.stl"
                                        for link in MESH_LINKS}
    assert sorted(p.relative_to(mesh_robot) for p in mesh_robot.rglob("*")) == before
    assert resolved_urdf(spec) == out  # the same copy again
    assert [p.name for p in out.parent.iterdir()] == ["polaris.urdf"]  # no temp files left


def test_the_copy_is_rebuilt_when_the_urdf_changes(tmp_path: Path, polaris_dir: Path) -> None:
    robot = make_robot(tmp_path, polaris_dir, REFS["relative"])
    spec = load_robot_folder(robot)
    first = resolved_urdf(spec)
    urdf = robot / "polaris.urdf"
    (robot / "meshes" / "other.stl").write_bytes(box_stl((0.19, 0.11, 0.02)))
    urdf.write_text(urdf.read_text().replace("meshes/l_foot.stl", "meshes/other.stl"))
    st = urdf.stat()
    os.utime(urdf, ns=(st.st_atime_ns, st.st_mtime_ns + 10**9))  # a coarse clock
    second = resolved_urdf(spec)
    assert second != first and not first.exists()  # the old version's copy is gone
    assert str(robot / "meshes" / "other.stl") in _mesh_filenames(second)


def test_package_dirs_order(tmp_path: Path, polaris_dir: Path,
                            monkeypatch: pytest.MonkeyPatch) -> None:
    robot = make_robot(tmp_path / "ws", polaris_dir, REFS["package"])
    extra = tmp_path / "ros" / "share"
    extra.mkdir(parents=True)
    monkeypatch.setenv("ROS_PACKAGE_PATH", os.pathsep.join([str(extra), str(tmp_path / "no")]))
    monkeypatch.delenv("AMENT_PREFIX_PATH", raising=False)
    spec = load_robot_folder(robot)
    assert package_dirs(spec) == [robot.resolve(), robot.parent.resolve(), extra]


def test_a_package_xml_names_the_robot_folder(tmp_path: Path, polaris_dir: Path) -> None:
    robot = make_robot(tmp_path, polaris_dir, "package://mybot_description/meshes/{file}",
                       name="checkout")
    with pytest.raises(RobotSpecError, match="no package 'mybot_description'"):
        load_robot_folder(robot)  # the robot loads only with every mesh found
    (robot / "package.xml").write_text('<?xml version="1.0"?>\n<package format="3">'
                                       "<name>mybot_description</name></package>\n")
    names = _mesh_filenames(resolved_urdf(load_robot_folder(robot)))
    assert str(robot / "meshes" / "l_foot.stl") in names


def test_ros_package_path_finds_a_package_elsewhere(tmp_path: Path, polaris_dir: Path,
                                                    monkeypatch: pytest.MonkeyPatch) -> None:
    robot = make_robot(tmp_path, polaris_dir, "package://meshes_pkg/meshes/{file}")
    ws = tmp_path / "ws" / "src"
    (ws / "meshes_pkg").mkdir(parents=True)
    shutil.move(robot / "meshes", ws / "meshes_pkg" / "meshes")
    monkeypatch.delenv("ROS_PACKAGE_PATH", raising=False)
    with pytest.raises(RobotSpecError) as err:
        check_meshes(robot / "polaris.urdf", robot / "robot.toml")
    assert "ROS_PACKAGE_PATH" in str(err.value) and "\n" not in str(err.value)
    monkeypatch.setenv("ROS_PACKAGE_PATH", str(ws))
    refs = check_meshes(robot / "polaris.urdf", robot / "robot.toml")
    assert {r.path for r in refs} == {ws / "meshes_pkg" / "meshes" / f"{link}.stl"
                                      for link in MESH_LINKS}
    assert {(r.link, r.kind) for r in refs} == {(link, kind) for link in MESH_LINKS
                                                for kind in ("visual", "collision")}


def test_file_uris_and_an_unknown_scheme(tmp_path: Path, polaris_dir: Path) -> None:
    robot = make_robot(tmp_path, polaris_dir, f"file://{tmp_path}/meshbot/meshes/{{file}}")
    spec = load_robot_folder(robot)
    assert str(robot / "meshes" / "head.stl") in _mesh_filenames(resolved_urdf(spec))
    other = make_robot(tmp_path, polaris_dir, "model://meshbot/meshes/{file}", name="m2")
    with pytest.raises(RobotSpecError, match="model:// scheme is not supported"):
        check_meshes(other / "polaris.urdf", other / "robot.toml")


def test_a_urdf_made_for_mujoco_has_its_meshes_found_in_its_meshdir(
        tmp_path: Path, polaris_dir: Path) -> None:
    """``<mujoco><compiler meshdir=... strippath="true"/>`` with bare file names, as
    MuJoCo reads it; pybullet and Pinocchio get the same files."""
    robot = make_robot(tmp_path, polaris_dir, "package://elsewhere/{file}")
    urdf = robot / "polaris.urdf"
    urdf.write_text(urdf.read_text().replace(
        '<robot name="polaris">', '<robot name="polaris"><mujoco><compiler meshdir="meshes" '
        'strippath="true" balanceinertia="true"/></mujoco>', 1))
    spec = load_robot_folder(robot)
    assert {Path(n) for n in _mesh_filenames(resolved_urdf(spec))} == {
        robot / "meshes" / f"{link}.stl" for link in MESH_LINKS}
    comp = ET.parse(resolved_urdf(spec, "mujoco")).getroot().find("mujoco/compiler")
    assert comp is not None and comp.get("strippath") == "false"
    assert comp.get("balanceinertia") == "true"  # the URDF's own settings stay


def test_an_ascii_stl_is_copied_as_binary(tmp_path: Path, polaris_dir: Path) -> None:
    """pybullet loads an ASCII STL as no shape at all, MuJoCo refuses it."""
    robot = make_robot(tmp_path, polaris_dir, REFS["relative"], fmt="ascii_stl")
    out = resolved_urdf(load_robot_folder(robot))
    record = np.dtype([("n", "<f4", (3,)), ("v", "<f4", (3, 3)), ("a", "<u2")])
    for name in _mesh_filenames(out):
        path = Path(name)
        assert path.is_relative_to(out.parent)
        data = path.read_bytes()
        count = struct.unpack_from("<I", data, 80)[0]
        assert count == 12 and len(data) == 84 + 50 * count
        tris = np.frombuffer(data, dtype=record, offset=84)
        half = np.asarray(MESH_LINKS[path.stem]) / 2
        assert np.allclose(np.abs(tris["v"]).reshape(-1, 3), half, atol=1e-6)
        normals = np.cross(tris["v"][:, 1] - tris["v"][:, 0], tris["v"][:, 2] - tris["v"][:, 0])
        assert np.allclose(tris["n"], normals / np.linalg.norm(normals, axis=1)[:, None])


def test_pybullet_rejects_a_format_it_cannot_read(tmp_path: Path, polaris_dir: Path) -> None:
    robot = make_robot(tmp_path, polaris_dir, REFS["relative"])
    (robot / "meshes" / "l_foot.ply").write_bytes(b"ply\n")
    urdf = robot / "polaris.urdf"
    urdf.write_text(urdf.read_text().replace("meshes/l_foot.stl", "meshes/l_foot.ply"))
    spec = load_robot_folder(robot)
    resolved_urdf(spec)  # Pinocchio (assimp) reads it
    with pytest.raises(RobotSpecError, match=r"pybullet cannot read '\.ply' meshes"):
        resolved_urdf(spec, "pybullet")


# --------------------------------------------------------------------- the engines


def _stand(backend: object, spec: RobotSpec, seconds: float = 0.3) -> None:
    from polaris_cli.control import ControlLoop
    from polaris_cli.gait import SingleStepEngine

    gait = SingleStepEngine.for_backend(spec, backend)
    gait.walking = False
    ControlLoop(backend, spec, gait).run(seconds)


@pytest.mark.parametrize("fmt", list(FORMATS))
def test_pybullet_loads_the_meshes_and_the_robot_stands_on_them(
        fmt: str, tmp_path: Path, polaris_dir: Path, polaris_spec: RobotSpec) -> None:
    """The left foot is a mesh box: it stands as the box foot does (a foot without its
    collision shape would sink through the ground)."""
    pytest.importorskip("pybullet")
    from polaris_cli.backends.pybullet import PybulletBackend
    from polaris_cli.surfaces import load_surface

    spec = load_robot_folder(make_robot(tmp_path, polaris_dir, REFS["package"], fmt=fmt))
    soles = []
    for s in (spec, polaris_spec):
        be = PybulletBackend(imu_model="ideal", settle=0.2)
        be.reset(s, load_surface("concrete"), 0)
        _stand(be, s)
        assert be.contacts() == ((True, True), False) and not be.fallen()
        soles.append(be.sole_positions())
        be.close()
    assert np.allclose(soles[0], soles[1], atol=2e-3)


@pytest.mark.parametrize("links", [("head",), ("l_foot", "head")],
                         ids=["head", "foot_and_head"])
@pytest.mark.parametrize("ref", list(REFS))
def test_mujoco_loads_the_meshes_and_the_robot_stands_on_them(
        ref: str, links: tuple[str, ...], tmp_path: Path, polaris_dir: Path,
        polaris_spec: RobotSpec) -> None:
    pytest.importorskip("mujoco")
    from polaris_cli.backends.mujoco import MujocoBackend
    from polaris_cli.surfaces import load_surface

    spec = load_robot_folder(make_robot(tmp_path, polaris_dir, REFS[ref], fmt="ascii_stl",
                                        links=links))
    soles = []
    for s in (spec, polaris_spec):
        be = MujocoBackend(imu_model="ideal", settle=0.2)
        be.reset(s, load_surface("concrete"), 0)
        _stand(be, s)
        assert be.contacts() == ((True, True), False) and not be.fallen()
        soles.append(be.sole_positions())
        be.close()
    assert np.allclose(soles[0], soles[1], atol=2e-3)


def test_mujoco_finds_the_meshes_when_it_strips_their_folders(
        tmp_path: Path, polaris_dir: Path) -> None:
    """MuJoCo before 3.7 always stripped the folders from URDF mesh names and looked
    the bare names up in meshdir; strippath="true" does the same in later versions."""
    mj = pytest.importorskip("mujoco")
    spec = load_robot_folder(make_robot(tmp_path, polaris_dir, REFS["package"]))
    out = resolved_urdf(spec, "mujoco")
    assert out.name == "polaris.mujoco.urdf"
    text = out.read_text()
    assert 'strippath="false"' in text
    stripped = out.with_name("stripped.urdf")
    stripped.write_text(text.replace('strippath="false"', 'strippath="true"'))
    for path in (out, stripped):
        s = mj.MjSpec.from_file(str(path))
        s.compiler.discardvisual = True
        m = s.compile()
        sizes = sorted(tuple(np.round(np.ptp(m.mesh_vert[m.mesh_vertadr[i]:m.mesh_vertadr[i]
                                                           + m.mesh_vertnum[i]], axis=0), 4))
                       for i in range(m.nmesh))
        want = sorted(tuple(sorted(sz)) for sz in MESH_LINKS.values())
        assert [tuple(sorted(x)) for x in sizes] == want  # MuJoCo turns a mesh to its axes
