"""The pendulum push model of thesis §3.4.4 (eqs. 3.27-3.32).

The RoboCup push challenge hits the walking robot with a 2 kg mass on a rope, pulled
back a horizontal distance ``d`` and released.  The thesis turns that into a force for
the simulator: the mass falls from the angle ``θ = asin(d / l)``, reaches the bottom
with ``v = sqrt(2 g l (1 − cos θ))`` (energy conservation, eqs. 3.28-3.30) and is
stopped in ``Δt`` (eq. 3.31), so the mean force is ``F = m v / Δt`` (eq. 3.32).  With
m = 2 kg, l = 1.4 m, Δt = 0.1 s the release distances 30 / 40 / 50 cm give the
16 / 21 / 27 N of Table 3.5.  The simulator applies ``F`` for ``Δt`` at the bottom of
the torso, horizontally, in the push's direction (``types.push_unit_vector``).

Everything here is SI (m, kg, s, N); the CLI converts ``--dist 40`` (cm) before calling.
"""

from __future__ import annotations

import math

from polaris_cli.errors import ParameterError
from polaris_cli.types import Direction, G, Push, Strength

#: the thesis's pendulum (§3.4.4; SPEC.md: 1.4 m of rope reproduces Table 3.5)
DEFAULT_MASS = 2.0  # kg
DEFAULT_LENGTH = 1.4  # m
DEFAULT_DT = 0.1  # s, time the mass takes to stop against the torso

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
    mass: float = DEFAULT_MASS,
    length: float = DEFAULT_LENGTH,
    dt: float = DEFAULT_DT,
    g: float = G,
) -> Push:
    """The :class:`Push` a pendulum released ``distance_m`` back delivers on one side.

    The force acts for ``dt`` (the same Δt the force was computed with), so the
    impulse the simulator delivers equals ``m·v`` of the pendulum.
    """
    t_start = float(t_start)
    if not math.isfinite(t_start) or t_start < 0.0:
        raise ParameterError(f"push start time t_start = {t_start:g} s is invalid; it must be >= 0")
    angle = parse_direction(direction)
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
