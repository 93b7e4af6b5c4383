"""RobotSpec: a robot folder (URDF + robot.toml), validated, with clear errors.

A robot is a folder with known paths (as in robot_descriptions): ``robot.toml`` and
the URDF it names.  It is found by path (``--robot path/to/folder``) or by a name that
a plugin registered (``--robot polaris``).  robot.toml keys carry their unit in the
name (``_m``, ``_s``, ``_deg``); everything here is SI.
"""

from __future__ import annotations

import math
import tomllib
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from polaris_cli.errors import ParameterError, PolarisError, RobotSpecError
from polaris_cli.servos import KNOWN_SERVOS, ServoModel, servo_model
from polaris_cli.types import WalkParams

#: joint roles the gait and the analytic IK look for
LEG_ROLES = ("hip_yaw", "hip_roll", "hip_pitch", "knee", "ankle_pitch", "ankle_roll")
ARM_ROLES = ("shoulder_pitch", "shoulder_roll", "elbow")
KNOWN_ROLES = (
    tuple(f"{s}_{r}" for s in ("left", "right") for r in LEG_ROLES + ARM_ROLES)
    + ("neck_yaw", "neck_pitch")
)
IK_KEYS = ("thdy", "thdz", "hthfz", "thigh", "shank", "ankle_height")
#: Table 3.4 parameter -> the unit suffix its robot.toml key carries
PARAM_UNITS = {
    "step_x": "m", "step_y": "m", "step_height": "m", "x_offset": "m", "y_offset": "m",
    "z_offset": "m", "step_pace": "s", "hip_pitch": "deg", "ankle_pitch": "deg",
}
#: the parameters a robot's [reach] may widen beyond its learning ranges
REACH_KEYS = ("step_x", "step_y", "step_pace")
SWING_SPEED = 0.6  # m/s, the [reach] default


@dataclass(frozen=True)
class JointSpec:
    """One actuated joint: URDF limits and the servo that drives it."""

    name: str
    role: str
    servo_id: int
    servo_model: str
    sign: int  # +1, or -1 where the servo is mounted turned 180 deg
    offset: float  # rad, servo zero minus joint zero
    lower: float  # rad
    upper: float  # rad
    effort: float  # N*m (URDF)
    velocity: float  # rad/s (URDF)


@dataclass(frozen=True)
class LegDims:
    """Analytic-IK dimensions (thesis symbols thdy, thdz, hthfz, hlkz, kalz), m."""

    thdy: float
    thdz: float
    hthfz: float
    thigh: float
    shank: float
    ankle_height: float


@dataclass(frozen=True)
class FootSpec:
    """The sole rectangle measured from the ankle axis, m."""

    length: float
    width: float
    toe: float
    heel: float


@dataclass(frozen=True)
class RobotSpec:
    """Everything the toolchain knows about one robot."""

    name: str
    root: Path
    urdf_path: Path
    description: str
    control_hz: float
    servo_voltage: float
    ik_kind: str  # "analytic" | "numerical"
    ik: LegDims | None
    frames: dict[str, str]
    foot: FootSpec
    imu_model: str
    imu_link: str
    fall_tilt: float  # rad
    ranges: dict[str, tuple[float, float]]  # Table 3.4, SI
    walk: WalkParams
    home_q: np.ndarray
    joints: tuple[JointSpec, ...]
    servo_models: dict[str, ServoModel] = field(default_factory=dict)
    #: what the leg and servos deliver (robot.toml [reach], SI), apart from the Table 3.4
    #: learning ranges: the walking engine accepts steps inside these
    reach: dict[str, tuple[float, float]] = field(default_factory=dict)
    #: m/s: the swing foot's average speed the leg delivers (the shortest swing over a
    #: distance d is d / swing_speed), robot.toml [reach] swing_speed_m_s
    swing_speed: float = 0.6

    # ------------------------------------------------------------------ lookups
    @property
    def joint_names(self) -> list[str]:
        return [j.name for j in self.joints]

    @property
    def dof(self) -> int:
        return len(self.joints)

    @property
    def lower(self) -> np.ndarray:
        return np.array([j.lower for j in self.joints])

    @property
    def upper(self) -> np.ndarray:
        return np.array([j.upper for j in self.joints])

    def index(self, role: str) -> int:
        """Position of the joint with ``role`` in the robot's joint order."""
        for i, j in enumerate(self.joints):
            if j.role == role:
                return i
        raise ParameterError(
            f"robot '{self.name}' has no joint with role '{role}' "
            f"(its roles: {', '.join(j.role for j in self.joints)})"
        )

    def leg_indices(self, side: str) -> list[int]:
        """Joint-order indices of one leg, hip yaw to ankle roll."""
        return [self.index(f"{side}_{r}") for r in LEG_ROLES]

    def clamp(self, q: np.ndarray) -> np.ndarray:
        """Joint angles limited to the URDF range: nothing outside ever leaves."""
        return np.clip(q, self.lower, self.upper)

    def check_params(self, p: WalkParams) -> WalkParams:
        """``p`` if every Table 3.4 parameter lies in this robot's range, else an error."""
        return self._check(p, lambda n: self.ranges[n], "range", "[ranges]")

    def step_range(self, name: str) -> tuple[float, float]:
        """The range the walking engine accepts for ``name``: Table 3.4's, widened to the
        robot's ``[reach]`` where it declares one."""
        lo, hi = self.ranges[name]
        if name in self.reach:
            rlo, rhi = self.reach[name]
            lo, hi = min(lo, rlo), max(hi, rhi)
        return lo, hi

    def check_step(self, p: WalkParams) -> WalkParams:
        """``p`` if the walking engine can take it (:meth:`step_range`), else an error."""
        return self._check(p, self.step_range, "reach", "[ranges] and [reach]")

    def _check(self, p: WalkParams, range_of: Any, what: str, where: str) -> WalkParams:
        for name in WalkParams.names():
            lo, hi = range_of(name)
            v = getattr(p, name)
            if not (lo - 1e-9 <= v <= hi + 1e-9) or not math.isfinite(v):
                unit = PARAM_UNITS[name]
                scale = 180 / math.pi if unit == "deg" else 1.0
                raise ParameterError(
                    f"{name} = {v * scale:.4g} {unit} is outside robot '{self.name}' {what} "
                    f"[{lo * scale:.4g}, {hi * scale:.4g}] {unit} (robot.toml {where})")
        return p

    def clip_params(self, p: WalkParams) -> WalkParams:
        """``p`` with each parameter pulled into range (for learners' proposals)."""
        kw = {n: float(np.clip(getattr(p, n), *self.ranges[n])) for n in WalkParams.names()}
        return WalkParams(**kw)

    def summary(self) -> dict[str, Any]:
        """The robot.toml side of ``polaris robot show`` (kinematics adds mass, CoM)."""
        deg = 180 / math.pi
        return {
            "name": self.name,
            "root": str(self.root),
            "urdf": str(self.urdf_path),
            "description": self.description,
            "control_hz": self.control_hz,
            "ik": self.ik_kind,
            "joints": [
                {
                    "name": j.name, "role": j.role, "servo_id": j.servo_id,
                    "servo": j.servo_model, "lower_deg": round(j.lower * deg, 2),
                    "upper_deg": round(j.upper * deg, 2), "effort_nm": j.effort,
                    "velocity_rad_s": j.velocity,
                }
                for j in self.joints
            ],
            "ranges": {
                f"{n}_{PARAM_UNITS[n]}": [
                    v * (deg if PARAM_UNITS[n] == "deg" else 1.0) for v in self.ranges[n]
                ]
                for n in WalkParams.names()
            },
        }


# ---------------------------------------------------------------------------- loading


class _Toml:
    """Typed access to a parsed robot.toml that names the key in every error."""

    def __init__(self, path: Path, data: dict[str, Any]) -> None:
        self.path, self.data = path, data

    def err(self, key: str, problem: str, fix: str) -> RobotSpecError:
        return RobotSpecError(self.path, key, problem, fix)

    def table(self, key: str, required: bool = True) -> dict[str, Any]:
        v = self.data.get(key)
        if v is None and not required:
            return {}
        if not isinstance(v, dict):
            raise self.err(key, "missing table" if v is None else "must be a table",
                           f"add a [{key}] table (see robots/polaris/robot.toml)")
        return v

    def number(self, tbl: dict[str, Any], section: str, key: str,
               default: float | None = None, positive: bool = False) -> float:
        v = tbl.get(key, default)
        if v is None:
            raise self.err(f"{section}.{key}", "missing value", f"set {key} = <number>")
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
            raise self.err(f"{section}.{key}", f"{v!r} is not a number", f"set {key} = <number>")
        if positive and v <= 0:
            raise self.err(f"{section}.{key}", f"{v} must be > 0", f"set a positive {key}")
        return float(v)

    def string(self, tbl: dict[str, Any], section: str, key: str,
               default: str | None = None) -> str:
        v = tbl.get(key, default)
        if not isinstance(v, str) or not v:
            raise self.err(f"{section}.{key}", "missing or not a string", f'set {key} = "..."')
        return v


def _read_urdf(path: Path, toml_path: Path) -> tuple[dict[str, dict[str, float]], set[str]]:
    """Revolute joints with their limits, and all link names, from the URDF."""
    if not path.is_file():
        raise RobotSpecError(toml_path, "robot.urdf", f"URDF file {path} not found",
                             "put the URDF beside robot.toml or fix the urdf key")
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as exc:
        raise RobotSpecError(path, None, f"not valid XML ({exc})", "fix the URDF") from exc
    def num(el: ET.Element, attr: str, default: float | None, where: str) -> float:
        raw = el.get(attr)
        if raw is None and default is not None:
            return default
        try:
            v = float(raw) if raw is not None else math.nan
        except ValueError:
            v = math.nan
        if not math.isfinite(v):
            raise RobotSpecError(path, where, f"{attr}='{raw}' is not a finite number",
                                 f"give {where} a numeric {attr}")
        return v

    joints: dict[str, dict[str, float]] = {}
    for j in root.iter("joint"):
        if j.get("type") not in ("revolute", "continuous"):
            continue
        lim = j.find("limit")
        where = f"joint {j.get('name', '')} limit"
        lim = lim if lim is not None else ET.Element("limit")
        row = {"lower": num(lim, "lower", -math.pi, where),
               "upper": num(lim, "upper", math.pi, where),
               "effort": num(lim, "effort", 0.0, where),
               "velocity": num(lim, "velocity", 0.0, where)}
        for k in ("effort", "velocity"):
            if row[k] < 0:  # Pinocchio rejects it with a ValueError
                raise RobotSpecError(path, where, f"{k}={row[k]:g} is negative",
                                     f"give the servo's {k} limit, >= 0")
        if row["lower"] > row["upper"]:
            raise RobotSpecError(path, where, f"lower {row['lower']:g} > upper "
                                 f"{row['upper']:g}", "swap or fix the limits")
        joints[j.get("name", "")] = row
    links = {link.get("name", "") for link in root.iter("link")}
    total = 0.0
    for link in root.iter("link"):
        inertial = link.find("inertial")
        if inertial is None:
            continue
        where = f"link {link.get('name', '')} inertial"
        mass = inertial.find("mass")
        if mass is None:  # pybullet: "Cannot load URDF file"
            raise RobotSpecError(path, where, "has no <mass>", "add <mass value=\"KG\"/>")
        m = num(mass, "value", None, where + " mass")
        if m < 0:
            raise RobotSpecError(path, where, f"mass {m:g} kg is negative",
                                 "give the link's mass in kg, >= 0")
        total += m
    if total <= 0:
        raise RobotSpecError(path, None, "the robot has no mass (no link has a positive "
                             "<inertial><mass>)", "give the links their masses in kg")
    return joints, links


def _range(t: _Toml, tbl: dict[str, Any], key: str,
           section: str = "ranges") -> tuple[float, float]:
    v = tbl.get(key)
    if (not isinstance(v, list) or len(v) != 2
            or not all(isinstance(x, int | float) and not isinstance(x, bool) for x in v)):
        raise t.err(f"{section}.{key}", f"{v!r} is not [min, max]", f"set {key} = [min, max]")
    lo, hi = float(v[0]), float(v[1])
    if lo > hi:
        raise t.err(f"{section}.{key}", f"min {lo} > max {hi}", "swap the two values")
    return lo, hi


def _param_table(t: _Toml, tbl: dict[str, Any], section: str, as_range: bool) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for name, unit in PARAM_UNITS.items():
        key = f"{name}_{unit}"
        scale = math.pi / 180 if unit == "deg" else 1.0
        if as_range:
            lo, hi = _range(t, tbl, key)
            out[name] = (lo * scale, hi * scale)
        else:
            out[name] = t.number(tbl, section, key) * scale
    return out


def load_robot_folder(folder: Path | str) -> RobotSpec:
    """Read and validate ``folder/robot.toml`` and the URDF it names."""
    folder = Path(folder)
    path = folder / "robot.toml" if folder.is_dir() else folder
    folder = path.parent
    if not path.is_file():
        raise RobotSpecError(path, None, "robot.toml not found",
                             "point --robot at a folder holding robot.toml and its URDF")
    try:
        data = tomllib.loads(path.read_text())
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise RobotSpecError(path, None, f"malformed TOML ({exc})", "fix the syntax") from exc
    t = _Toml(path, data)
    head = t.table("robot")
    name = t.string(head, "robot", "name")
    urdf_path = (folder / t.string(head, "robot", "urdf")).resolve()
    urdf_joints, urdf_links = _read_urdf(urdf_path, path)
    voltage = t.number(head, "robot", "servo_voltage", 14.8, positive=True)

    ik_kind = head.get("ik", "analytic" if "ik" in data else "numerical")
    if ik_kind not in ("analytic", "numerical"):
        raise t.err("robot.ik", f"'{ik_kind}' is not an IK kind", 'use "analytic" or "numerical"')
    dims = None
    if ik_kind == "analytic":
        ik = t.table("ik")
        dims = LegDims(**{k: t.number(ik, "ik", f"{k}_m", positive=k != "ankle_height")
                          for k in IK_KEYS})

    frames = {k: str(v) for k, v in t.table("frames").items()}
    for key in ("torso", "left_sole", "right_sole", "imu"):
        link = frames.get(key)
        if link not in urdf_links:
            raise t.err(f"frames.{key}", f"link '{link}' is not in {urdf_path.name}",
                        f"name one of its links ({', '.join(sorted(urdf_links)[:6])}, ...)")
    ft = t.table("foot")
    foot = FootSpec(*(t.number(ft, "foot", f"{k}_m", positive=True)
                      for k in ("length", "width", "toe", "heel")))
    imu = t.table("imu", required=False)
    fall = t.table("fall", required=False)
    ranges = _param_table(t, t.table("ranges"), "ranges", as_range=True)
    reach: dict[str, tuple[float, float]] = {}
    reach_tbl = t.table("reach", required=False) or {}
    for param in REACH_KEYS:
        key = f"{param}_{PARAM_UNITS[param]}"
        if key in reach_tbl:
            reach[param] = _range(t, reach_tbl, key, section="reach")
    swing_speed = t.number(reach_tbl, "reach", "swing_speed_m_s", SWING_SPEED, positive=True)
    unknown = (set(reach_tbl) - {f"{n}_{PARAM_UNITS[n]}" for n in REACH_KEYS}
               - {"source", "swing_speed_m_s"})
    if unknown:
        raise t.err(f"reach.{sorted(unknown)[0]}", "is not a reach key",
                    "use " + ", ".join(f"{n}_{PARAM_UNITS[n]}" for n in REACH_KEYS))
    walk = WalkParams(**_param_table(t, t.table("walk"), "walk", as_range=False))

    raw_joints = data.get("joints")
    if not isinstance(raw_joints, list) or not raw_joints:
        raise t.err("joints", "no [[joints]] entries", "list each actuated joint as [[joints]]")
    joints: list[JointSpec] = []
    seen_ids: set[int] = set()
    for i, jt in enumerate(raw_joints):
        key = f"joints[{i}]"
        jname = t.string(jt, key, "name")
        if jname not in urdf_joints:
            raise t.err(f"{key}.name", f"joint '{jname}' is not a revolute joint of "
                        f"{urdf_path.name}", "use a joint name from the URDF")
        role = t.string(jt, key, "role")
        if role not in KNOWN_ROLES and not role.startswith("extra_"):
            raise t.err(f"{key}.role", f"unknown role '{role}'",
                        f"use one of {', '.join(KNOWN_ROLES)} or extra_<anything>")
        model = t.string(jt, key, "servo")
        if model not in KNOWN_SERVOS:
            raise t.err(f"{key}.servo", f"unknown servo model '{model}'",
                        f"use one of {', '.join(KNOWN_SERVOS)}")
        sid = jt.get("servo_id")
        if not isinstance(sid, int) or isinstance(sid, bool) or not 0 <= sid <= 252:
            raise t.err(f"{key}.servo_id", f"{sid!r} is not a Dynamixel id", "use 0..252")
        if sid in seen_ids:
            raise t.err(f"{key}.servo_id", f"id {sid} used twice", "give each servo its own id")
        seen_ids.add(sid)
        sign = jt.get("sign", 1)
        if sign not in (1, -1):
            raise t.err(f"{key}.sign", f"{sign!r} must be 1 or -1", "set sign = 1 or -1")
        u = urdf_joints[jname]
        joints.append(JointSpec(
            jname, role, sid, model, int(sign),
            math.radians(t.number(jt, key, "offset_deg", 0.0)),
            u["lower"], u["upper"], u["effort"], u["velocity"],
        ))
    roles = [j.role for j in joints]
    dup = {r for r in roles if roles.count(r) > 1}
    if dup:
        raise t.err("joints", f"role(s) {', '.join(sorted(dup))} used twice", "one joint per role")
    if ik_kind == "analytic":
        missing = [f"{s}_{r}" for s in ("left", "right") for r in LEG_ROLES
                   if f"{s}_{r}" not in roles]
        if missing:
            raise t.err("joints", f"analytic IK needs roles {', '.join(missing)}",
                        'add them or set ik = "numerical"')

    home_tbl = t.table("home_deg", required=False)
    names = [j.name for j in joints]
    home = np.zeros(len(joints))
    for jname in home_tbl:
        if jname not in names:
            raise t.err(f"home_deg.{jname}", "not a joint in [[joints]]", "use a joint name")
        home[names.index(jname)] = math.radians(t.number(home_tbl, "home_deg", jname))
    lo, hi = np.array([j.lower for j in joints]), np.array([j.upper for j in joints])
    bad = [names[i] for i in np.flatnonzero((home < lo - 1e-9) | (home > hi + 1e-9))]
    if bad:
        raise t.err("home_deg", f"{', '.join(bad)} outside the URDF limits",
                    "choose home angles within the joint limits")

    spec = RobotSpec(
        name=name, root=folder.resolve(), urdf_path=urdf_path,
        description=str(head.get("description", "")),
        control_hz=t.number(head, "robot", "control_hz", 100.0, positive=True),
        servo_voltage=voltage, ik_kind=ik_kind, ik=dims, frames=frames, foot=foot,
        imu_model=str(imu.get("model", "phidget_spatial_precision")),
        imu_link=frames["imu"],
        fall_tilt=math.radians(t.number(fall, "fall", "tilt_deg", 50.0, positive=True)),
        ranges=ranges, reach=reach, swing_speed=swing_speed, walk=walk, home_q=home,
        joints=tuple(joints),
        servo_models={m: servo_model(m, voltage) for m in sorted(set(j.servo_model
                                                                     for j in joints))},
    )
    try:
        spec.check_params(walk)
    except PolarisError as exc:
        raise t.err("walk", str(exc), "choose [walk] values inside [ranges]") from exc
    return spec


@lru_cache(maxsize=16)
def _load_cached(folder: str, mtime: float) -> RobotSpec:
    return load_robot_folder(Path(folder))


def load_robot(ref: str | Path = "polaris") -> RobotSpec:
    """A robot by folder path, robot.toml path, or a name a plugin registered."""
    p = Path(ref).expanduser()
    looks_like_path = isinstance(ref, Path) or "/" in str(ref) or str(ref).startswith(".")
    if p.exists() or looks_like_path:
        # a missing folder stays the folder, so the error names <folder>/robot.toml
        folder = p.parent if p.is_file() or p.suffix == ".toml" else p
    else:
        from polaris_cli.plugins import get_registry

        folder = get_registry().robot_folder(str(ref))
    toml = folder / "robot.toml"
    mtime = toml.stat().st_mtime if toml.exists() else 0.0
    return _load_cached(str(folder.resolve()), mtime)

