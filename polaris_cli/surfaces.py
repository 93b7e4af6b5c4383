"""Surfaces as data: ground contact properties in TOML, chosen with ``--surface``.

A surface file looks like ``polaris_cli/data/surfaces/turf.toml``::

    [surface]
    name = "turf"
    description = "artificial turf, 4-5 cm pile (thesis section 5.4)"
    lateral_friction = 0.9          # Coulomb coefficient, sole rubber on the surface
    rolling_friction = 0.002        # m (pybullet's rolling resistance)
    spinning_friction = 0.002       # m
    contact_stiffness_n_per_m = 8.0e3   # per contact point; omit both = rigid
    contact_damping_ns_per_m = 400.0
    restitution = 0.0

    [extra]                         # optional numbers, kept in Surface.extra
    pile_depth_m = 0.045            # with pile_drag_ns_per_m: a deep surface
    pile_drag_ns_per_m = 10.0

``load_surface(ref)`` resolves, in order: a path to a ``.toml`` file, a name a plugin
registered (``registry.add_surface(name, path)``), a built-in name (concrete, carpet,
turf).  A malformed file is a :class:`ConfigError` naming the file, the key and the
fix; an unknown name is an :class:`UnknownNameError` listing the choices.

How the numbers act in pybullet (``apply_surface``): friction, stiffness and damping
are set on the ground *and* on the two feet (Bullet combines friction as the product
of the two bodies' coefficients, so the feet get 1.0 and the ground the surface's
value; stiffness and damping replace the rigid contact with a spring-damper per
contact point, 4 per foot).  ``[extra] pile_depth_m`` and ``pile_drag_ns_per_m`` make
a surface deep: a foot below the top of the pile is dragged against its horizontal
velocity, ``F = −c · v · immersion`` (backends/pybullet.py).  The built-ins, with the
deepest sole position measured while walking in place (tests/test_surfaces.py checks
the standing values):

* concrete: rigid, μ 0.9 (rubber on dry concrete); 0.25 mm penetration at 500 Hz.
* carpet: short pile, μ 0.8, k 1.6e4 N/m per point; 1.1 mm standing, 1.8 mm on one
  foot.
* turf: soft and deep (thesis §5.4: a 4-5 cm pile), μ 0.9, k 8e3 N/m per point,
  damped hard; 2.2 mm standing, 3.3 mm on one foot; pile drag 10 N·s/m over 4.5 cm,
  so a swing foot lifted less than the pile is slowed (the thesis's point that low
  steps fail on turf).  Some rolling and spinning resistance from the blades.

Where the numbers come from: material estimates, not measurements of the thesis's
surfaces.  One was revised after a run, and why: turf first had k = 2e3 N/m per point
(8 mm standing).  The robot toppled in 3.3 s walking in place because one foot on it
was softer in roll (≈ 11 N·m/rad, estimated from the measured sinkage and the 11 cm
sole width) than gravity's toppling stiffness of the robot (m·g·h ≈ 28 N·m/rad): a
surface on which Polaris could not stand on one foot, whereas the real robot walked on
turf (thesis chapter 4).  k = 8e3 gives a foot roll stiffness of about 47 N·m/rad,
1.7 × m·g·h.  Nothing else was adjusted to pass.
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path
from typing import Any

from polaris_cli.errors import ConfigError, UnknownNameError
from polaris_cli.plugins import get_registry
from polaris_cli.types import Surface

DATA = Path(__file__).parent / "data" / "surfaces"

#: TOML key -> Surface field
KEYS = {
    "lateral_friction": "lateral_friction",
    "rolling_friction": "rolling_friction",
    "spinning_friction": "spinning_friction",
    "contact_stiffness_n_per_m": "contact_stiffness",
    "contact_damping_ns_per_m": "contact_damping",
    "restitution": "restitution",
}


def builtin_names() -> list[str]:
    return sorted(p.stem for p in DATA.glob("*.toml"))


def _registered() -> dict[str, Path]:

    reg = get_registry()
    return {n: Path(reg.entries["surface"][n].target) for n in reg.names("surface")}


def surface_names() -> list[str]:
    """Every name ``--surface`` accepts (built-in and registered)."""
    return sorted(set(builtin_names()) | set(_registered()))


def parse_surface(path: Path | str, data: dict[str, Any]) -> Surface:
    """A :class:`Surface` from parsed TOML ``data``; errors name ``path`` and the key."""
    tbl = data.get("surface")
    if not isinstance(tbl, dict):
        raise ConfigError(path, "surface", "missing [surface] table",
                          "start the file with [surface] and name = \"...\"")
    name = tbl.get("name", Path(path).stem)
    if not isinstance(name, str) or not name:
        raise ConfigError(path, "surface.name", f"{name!r} is not a name", 'set name = "..."')
    kw: dict[str, Any] = {}
    for key, value in tbl.items():
        if key in ("name", "description"):
            continue
        if key not in KEYS:
            raise ConfigError(path, f"surface.{key}", "unknown key",
                              f"use one of {', '.join(KEYS)} (or put it under [extra])")
        if isinstance(value, bool) or not isinstance(value, int | float) \
                or not math.isfinite(value) or value < 0:
            raise ConfigError(path, f"surface.{key}", f"{value!r} is not a number >= 0",
                              f"set {key} = <number >= 0>")
        kw[KEYS[key]] = float(value)
    if "lateral_friction" not in kw:
        raise ConfigError(path, "surface.lateral_friction", "missing value",
                          "set lateral_friction = <number>, e.g. 0.9")
    if (kw.get("contact_stiffness", 0.0) > 0) != (kw.get("contact_damping", 0.0) > 0):
        raise ConfigError(path, "surface.contact_damping_ns_per_m",
                          "stiffness and damping must be given together",
                          "set both contact_stiffness_n_per_m and contact_damping_ns_per_m, "
                          "or neither (rigid)")
    if kw.get("restitution", 0.0) > 1.0:
        raise ConfigError(path, "surface.restitution", "must be in [0, 1]",
                          "set restitution between 0 and 1")
    extra_tbl = data.get("extra", {})
    if not isinstance(extra_tbl, dict):
        raise ConfigError(path, "extra", "must be a table", "write [extra] then key = number")
    extra: dict[str, float] = {}
    for key, value in extra_tbl.items():
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(path, f"extra.{key}", f"{value!r} is not a number",
                              f"set {key} = <number>")
        extra[key] = float(value)
    desc = tbl.get("description", "")
    return Surface(name=name, description=str(desc), extra=extra, **kw)


def read_surface_file(path: Path | str) -> Surface:
    path = Path(path)
    if not path.is_file():
        raise ConfigError(path, None, "file not found", "give a path to a surface .toml file")
    try:
        data = tomllib.loads(path.read_text())
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ConfigError(path, None, f"malformed TOML ({exc})", "fix the syntax") from exc
    return parse_surface(path, data)


def load_surface(ref: str | Path | Surface = "concrete") -> Surface:
    """A surface by TOML path, registered name or built-in name."""
    if isinstance(ref, Surface):
        return ref
    s = str(ref)
    p = Path(s).expanduser()
    if isinstance(ref, Path) or s.endswith(".toml") or "/" in s:
        return read_surface_file(p)
    reg = _registered()
    if s in reg:
        return read_surface_file(reg[s])
    builtin = DATA / f"{s}.toml"
    if builtin.is_file():
        return read_surface_file(builtin)
    raise UnknownNameError("surface", s, surface_names())


def apply_surface(p: Any, cid: int, ground: int, body: int, foot_links: tuple[int, ...],
                  surface: Surface) -> None:
    """Set the surface's contact properties on the ground and the feet (pybullet)."""
    common: dict[str, float] = {
        "rollingFriction": surface.rolling_friction,
        "spinningFriction": surface.spinning_friction,
        "restitution": surface.restitution,
    }
    soft: dict[str, float] = {}
    if surface.contact_stiffness > 0:
        soft = {"contactStiffness": surface.contact_stiffness,
                "contactDamping": surface.contact_damping}
    p.changeDynamics(ground, -1, lateralFriction=surface.lateral_friction, **common, **soft,
                     physicsClientId=cid)
    for fl in foot_links:
        p.changeDynamics(body, fl, lateralFriction=1.0, **common, **soft, physicsClientId=cid)
