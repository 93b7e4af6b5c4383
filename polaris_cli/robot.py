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
from dataclasses import dataclass, field, replace
from functools import cached_property, lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from polaris_cli.errors import ParameterError, PolarisError, RobotSpecError
from polaris_cli.imu_models import imu_model_names
from polaris_cli.servos import ServoModel, servo_model, servo_names
from polaris_cli.types import LEG_ROLES, THESIS_DISTANCES, LegDims, WalkParams
from polaris_cli.urdf import check_meshes

__all__ = ["LEG_ROLES", "LegDims", "RobotSpec", "JointSpec", "load_robot", "load_robot_folder"]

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
    #: +1 when the URDF axis points along the role's axis in the torso frame (yaw +z,
    #: roll +x, pitch +y), -1 when it points the other way (a ROBOTIS-OP style flipped
    #: pitch): the analytic IK's angles are multiplied by it
    axis_sign: int = 1
    #: the servo's Position P / D Gain registers (protocol 2.0 units, KPP = P/128 and
    #: KPD = D/16): robot.toml ``[servo_gains]`` or the joint's ``p_gain`` / ``d_gain``,
    #: else the servo model's factory value.  The physics backends' servo model, the
    #: gait's sag feed-forward and the serial backend (which writes them) all read these.
    p_gain: float = 850.0
    d_gain: float = 0.0


@dataclass(frozen=True)
class FootSpec:
    """The sole rectangle measured from the ankle axis, m."""

    length: float
    width: float
    toe: float
    heel: float


#: robot.toml [push] scale values: "none" the pendulum as declared (default the
#: thesis's), "delta_v" its mass scaled so each push changes this robot's velocity as
#: much as it changes Polaris's (6.9 kg, the thesis's robot)
PUSH_SCALES = ("none", "delta_v")


@dataclass(frozen=True)
class PushSpec:
    """The pendulum the push protocol hits this robot with (robot.toml ``[push]``), SI.

    A robot that declares no ``[push]`` gets the thesis's pendulum unchanged (§3.4.4,
    Table 3.5): 2 kg on a 1.4 m rope released 30 / 40 / 50 cm (light / medium /
    strong), so Polaris's figures stay the thesis's and another robot's results say
    plainly that it took the thesis's pushes (often far beyond a smaller robot's
    capturability: ``polaris bounds``).  A robot may declare its own pendulum
    (``mass_kg``, ``rope_m``, ``distances_m``) and/or ``scale = "delta_v"``: the
    pendulum's mass is then multiplied by ``M_robot / 6.9 kg`` so that each push gives
    this robot the velocity change m·v/M it gives Polaris (equal Δv; polaris_cli.push.
    robot_pendulum resolves it).  ``hit_height_m``: where the pendulum body meets the
    torso, m above the torso origin (None: the torso link's collision box mid-height).
    """

    mass_kg: float = 2.0
    rope_m: float = 1.4
    distances_m: tuple[float, float, float] = THESIS_DISTANCES
    hit_height_m: float | None = None
    scale: str = "none"


def _frozen(a: np.ndarray) -> np.ndarray:
    a.flags.writeable = False
    return a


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
    #: the pendulum the push protocol uses on this robot (robot.toml [push])
    push: PushSpec = field(default_factory=PushSpec)

    # ------------------------------------------------------------------ lookups
    def position_gains(self, p_gain: float | None = None,
                       d_gain: float | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Per joint (P, D) register values: the robot's (robot.toml), or ``p_gain`` /
        ``d_gain`` for every joint where given (a backend option, for gain experiments)."""
        p = np.array([j.p_gain if p_gain is None else p_gain for j in self.joints], float)
        d = np.array([j.d_gain if d_gain is None else d_gain for j in self.joints], float)
        return p, d

    @property
    def joint_names(self) -> list[str]:
        return [j.name for j in self.joints]

    @property
    def dof(self) -> int:
        return len(self.joints)

    @cached_property
    def lower(self) -> np.ndarray:
        """Joint lower limits, joint order (read-only: built once, read every tick)."""
        return _frozen(np.array([j.lower for j in self.joints]))

    @cached_property
    def upper(self) -> np.ndarray:
        """Joint upper limits, joint order (read-only)."""
        return _frozen(np.array([j.upper for j in self.joints]))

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
        # the ufuncs, not np.clip: called twice a tick, np.clip's dispatch was most of it
        return np.minimum(np.maximum(q, self.lower), self.upper)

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
        """``p`` if the walking engine can take it (:meth:`step_range`), else an error.

        Steps already accepted are remembered (a strategy that re-plans every tick hands
        the engine the same parameters each time; NaN never compares equal, so it is
        always checked)."""
        ok = self._steps_ok
        if p in ok:
            return p
        self._check(p, self.step_range, "reach", "[ranges] and [reach]")
        if len(ok) >= 4096:
            ok.clear()
        ok.add(p)
        return p

    @cached_property
    def _steps_ok(self) -> set[WalkParams]:
        return set()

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
                    "servo": j.servo_model, "axis_sign": j.axis_sign,
                    "p_gain": j.p_gain, "d_gain": j.d_gain,
                    "lower_deg": round(j.lower * deg, 2),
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


def _rpy_matrix(r: float, p: float, y: float) -> np.ndarray:
    """URDF ``rpy``: R = Rz(y) Ry(p) Rx(r)."""
    cr, sr, cp, sp, cy, sy = (math.cos(r), math.sin(r), math.cos(p), math.sin(p),
                              math.cos(y), math.sin(y))
    return np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                     [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                     [-sp, cp * sr, cp * cr]])


def _floats(raw: str | None, n: int, default: tuple[float, ...]) -> tuple[float, ...] | None:
    if raw is None:
        return default
    try:
        v = tuple(float(x) for x in raw.split())
    except ValueError:
        return None
    return v if len(v) == n and all(math.isfinite(x) for x in v) else None


def _joint_axes(root: ET.Element, path: Path, torso: str | None = None
                ) -> dict[str, np.ndarray]:
    """Every revolute joint's axis (unit, 3) in the torso link's frame at the zero pose.

    The URDF gives each axis in its joint's frame; the frames chain through the joints'
    ``<origin rpy>`` from the root link, so the axis a role means (a hip pitch about the
    torso's y) is only visible after composing them.  ``torso`` None: the root link."""
    parent_of: dict[str, tuple[str, np.ndarray]] = {}
    local: dict[str, tuple[str, np.ndarray]] = {}
    for j in root.iter("joint"):
        name = j.get("name", "")
        par, child = j.find("parent"), j.find("child")
        if par is None or child is None:
            continue
        origin = j.find("origin")
        rpy = _floats(origin.get("rpy") if origin is not None else None, 3, (0.0, 0.0, 0.0))
        if rpy is None:
            raise RobotSpecError(path, f"joint {name} origin", "rpy is not three numbers",
                                 'write rpy="R P Y" in radians')
        R = _rpy_matrix(*rpy)
        parent_of[child.get("link", "")] = (par.get("link", ""), R)
        if j.get("type") in ("revolute", "continuous"):
            ax_el = j.find("axis")
            axis = _floats(ax_el.get("xyz") if ax_el is not None else None, 3, (1.0, 0.0, 0.0))
            if axis is None or math.hypot(*axis) < 1e-9:
                raise RobotSpecError(path, f"joint {name} axis", "xyz is not a 3-vector",
                                     'write <axis xyz="X Y Z"/> with a non-zero vector')
            local[name] = (par.get("link", ""), R @ (np.array(axis) / math.hypot(*axis)))

    def to_root(link: str) -> np.ndarray:
        R, seen = np.eye(3), set()
        while link in parent_of and link not in seen:
            seen.add(link)
            link, Rj = parent_of[link]
            R = Rj @ R
        return R

    base = to_root(torso) if torso else np.eye(3)
    return {n: base.T @ to_root(par) @ a for n, (par, a) in local.items()}


#: the torso-frame axis index (0 x, 1 y, 2 z) each joint role turns about
def role_axis(role: str) -> int | None:
    """0, 1, 2 for the x, y, z axis ``role`` turns about; None for ``extra_`` roles."""
    if role.startswith("extra_"):
        return None
    if role.endswith("yaw"):
        return 2
    if role.endswith("roll"):
        return 0
    return 1  # pitch, knee, elbow


#: |cos| between a joint's URDF axis and its role's axis: numerical IK accepts tilted
#: axes (a hip yaw leaning 25 deg still yaws), the analytic IK's formula needs them exact
AXIS_COS = {"numerical": 0.9, "analytic": 1.0 - 1e-6}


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
    check_meshes(path, toml_path)  # a missing mesh: one line now, not a crash later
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


def _axis_sign(t: _Toml, key: str, jname: str, role: str, axis: np.ndarray,
               ik_kind: str) -> int:
    """+1/-1: the joint's URDF axis along or against its role's torso axis; a joint
    turning about another axis than its role says is an error (it would walk wrong
    silently: a hip pitch about x is a hip roll)."""
    i = role_axis(role)
    if i is None:
        return 1
    c = float(axis[i])
    if abs(c) < AXIS_COS[ik_kind]:
        want = "xyz"[i]
        got = ", ".join(f"{v:.3g}" for v in axis)
        fix = (f"fix the joint's <axis> (or its <origin rpy>) in the URDF, or give it the "
               f"role that turns about ({got})")
        if ik_kind == "analytic" and abs(c) >= AXIS_COS["numerical"]:
            fix = 'the analytic IK needs axes exactly along x, y, z; set ik = "numerical"'
        raise t.err(f"{key}.role", f"joint '{jname}' turns about ({got}) in the torso "
                    f"frame, not about {want} as role '{role}' needs", fix)
    return 1 if c > 0 else -1


def _push_spec(t: _Toml, tbl: dict[str, Any]) -> PushSpec:
    """robot.toml ``[push]`` (optional): the robot's pendulum, defaults the thesis's."""
    known = ("mass_kg", "rope_m", "distances_m", "hit_height_m", "scale")
    unknown = sorted(set(tbl) - set(known))
    if unknown:
        raise t.err(f"push.{unknown[0]}", "is not a [push] key", f"use {', '.join(known)}")
    d = PushSpec()
    mass = t.number(tbl, "push", "mass_kg", d.mass_kg, positive=True)
    rope = t.number(tbl, "push", "rope_m", d.rope_m, positive=True)
    dists = tbl.get("distances_m", list(d.distances_m))
    if (not isinstance(dists, list) or len(dists) != 3
            or not all(isinstance(x, int | float) and not isinstance(x, bool)
                       and math.isfinite(x) for x in dists)):
        raise t.err("push.distances_m", f"{dists!r} is not three numbers",
                    "set distances_m = [light, medium, strong] release distances in m")
    dists = [float(x) for x in dists]
    if not 0 < dists[0] < dists[1] < dists[2] < rope:
        raise t.err("push.distances_m", f"{dists} must increase within (0, rope_m = "
                    f"{rope:g}) m", "give light < medium < strong, each shorter than the rope")
    height = None
    if "hit_height_m" in tbl:
        height = t.number(tbl, "push", "hit_height_m")
    scale = tbl.get("scale", d.scale)
    if scale not in PUSH_SCALES:
        raise t.err("push.scale", f"{scale!r} is not a push scaling",
                    f"use one of {', '.join(repr(s) for s in PUSH_SCALES)}")
    return PushSpec(mass, rope, (dists[0], dists[1], dists[2]), height, scale)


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
    imu_model = str(imu.get("model", "phidget_spatial_precision"))

    if imu_model not in (imu_known := imu_model_names()):
        raise t.err("imu.model", f"unknown IMU model '{imu_model}'",
                    f"use one of {', '.join(imu_known)}")
    fall = t.table("fall", required=False)
    push = _push_spec(t, t.table("push", required=False))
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

    axes = _joint_axes(ET.parse(urdf_path).getroot(), urdf_path, frames["torso"])
    gains = t.table("servo_gains", required=False) or {}
    if set(gains) - {"p", "d", "source"}:
        raise t.err(f"servo_gains.{sorted(set(gains) - {'p', 'd', 'source'})[0]}",
                    "is not a servo_gains key", "use p, d (Position P / D Gain registers)")
    gain_p = t.number(gains, "servo_gains", "p", positive=True) if "p" in gains else None
    gain_d = t.number(gains, "servo_gains", "d") if "d" in gains else None
    if gain_d is not None and gain_d < 0:
        raise t.err("servo_gains.d", f"{gain_d:g} must be >= 0", "set d = 0 or more")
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
        if model not in (known := servo_names()):  # the registry's servo kind
            raise t.err(f"{key}.servo", f"unknown servo model '{model}'",
                        f"use one of {', '.join(known)}")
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
        sm = servo_model(model, voltage)  # its factory gains are the default
        p_gain = t.number(jt, key, "p_gain", sm.p_gain_default if gain_p is None else gain_p,
                          positive=True)
        d_gain = t.number(jt, key, "d_gain", sm.d_gain_default if gain_d is None else gain_d)
        if d_gain < 0:
            raise t.err(f"{key}.d_gain", f"{d_gain:g} must be >= 0", "set d_gain = 0 or more")
        joints.append(JointSpec(
            jname, role, sid, model, int(sign),
            math.radians(t.number(jt, key, "offset_deg", 0.0)),
            u["lower"], u["upper"], u["effort"], u["velocity"],
            axis_sign=_axis_sign(t, key, jname, role, axes[jname], ik_kind),
            p_gain=p_gain, d_gain=d_gain,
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
        imu_model=imu_model,
        imu_link=frames["imu"],
        fall_tilt=math.radians(t.number(fall, "fall", "tilt_deg", 50.0, positive=True)),
        push=push,
        ranges=ranges, reach=reach, swing_speed=swing_speed, walk=walk, home_q=home,
        joints=tuple(joints),
        servo_models={m: servo_model(m, voltage) for m in sorted(set(j.servo_model
                                                                     for j in joints))},
    )
    try:
        spec.check_params(walk)
    except PolarisError as exc:
        raise t.err("walk", str(exc), "choose [walk] values inside [ranges]") from exc
    legs = {j.name for j in joints
            if any(j.role == f"{s}_{r}" for s in ("left", "right") for r in LEG_ROLES)}
    if len(legs) == 2 * len(LEG_ROLES) and not legs & set(home_tbl):
        from polaris_cli.kinematics import stance_pose

        try:
            spec = replace(spec, home_q=stance_pose(spec))
        except PolarisError as exc:
            raise t.err("home_deg", f"the [walk] stance has no leg pose ({exc})",
                        "set the leg joints in [home_deg] or bring [walk] z_offset_m and "
                        "y_offset_m within the legs' reach") from exc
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

