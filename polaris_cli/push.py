"""The pendulum push model of thesis §3.4.4 (eqs. 3.27-3.32).

The RoboCup push challenge hits the walking robot with a 2 kg mass on a rope, pulled
back a horizontal distance ``d`` and released.  The thesis turns that into a force for
the simulator: the mass falls from the angle ``θ = asin(d / l)``, reaches the bottom
with ``v = sqrt(2 g l (1 − cos θ))`` (energy conservation, eqs. 3.28-3.30) and is
stopped in ``Δt`` (eq. 3.31), so the mean force is ``F = m v / Δt`` (eq. 3.32).  With
m = 2 kg, l = 1.4 m, Δt = 0.1 s the release distances 30 / 40 / 50 cm give the
16 / 21 / 27 N of Table 3.5.  The simulator applies ``F`` for ``Δt`` at the bottom of
the torso, horizontally, in the push's direction (``types.push_unit_vector``).

Sized to the robot.  The thesis's pendulum is Polaris's (6.9 kg, 95 cm).  A robot's
robot.toml ``[push]`` (``RobotSpec.push``) may declare its own pendulum or ask for
``scale = "delta_v"``; :func:`robot_pendulum` resolves it to the :class:`Pendulum`
every push of that robot is made with (the force model, the pendulum body, the
protocol's three distances, the detector's default strength cuts, ``polaris
bounds``).  A robot that declares no ``[push]`` gets the thesis's pendulum unchanged:
Polaris's figures stay the thesis's, bit for bit.  Where the pendulum body meets the
torso, and where the force model pushes, come from the robot's torso link
(:func:`torso_box`: its collision box in the URDF), not from Polaris's numbers.

Everything here is SI (m, kg, s, N); the CLI converts ``--dist 40`` (cm) before calling.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import TYPE_CHECKING

from polaris_cli.errors import ParameterError, RobotSpecError
from polaris_cli.types import THESIS_DISTANCES, Direction, G, Push, Strength

if TYPE_CHECKING:
    from polaris_cli.robot import RobotSpec

#: the thesis's pendulum (§3.4.4; SPEC.md: 1.4 m of rope reproduces Table 3.5)
DEFAULT_MASS = 2.0  # kg
DEFAULT_LENGTH = 1.4  # m
DEFAULT_DT = 0.1  # s, time the mass takes to stop against the torso
DEFAULT_DISTANCES = THESIS_DISTANCES
#: kg: Polaris as the thesis gives it (§2.1), the robot the thesis's pushes were sized
#: for; ``[push] scale = "delta_v"`` gives another robot the Δv they give this mass
THESIS_ROBOT_MASS = 6.9

#: names accepted for a direction, besides an angle in degrees
DIRECTION_NAMES: dict[str, float] = {d.label: d.value for d in Direction}


def _positive(name: str, value: float, unit: str) -> float:
    value = float(value)
    if not math.isfinite(value) or value <= 0.0:
        raise ParameterError(f"{name} = {value:g} {unit} is invalid; it must be > 0 {unit}")
    return value


def release_angle(d: float, l: float = DEFAULT_LENGTH) -> float:  # noqa: E741 - thesis symbol
    """θ = asin(d / l) in rad: the rope's angle when pulled back ``d`` metres (eq. 3.28)."""
    l = _positive("rope length l", l, "m")  # noqa: E741
    d = float(d)
    if not math.isfinite(d) or not 0.0 < d < l:
        raise ParameterError(
            f"release distance d = {d:g} m is invalid; it must satisfy 0 < d < l = {l:g} m"
        )
    return math.asin(d / l)


def pendulum_speed(d: float, l: float = DEFAULT_LENGTH, g: float = G) -> float:  # noqa: E741
    """Speed (m/s) of the mass at the bottom of its swing, released ``d`` m back (eq. 3.28).

    From m g l (1 − cos θ) = ½ m v² (eqs. 3.29-3.30): the mass cancels.
    """
    theta = release_angle(d, l)
    g = _positive("gravity g", g, "m/s^2")
    return math.sqrt(2.0 * g * l * (1.0 - math.cos(theta)))


def pendulum_impulse(
    d: float,
    m: float = DEFAULT_MASS,
    l: float = DEFAULT_LENGTH,  # noqa: E741
    g: float = G,
) -> float:
    """Momentum m·v (N·s) the mass carries into the torso: what a fully plastic hit gives."""
    m = _positive("pendulum mass m", m, "kg")
    return m * pendulum_speed(d, l, g)


def pendulum_force(
    d: float,
    m: float = DEFAULT_MASS,
    l: float = DEFAULT_LENGTH,  # noqa: E741
    dt: float = DEFAULT_DT,
    g: float = G,
) -> float:
    """Mean force (N) of the hit, F = m v / Δt (eq. 3.32): 16 / 21 / 27 N at 30 / 40 / 50 cm."""
    dt = _positive("contact time dt", dt, "s")
    return pendulum_impulse(d, m, l, g) / dt


def parse_direction(text: str | float | Direction) -> float:
    """A direction as its thesis angle in degrees, in [0, 360).

    Accepts a side name (``front``, ``back``, ``left``, ``right``, any case), a
    :class:`Direction`, or an angle in degrees (number or numeric string; 0 = back,
    90 = right, 180 = front, 270 = left; in (-360, 360), wrapped into [0, 360)).
    """
    if isinstance(text, Direction):
        return text.value
    if isinstance(text, int | float) and not isinstance(text, bool):
        angle = float(text)
    else:
        key = str(text).strip().lower()
        if key in DIRECTION_NAMES:
            return DIRECTION_NAMES[key]
        try:
            angle = float(key.removesuffix("deg").strip())
        except ValueError:
            choices = ", ".join(DIRECTION_NAMES)
            raise ParameterError(
                f"unknown push direction '{text}'; use one of {choices} "
                "or an angle in degrees (0 = back, 90 = right, 180 = front, 270 = left)"
            ) from None
    if not math.isfinite(angle):
        raise ParameterError(f"push direction {angle} deg is not a finite angle")
    if not -360.0 < angle < 360.0:  # 400 is more likely a typo than 40
        raise ParameterError(f"push direction {angle:g} deg: give an angle in (-360, 360) "
                             "(0 = back, 90 = right, 180 = front, 270 = left)")
    return angle % 360.0


def strength_distance(strength: Strength | str) -> float:
    """Release distance (m) of a strength class: light 0.30, medium 0.40, strong 0.50."""
    if isinstance(strength, Strength):
        return strength.value
    key = str(strength).strip().lower()
    for s in Strength:
        if s.label == key:
            return s.value
    raise ParameterError(
        f"unknown push strength '{strength}'; use one of {', '.join(s.label for s in Strength)}"
    )


def make_push(
    direction: str | float | Direction,
    distance_m: float,
    t_start: float = 0.0,
    *,
    mass: float | None = None,
    length: float | None = None,
    dt: float = DEFAULT_DT,
    g: float = G,
    robot: RobotSpec | str | None = None,
) -> Push:
    """The :class:`Push` a pendulum released ``distance_m`` back delivers on one side.

    The pendulum is ``robot``'s (:func:`robot_pendulum`: a spec, or a name or folder
    :func:`polaris_cli.robot.load_robot` takes), else the thesis's; ``mass`` and
    ``length`` given win over either.  The force acts for ``dt`` (the same Δt the force
    was computed with), so the impulse the simulator delivers equals ``m·v`` of the
    pendulum.
    """
    t_start = float(t_start)
    if not math.isfinite(t_start) or t_start < 0.0:
        raise ParameterError(f"push start time t_start = {t_start:g} s is invalid; it must be >= 0")
    angle = parse_direction(direction)
    if mass is None or length is None:
        pend = robot_pendulum(robot) if robot is not None else THESIS_PENDULUM
        mass = pend.mass if mass is None else mass
        length = pend.rope if length is None else length
    force = pendulum_force(distance_m, mass, length, dt, g)
    return Push(angle_deg=angle, force=force, duration=float(dt), t_start=t_start)


def table_3_5(
    mass: float = DEFAULT_MASS,
    length: float = DEFAULT_LENGTH,
    dt: float = DEFAULT_DT,
    g: float = G,
) -> dict[str, dict[str, float]]:
    """The three thesis push strengths with distance, speed, impulse and force."""
    out: dict[str, dict[str, float]] = {}
    for s in Strength:
        out[s.label] = {
            "distance_m": s.value,
            "speed_m_s": pendulum_speed(s.value, length, g),
            "impulse_n_s": pendulum_impulse(s.value, mass, length, g),
            "force_n": pendulum_force(s.value, mass, length, dt, g),
        }
    return out


# --------------------------------------------------------------------------- per robot


@dataclass(frozen=True)
class Pendulum:
    """The pendulum one robot is pushed with, resolved (SI): what :func:`make_push`,
    the backends' pendulum body, the protocol's distances and the detector's default
    strength cuts use.  ``distances`` are light, medium, strong."""

    mass: float  # kg, after any scaling
    rope: float  # m
    distances: tuple[float, float, float]  # m
    hit_height: float | None = None  # m above the torso origin; None = torso box middle
    scale: str = "none"
    declared_mass: float = DEFAULT_MASS  # kg, robot.toml [push] mass_kg (before scaling)
    dt: float = DEFAULT_DT

    def impulse(self, d: float, g: float = G) -> float:
        """m·v (N·s) of this pendulum released ``d`` m back."""
        return pendulum_impulse(d, self.mass, self.rope, g)

    def force(self, d: float, g: float = G) -> float:
        """Mean force (N) over ``dt`` of this pendulum released ``d`` m back."""
        return pendulum_force(d, self.mass, self.rope, self.dt, g)

    def distance(self, strength: Strength | str) -> float:
        """Release distance (m) of a strength class on this robot."""
        light = strength_distance(strength)  # the thesis's: names the class, or raises
        return self.distances[DEFAULT_DISTANCES.index(light)]

    def strength_of(self, distance: float) -> Strength:
        """The strength class whose distance is nearest ``distance`` m."""
        i = min(range(3), key=lambda k: abs(self.distances[k] - distance))
        return list(Strength)[i]

    @property
    def is_thesis(self) -> bool:
        return (self.mass, self.rope, self.distances) == (DEFAULT_MASS, DEFAULT_LENGTH,
                                                          DEFAULT_DISTANCES)

    def describe(self) -> str:
        """One line: ``2 kg, 1.4 m rope, 30/40/50 cm`` (+ the Δv scaling)."""
        cm = "/".join(f"{100 * d:g}" for d in self.distances)
        text = f"{self.mass:.3g} kg, {self.rope:g} m rope, {cm} cm"
        if self.scale == "delta_v":
            text += (f" ({self.declared_mass:g} kg x M/{THESIS_ROBOT_MASS:g} kg: Polaris's "
                     "Δv)")
        return text

    def to_dict(self) -> dict[str, object]:
        return {"mass_kg": self.mass, "rope_m": self.rope, "distances_m": list(self.distances),
                "hit_height_m": self.hit_height, "scale": self.scale,
                "declared_mass_kg": self.declared_mass, "contact_time_s": self.dt}


#: the thesis's pendulum (§3.4.4): what a robot without robot.toml [push] is pushed with
THESIS_PENDULUM = Pendulum(DEFAULT_MASS, DEFAULT_LENGTH, DEFAULT_DISTANCES)


def _load(robot: RobotSpec | str) -> RobotSpec:
    if isinstance(robot, str | Path):
        from polaris_cli.robot import load_robot

        return load_robot(robot)
    return robot


def _urdf_key(spec: RobotSpec) -> tuple[str, float]:
    p = Path(spec.urdf_path)
    return str(p), (p.stat().st_mtime if p.exists() else 0.0)


_MASS: dict[tuple[str, float, str], float] = {}


def robot_mass(robot: RobotSpec | str) -> float:
    """The robot's mass (kg): the sum of its URDF links' ``<mass>`` (what Pinocchio's
    ``Kinematics.total_mass`` sums too; 6.902 kg on Polaris), read once per URDF file.

    Read from the XML, not by building a Pinocchio model (70 ms): detector defaults are
    made while a serial IMU streams, and a 70 ms stall there broke the bus calibration
    (session 8: the serve-sim push test read the front push as another side)."""
    import xml.etree.ElementTree as ET

    spec = _load(robot)
    key = (*_urdf_key(spec), spec.name)
    if key not in _MASS:
        root = ET.parse(spec.urdf_path).getroot()
        _MASS[key] = sum(float(m.get("value", 0.0)) for link in root.iter("link")
                         for inertial in link.findall("inertial")
                         for m in inertial.findall("mass"))
    return _MASS[key]


def robot_pendulum(robot: RobotSpec | str) -> Pendulum:
    """The pendulum ``robot`` is pushed with: robot.toml ``[push]`` (``RobotSpec.push``).

    No ``[push]``: the thesis's, :data:`THESIS_PENDULUM` (2 kg, 1.4 m, 30/40/50 cm).
    ``scale = "delta_v"``: the declared (default the thesis's) pendulum with its mass
    times ``M / 6.9 kg`` (``M`` the robot's URDF mass, :func:`robot_mass`), so each
    release distance changes this robot's velocity by m·v/M as much as it changes
    Polaris's: pushes comparable across robots by their effect, not their size.
    """
    spec = _load(robot)
    ps = getattr(spec, "push", None)
    if ps is None:
        return THESIS_PENDULUM
    mass = ps.mass_kg
    if ps.scale == "delta_v":
        mass = ps.mass_kg * (robot_mass(spec) / THESIS_ROBOT_MASS)
    pend = Pendulum(mass, ps.rope_m, tuple(ps.distances_m), ps.hit_height_m, ps.scale,  # type: ignore[arg-type]
                    ps.mass_kg)
    return THESIS_PENDULUM if pend == THESIS_PENDULUM else pend


# --------------------------------------------------------------------------- the torso


@dataclass(frozen=True)
class TorsoBox:
    """The torso link's collision geometry as a box in the torso frame (m): ``size``
    (depth x, width y, height z) and ``center``, from the URDF (:func:`torso_box`)."""

    size: tuple[float, float, float]
    center: tuple[float, float, float]
    link: str = "torso"

    @property
    def mid_height(self) -> float:
        """Height of the box's middle above the torso origin: where the pendulum body
        meets the torso by default (our reading of the RoboCup rule "the torso")."""
        return self.center[2]

    @property
    def bottom(self) -> float:
        """Height of the box's bottom above the torso origin: where the force model
        pushes (the thesis: "at the bottom of the torso"); 0 on Polaris."""
        return self.center[2] - 0.5 * self.size[2]

    def standoff(self, angle_deg: float) -> float:
        """Distance (m) from the torso origin back against the push to the face that a
        hit on side ``angle_deg`` meets: half the depth (± the box's x offset) for
        front / back hits, half the width for side hits."""
        c = math.cos(math.radians(angle_deg))
        if abs(c) > 0.7:
            return 0.5 * self.size[0] - math.copysign(1.0, c) * self.center[0]
        s = math.sin(math.radians(angle_deg))
        return 0.5 * self.size[1] - math.copysign(1.0, s) * self.center[1]


def _xyz(raw: str | None, where: str, path: Path) -> tuple[float, float, float]:
    if raw is None:
        return (0.0, 0.0, 0.0)
    try:
        v = tuple(float(x) for x in raw.split())
    except ValueError:
        v = ()
    if len(v) != 3 or not all(math.isfinite(x) for x in v):
        raise RobotSpecError(path, where, f"'{raw}' is not three numbers", "fix the URDF")
    return v  # type: ignore[return-value]


def _rpy(r: float, p: float, y: float) -> list[list[float]]:
    """URDF ``rpy`` as a rotation matrix: R = Rz(y) Ry(p) Rx(r)."""
    cr, sr, cp, sp = math.cos(r), math.sin(r), math.cos(p), math.sin(p)
    cy, sy = math.cos(y), math.sin(y)
    return [[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr]]


@lru_cache(maxsize=32)
def _torso_box_cached(path_s: str, mtime: float, link: str) -> TorsoBox | None:
    path = Path(path_s)
    el = next((lk for lk in ET.parse(path).getroot().iter("link")
               if lk.get("name") == link), None)
    parts: list[tuple[tuple[float, float, float], list[float]]] = []  # (centre, half size)
    for col in [] if el is None else el.findall("collision"):
        geom = col.find("geometry")
        shape = None if geom is None else next(iter(geom), None)
        where = f"link {link} collision"
        if shape is None:
            continue
        if shape.tag == "box":
            half = [0.5 * v for v in _xyz(shape.get("size"), where + " box", path)]
        elif shape.tag in ("cylinder", "sphere"):
            try:
                r = float(shape.get("radius", "nan"))
                ln = float(shape.get("length", "nan")) if shape.tag == "cylinder" else 2 * r
            except ValueError:
                r = ln = math.nan
            if not (math.isfinite(r) and math.isfinite(ln) and r >= 0 and ln >= 0):
                raise RobotSpecError(path, where, f"the {shape.tag} needs a radius"
                                     + (" and a length" if shape.tag == "cylinder" else "")
                                     + " >= 0", "fix the URDF")
            half = [r, r, 0.5 * ln]
        else:
            continue  # a mesh: its size is not in the URDF
        origin = col.find("origin")
        c = _xyz(None if origin is None else origin.get("xyz"), where + " origin", path)
        rpy = _xyz(None if origin is None else origin.get("rpy"), where + " origin", path)
        if any(rpy):  # a turned shape: the axis-aligned box around it
            R = _rpy(*rpy)
            half = [sum(abs(R[i][k]) * half[k] for k in range(3)) for i in range(3)]
        parts.append((c, half))
    if not parts:
        return None
    if len(parts) == 1:  # one shape: its own numbers, exactly
        c, half = parts[0]
        return TorsoBox((2 * half[0], 2 * half[1], 2 * half[2]), c, link)
    lo = [min(c[k] - h[k] for c, h in parts) for k in range(3)]
    hi = [max(c[k] + h[k] for c, h in parts) for k in range(3)]
    return TorsoBox((hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]),
                    (0.5 * (lo[0] + hi[0]), 0.5 * (lo[1] + hi[1]), 0.5 * (lo[2] + hi[2])), link)


def torso_box(robot: RobotSpec | str, required: bool = True) -> TorsoBox | None:
    """The robot's torso (robot.toml ``[frames] torso``) as a box in its own frame, from
    the URDF's ``<collision>`` geometry of that link: a box as given, a cylinder or a
    sphere as the box around it, several as the box around them all (meshes are not
    read).  On Polaris: 0.12 x 0.20 x 0.26 m centred 0.13 m above the torso origin.
    None, or with ``required`` a RobotSpecError, when the link has no such geometry."""
    spec = _load(robot)
    link = spec.frames.get("torso", "torso")
    box = _torso_box_cached(*_urdf_key(spec), link)
    if box is None and required:
        raise RobotSpecError(spec.urdf_path, f"link {link} collision",
                             "has no box, cylinder or sphere collision geometry, so the "
                             "pendulum body's contact point and standoff are unknown",
                             "give the torso link a <collision><geometry><box size=...>, or "
                             "use --push-model force")
    return box


def contact_height(robot: RobotSpec | str, pendulum: Pendulum | None = None) -> float:
    """m above the torso origin where the pendulum body meets the torso: robot.toml
    ``[push] hit_height_m``, else the torso box's mid-height (0.13 m on Polaris)."""
    pend = pendulum or robot_pendulum(robot)
    if pend.hit_height is not None:
        return pend.hit_height
    box = torso_box(robot)
    assert box is not None
    return box.mid_height


def force_height(robot: RobotSpec | str) -> float:
    """m above the torso origin where the force model pushes: the torso box's bottom
    (the thesis's "bottom of the torso"; 0.0 on Polaris, whose torso origin is there),
    the torso origin itself when the torso has no box, cylinder or sphere collision."""
    box = torso_box(robot, required=False)
    return 0.0 if box is None else box.bottom
