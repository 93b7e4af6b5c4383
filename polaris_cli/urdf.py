"""URDF mesh paths resolved from the robot folder, one answer for Pinocchio, pybullet
and MuJoCo.

A URDF names a mesh ``<mesh filename="...">`` as ``package://NAME/path``, a path
relative to the URDF, an absolute path or ``file://`` + a path.  The three engines
read these names differently (measured with pin 4.1, pybullet 3.2.7 and MuJoCo 4.1;
MuJoCo's changelog for the strippath change):

* Pinocchio's ``buildGeomFromUrdf`` looks ``package://`` *and* relative names up in
  the ``package_dirs`` it is given only (none by default), so anything but an absolute
  path raises ``ValueError: Mesh ... could not be found``.
* pybullet reads a relative name beside the URDF; for ``package://NAME/p`` it drops the
  scheme and tries ``NAME/p`` beside the URDF and in its parent folders (so it may find
  another robot's file).  A missing mesh is "Cannot load URDF file", a file type it
  does not read (``.ply``) too, and an ASCII STL loads as *no shape at all* (a warning
  only: a foot without collision sinks through the floor).
* MuJoCo reads a relative name from its ``meshdir`` (beside the URDF), fails on
  ``package://``, refuses ASCII STL, and before 3.7 strips the folders from every URDF
  mesh name (``strippath`` was hard-wired on), looking each up by its bare file name in
  ``meshdir``.

:func:`resolved_urdf` gives all three the same meshes: the URDF itself when every mesh
is an absolute path already (or there are none), else a copy with every mesh filename
an absolute path, in the cache (``paths.cache_dir()``, never the robot's folder, which
may be read-only); ASCII STL files are copied as binary STL beside it.  A mesh that
cannot be found is a :class:`~polaris_cli.errors.RobotSpecError` (one line, exit 2)
naming the URDF, the link, the filename and the folders searched.

Lookup of ``package://NAME/rest`` (:func:`package_dirs` lists the folders, in order):
in each folder ``d``, the package is ``d`` itself when ``d`` is called NAME or holds a
``package.xml`` naming NAME, else ``d/NAME`` when that is a folder; the first package
that holds ``rest`` wins.  Relative names are looked up beside the URDF; a URDF made
for MuJoCo (``<mujoco><compiler meshdir="..."/></mujoco>``) also has its meshes looked
up in that ``meshdir``, by the name and by its bare file name, as MuJoCo does.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import re
import shutil
import struct
import tempfile
import uuid
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from polaris_cli.errors import RobotSpecError
from polaris_cli.paths import cache_dir

if TYPE_CHECKING:
    from polaris_cli.robot import RobotSpec

#: what ``engine`` may name in :func:`resolved_urdf`
ENGINES = ("pinocchio", "pybullet", "mujoco")
#: mesh files pybullet reads (UrdfFindMeshFile: by the last four characters); any other
#: extension, visual or collision, fails the whole loadURDF.  MuJoCo's decoders vary by
#: version (plugins), so its formats are left to MuJoCo.
PYBULLET_FORMATS = (".stl", ".obj", ".dae", ".cdf", ".vtk")
_SCHEME = re.compile(r"^([A-Za-z][A-Za-z0-9+.-]*)://(.*)$")
_STL_VERTEX = re.compile(rb"(?i)vertex\s+(\S+)\s+(\S+)\s+(\S+)")


@dataclass(frozen=True)
class MeshRef:
    """One ``<mesh>`` of the URDF and the file it names."""

    link: str
    kind: str  # "visual" | "collision"
    filename: str  # as the URDF writes it
    path: Path  # absolute, exists


class _Missing(Exception):
    def __init__(self, problem: str, fix: str) -> None:
        super().__init__(problem)
        self.problem, self.fix = problem, fix


# ------------------------------------------------------------------------ lookup


def package_dirs(spec: RobotSpec | Path) -> list[Path]:
    """The folders a ``package://NAME/...`` mesh is looked up in, in this order:

    1. the robot folder (``spec.root``; or the folder given as a ``Path``),
    2. the URDF's folder, where robot.toml names a URDF in another folder,
    3. the parent folders of those two (``<parent>/NAME/``, or a robot folder one level
       inside its package, as ``NAME/urdf/robot.toml``),
    4. the entries of ``$ROS_PACKAGE_PATH`` (not crawled recursively as rospack does:
       each entry is a package or holds ``NAME/``),
    5. ``<prefix>/share`` for each entry of ``$AMENT_PREFIX_PATH`` (ROS 2 installs).

    Folders that do not exist are left out; each appears once.
    """
    if isinstance(spec, Path):
        return _package_dirs(spec, spec)
    return _package_dirs(spec.root, spec.urdf_path.parent)


def _package_dirs(root: Path, urdf_dir: Path) -> list[Path]:
    cands = [root, urdf_dir, root.parent, urdf_dir.parent]
    for var, sub in (("ROS_PACKAGE_PATH", ""), ("AMENT_PREFIX_PATH", "share")):
        cands += [Path(e).expanduser() / sub
                  for e in os.environ.get(var, "").split(os.pathsep) if e]
    out: list[Path] = []
    for c in cands:
        c = Path(os.path.abspath(c))
        if c not in out and c.is_dir():
            out.append(c)
    return out


def _package_xml_name(folder: Path) -> str | None:
    xml = folder / "package.xml"
    if not xml.is_file():
        return None
    try:
        el = ET.parse(xml).getroot().find("name")
    except (ET.ParseError, OSError):
        return None
    return el.text.strip() if el is not None and el.text else None


class _Resolver:
    """Turns the URDF's mesh filenames into existing absolute paths."""

    def __init__(self, urdf: Path, root: Path, mujoco_meshdir: Path | None) -> None:
        self.urdf_dir = urdf.parent
        self.dirs = _package_dirs(root, self.urdf_dir)
        self.meshdir = mujoco_meshdir
        self._roots: dict[str, list[Path]] = {}

    def package_roots(self, name: str) -> list[Path]:
        if name not in self._roots:
            roots: list[Path] = []
            for d in self.dirs:
                if d.name == name or _package_xml_name(d) == name:
                    pkg = d
                elif (d / name).is_dir():
                    pkg = d / name
                else:
                    continue
                if pkg not in roots:
                    roots.append(pkg)
            self._roots[name] = roots
        return self._roots[name]

    def find(self, filename: str) -> Path:
        """The file ``filename`` names, or :class:`_Missing` saying where it looked."""
        m = _SCHEME.match(filename)
        scheme = m.group(1).lower() if m else None
        searched: list[Path]
        if scheme == "package":
            name, _, rest = m.group(2).partition("/")  # type: ignore[union-attr]
            if not name or not rest:
                raise _Missing(f"mesh '{filename}' is not package://NAME/PATH",
                               "write package://<package>/<path> or a path relative "
                               "to the URDF")
            roots = self.package_roots(name)
            cands = [r / rest for r in roots]
            if not roots:
                searched = self.dirs
                first = self.dirs[0] if self.dirs else self.urdf_dir
                what = f"no package '{name}'"
                fix = (f"put the mesh at {first / rest} and name that folder '{name}' or "
                       f"give it a package.xml naming '{name}', add the package's parent "
                       "folder to ROS_PACKAGE_PATH, or fix the filename")
            else:
                searched = roots
                what = "not found"
                fix = f"put the mesh at {cands[0]} or fix the filename"
        elif scheme in (None, "file"):
            raw = m.group(2) if m else filename  # file:///abs/x.stl -> /abs/x.stl
            p = Path(raw)
            cands = [p if p.is_absolute() else self.urdf_dir / p]
            searched = [cands[0].parent]
            what = "not found"
            fix = f"put the mesh at {cands[0]} or fix the filename"
        else:
            raise _Missing(f"mesh '{filename}': the {scheme}:// scheme is not supported",
                           "use package://<package>/<path>, a path relative to the "
                           "URDF or an absolute path")
        if self.meshdir is not None:  # a URDF made for MuJoCo, as MuJoCo reads it
            tail = Path(m.group(2) if m else filename)
            cands += [self.meshdir / tail.name]
            if not tail.is_absolute() and scheme != "package":
                cands.insert(1, self.meshdir / tail)
            searched = [*searched, self.meshdir]
        for c in cands:
            if c.is_file():
                return Path(os.path.abspath(c))
        where = ", ".join(dict.fromkeys(str(s) for s in searched)) or "no folder"
        raise _Missing(f"mesh '{filename}': {what} (searched {where})", fix)


def _is_plain_absolute(filename: str) -> bool:
    return _SCHEME.match(filename) is None and Path(filename).is_absolute()


def _parse(urdf: Path, toml_path: Path | None) -> ET.ElementTree:
    if not urdf.is_file():
        raise RobotSpecError(toml_path or urdf, "robot.urdf" if toml_path else None,
                             f"URDF file {urdf} not found",
                             "put the URDF beside robot.toml or fix the urdf key")
    try:
        return ET.parse(urdf)
    except ET.ParseError as exc:
        raise RobotSpecError(urdf, None, f"not valid XML ({exc})", "fix the URDF") from exc


def _mujoco_meshdir(root: ET.Element, urdf_dir: Path) -> Path | None:
    comp = root.find("mujoco/compiler")
    if comp is None:
        return None
    d = comp.get("meshdir") or comp.get("assetdir")
    return Path(os.path.abspath(urdf_dir / d)) if d else None


def _mesh_elements(root: ET.Element) -> list[tuple[str, str, ET.Element]]:
    out = []
    for link in root.iter("link"):
        for kind in ("visual", "collision"):
            for part in link.findall(kind):
                out += [(link.get("name", ""), kind, el) for el in part.iter("mesh")]
    return out


def _meshes(urdf: Path, root_folder: Path, tree: ET.ElementTree,
            ) -> tuple[list[MeshRef], list[ET.Element]]:
    root = tree.getroot()
    resolver = _Resolver(urdf, root_folder, _mujoco_meshdir(root, urdf.parent))
    refs, els = [], []
    for link, kind, el in _mesh_elements(root):
        filename = (el.get("filename") or "").strip()
        where = f"link {link} {kind}"
        if not filename:
            raise RobotSpecError(urdf, where, "<mesh> has no filename",
                                 'give it filename="package://<package>/<path>" or a path')
        try:
            path = resolver.find(filename)
        except _Missing as exc:
            raise RobotSpecError(urdf, where, exc.problem, exc.fix) from None
        refs.append(MeshRef(link, kind, filename, path))
        els.append(el)
    return refs, els


def check_meshes(urdf_path: Path, toml_path: Path) -> list[MeshRef]:
    """Every mesh of the URDF with the file it names; a :class:`RobotSpecError` for the
    first one that cannot be found.  Writes nothing (robot.toml's folder is the robot
    folder :func:`package_dirs` starts from)."""
    urdf = Path(os.path.abspath(urdf_path))
    refs, _ = _meshes(urdf, Path(os.path.abspath(toml_path)).parent, _parse(urdf, toml_path))
    return refs


# ------------------------------------------------------------------- the copy


def resolved_urdf(spec: RobotSpec, engine: str | None = None) -> Path:
    """The URDF to hand to an engine: ``spec.urdf_path`` when every mesh is an absolute
    path (or there are no meshes), else a copy with absolute mesh paths in the cache.

    ``engine`` adds what one engine needs: ``"pybullet"`` checks the mesh formats it
    reads (:data:`PYBULLET_FORMATS`); ``"mujoco"`` always gets a copy when there are
    meshes (it must not strip their folders, and before 3.7 it always does): the copy
    sets ``<mujoco><compiler strippath="false" meshdir=.../>`` and names each mesh by a
    link in that meshdir with a file name of its own, so both readings find it.

    The copy lives in ``cache_dir()/urdf/<hash of the URDF's path>/<hash of its mtime
    and size>/``: a changed URDF gets a new folder (the old one is removed), and the
    copy is rewritten (temp file + rename) whenever what it would say changes (a mesh
    moved, ``ROS_PACKAGE_PATH``), so several processes may share it.
    """
    if engine is not None and engine not in ENGINES:
        raise ValueError(f"engine {engine!r} is not one of {ENGINES}")
    urdf = Path(os.path.abspath(spec.urdf_path))
    tree = _parse(urdf, None)
    refs, els = _meshes(urdf, spec.root, tree)
    if engine == "pybullet":
        for r in refs:
            ext = r.path.suffix.lower()
            if ext not in PYBULLET_FORMATS:
                raise RobotSpecError(urdf, f"link {r.link} {r.kind}",
                                     f"pybullet cannot read '{ext or r.path.name}' meshes "
                                     f"('{r.filename}')", "convert it to STL or OBJ")
    ascii_stl = {r.path for r in refs if _is_ascii_stl(r.path)}
    if not refs or (engine != "mujoco" and not ascii_stl
                    and all(_is_plain_absolute(r.filename) for r in refs)):
        return urdf

    st = urdf.stat()
    group = cache_dir() / "urdf" / _digest(str(urdf))
    folder = group / _digest(f"{st.st_mtime_ns}:{st.st_size}")
    folder.mkdir(parents=True, exist_ok=True)
    for old in group.iterdir():  # copies of earlier versions of this URDF
        if old != folder and old.is_dir():
            shutil.rmtree(old, ignore_errors=True)
    binary = {p: _binary_stl(p, urdf, folder) for p in sorted(ascii_stl)}
    files = [binary.get(r.path, r.path) for r in refs]
    root = tree.getroot()
    name = urdf.name
    if engine == "mujoco":
        files = _mujoco_links(files, folder / "mujoco-meshes")
        _mujoco_compiler(root, urdf.parent, folder / "mujoco-meshes")
        name = f"{urdf.stem}.mujoco{urdf.suffix}"
    for el, f in zip(els, files, strict=True):
        el.set("filename", str(f))
    _resolve_textures(root, _Resolver(urdf, spec.root, None))
    text = (f'<?xml version="1.0"?>\n<!-- polaris: {urdf} with its mesh paths resolved; '
            f"edit that file, this copy is rebuilt from it -->\n"
            + ET.tostring(root, encoding="unicode") + "\n")
    out = folder / name
    _write_if_changed(out, text.encode())
    return out


def _digest(s: str) -> str:
    return hashlib.sha256(s.encode()).hexdigest()[:16]


def _write_if_changed(path: Path, data: bytes) -> None:
    """``data`` into ``path`` atomically (temp file + os.replace), unless it is there."""
    try:
        if path.read_bytes() == data:
            return
    except OSError:
        pass
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _resolve_textures(root: ET.Element, resolver: _Resolver) -> None:
    """Material textures, best effort (a texture never stops a load): absolute where
    found, as written otherwise."""
    for el in root.iter("texture"):
        fn = el.get("filename")
        if fn:
            with contextlib.suppress(_Missing):
                el.set("filename", str(resolver.find(fn)))


def _mujoco_compiler(root: ET.Element, urdf_dir: Path, meshdir: Path) -> None:
    mj = root.find("mujoco")
    if mj is None:
        mj = ET.Element("mujoco")
        root.insert(0, mj)
    comp = mj.find("compiler")
    if comp is None:
        comp = ET.SubElement(mj, "compiler")
    for key in ("texturedir", "assetdir"):  # relative to the URDF, not to the copy
        d = comp.get(key)
        if d and not Path(d).is_absolute():
            comp.set(key, os.path.abspath(urdf_dir / d))
    comp.set("meshdir", str(meshdir))
    comp.set("strippath", "false")


def _mujoco_links(files: list[Path], farm: Path) -> list[Path]:
    """Each distinct mesh file as a link in ``farm`` with a file name no other mesh
    has (MuJoCo names a mesh by its file name, and before 3.7 finds it by it alone)."""
    farm.mkdir(exist_ok=True)
    names: dict[Path, Path] = {}
    taken: set[str] = set()
    for f in files:
        if f in names:
            continue
        base, k = f.name, 1
        while base.lower() in taken:
            k += 1
            base = f"{f.stem}-{k}{f.suffix}"
        taken.add(base.lower())
        link = farm / base
        names[f] = link
        try:
            if link.is_symlink() and Path(os.readlink(link)) == f:
                continue
        except OSError:
            pass
        tmp = farm / f".{base}.{uuid.uuid4().hex}.tmp"
        try:
            os.symlink(f, tmp)
        except OSError:  # no symlinks here (Windows without the right): a copy
            shutil.copyfile(f, tmp)
        os.replace(tmp, link)
    return [names[f] for f in files]


# ------------------------------------------------------------------------- STL


def _is_ascii_stl(path: Path) -> bool:
    """An ``.stl`` whose size is not that of a binary STL and that starts with "solid"."""
    if path.suffix.lower() != ".stl":
        return False
    try:
        size = path.stat().st_size
        with path.open("rb") as f:
            head = f.read(84)
    except OSError:
        return False
    if len(head) == 84 and 84 + 50 * struct.unpack_from("<I", head, 80)[0] == size:
        return False
    return head.lstrip()[:5].lower() == b"solid"


def _binary_stl(src: Path, urdf: Path, folder: Path) -> Path:
    """A binary STL copy of the ASCII STL ``src`` in ``folder/stl/`` (same file name,
    so MuJoCo names the mesh as it would have)."""
    st = src.stat()
    dst = folder / "stl" / _digest(f"{src}:{st.st_mtime_ns}:{st.st_size}") / src.name
    if dst.is_file():
        return dst
    verts = np.array(_STL_VERTEX.findall(src.read_bytes()), dtype=np.bytes_)
    try:
        v = verts.astype(np.float64).reshape(-1, 3, 3)
    except ValueError:  # a vertex count not a multiple of 3, or a non-number
        v = np.zeros((0, 3, 3))
    if len(v) == 0:
        raise RobotSpecError(urdf, None, f"mesh {src} is neither a binary nor a readable "
                             "ASCII STL", "export it again as a binary STL")
    n = np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0])
    norm = np.linalg.norm(n, axis=1, keepdims=True)
    n = np.divide(n, norm, out=np.zeros_like(n), where=norm > 0)
    rec = np.zeros(len(v), dtype=[("n", "<f4", (3,)), ("v", "<f4", (3, 3)), ("a", "<u2")])
    rec["n"], rec["v"] = n, v
    header = f"polaris: binary copy of {src.name}".encode()[:80].ljust(80, b" ")
    dst.parent.mkdir(parents=True, exist_ok=True)
    _write_if_changed(dst, header + struct.pack("<I", len(v)) + rec.tobytes())
    return dst
