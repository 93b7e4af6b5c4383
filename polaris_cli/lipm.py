"""Linear inverted pendulum, capture point and N-step capturability.

The walking engine of the thesis (§2.3.1, §3.4.1) models the robot as a point mass at
constant height ``z0`` over a massless telescopic leg whose foot is the centre of
pressure (CoP) ``p``: per horizontal axis ``ẍ = ω² (x − p)`` with ``ω = sqrt(g / z0)``
(SPEC.md: eq. 2.3 means ``g / z0``).  Its solution about a fixed pivot is
``x(t) = c1 e^{ωt} + c2 e^{−ωt}``, ``c1 = ½ (x0 + ẋ0/ω)``, ``c2 = ½ (x0 − ẋ0/ω)``
(SPEC.md corrects the printed signs of eqs. 2.8-2.9).

The divergent part ``c1`` is what a push excites.  The instantaneous capture point
(ICP, Pratt et al. 2006) ``ξ = x + ẋ/ω`` is where the CoP must go for the pendulum to
come to rest over it; if ``ξ`` leaves the support polygon the robot must step.
Koolen et al. (2012, IJRR, "Capturability-based analysis ... Part 1", eq. 26) bound
how far ``ξ`` may be from the stance ankle for the robot to stop in ``N`` steps:

    d_0 = r_max,    d_N = (d_{N-1} − r_max + l_max) · b + r_max,    b = e^{−ω Δt_s}

so ``d_N = r_max + l_max (b + b² + … + b^N)`` and ``d_∞ = r_max + l_max b / (1 − b)``.

Assumptions of those bounds (say them wherever the numbers are shown): the whole
mass is at the CoM at constant height (no angular momentum, no arms); the foot is a
disk of radius ``r_max`` around the ankle (use the ankle-to-edge distance in the push
direction); a step takes at least ``Δt_s`` and then lands instantaneously anywhere
within ``l_max`` of the stance ankle; the CoP can jump anywhere in the foot.  For an
impulse the robot is taken to stand still with the CoM above the ankle when it is hit.

Everything is SI (m, s, kg, N); the module is pure numpy and fast enough for a
per-tick judge in the fake backend.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Literal

import numpy as np

from polaris_cli.errors import ParameterError
from polaris_cli.types import G  # one gravity for every model (types.py)

if TYPE_CHECKING:
    from polaris_cli.robot import RobotSpec

ArrayLike2 = Sequence[float] | np.ndarray


def _positive(name: str, value: float, unit: str) -> float:
    value = float(value)
    if not math.isfinite(value) or value <= 0.0:
        raise ParameterError(f"{name} = {value:g} {unit} is invalid; it must be > 0 {unit}")
    return value


def _non_negative(name: str, value: float, unit: str) -> float:
    value = float(value)
    if not math.isfinite(value) or value < 0.0:
        raise ParameterError(f"{name} = {value:g} {unit} is invalid; it must be >= 0 {unit}")
    return value


# --------------------------------------------------------------------------- closed form


def omega(z0: float, g: float = G) -> float:
    """Natural frequency ω = sqrt(g / z0) (1/s) of a LIPM with CoM height ``z0``."""
    return math.sqrt(_positive("gravity g", g, "m/s^2") / _positive("CoM height z0", z0, "m"))


def lipm_coefficients(x0: float, v0: float, w: float) -> tuple[float, float]:
    """(c1, c2) of x(t) = c1 e^{ωt} + c2 e^{−ωt}; x0, v0 relative to the pivot."""
    return 0.5 * (x0 + v0 / w), 0.5 * (x0 - v0 / w)


def lipm_state(x0: float, v0: float, w: float, t: float) -> tuple[float, float]:
    """(x, ẋ) at time ``t`` about a fixed pivot at 0, from the closed form (eqs. 2.8-2.9)."""
    c1, c2 = lipm_coefficients(x0, v0, w)
    ep, em = math.exp(w * t), math.exp(-w * t)
    return c1 * ep + c2 * em, w * (c1 * ep - c2 * em)


def capture_point(x: np.ndarray | float, v: np.ndarray | float, w: float) -> np.ndarray:
    """Instantaneous capture point ξ = x + ẋ/ω (Pratt et al. 2006), any shape."""
    return np.asarray(x, dtype=float) + np.asarray(v, dtype=float) / w


# --------------------------------------------------------------------------- simulation


@dataclass
class Lipm3D:
    """Point-mass CoM over a CoP in x and y, driven by an optional horizontal force.

    ``ẍ = ω² (x − p) + F/m`` per axis.  With a constant CoP and force over a step the
    force only shifts the pivot by ``−F/(m ω²)``, so :meth:`step` is exact for
    piecewise-constant inputs (``method="exact"``); ``method="euler"`` integrates with
    semi-implicit Euler sub-steps, as a check and for inputs that vary in a tick.
    """

    z0: float
    mass: float = 6.9
    g: float = G
    com: np.ndarray = field(default_factory=lambda: np.zeros(2))  # m, world x y
    com_vel: np.ndarray = field(default_factory=lambda: np.zeros(2))  # m/s
    cop: np.ndarray = field(default_factory=lambda: np.zeros(2))  # m, support point
    t: float = 0.0

    def __post_init__(self) -> None:
        self.w = omega(self.z0, self.g)
        _positive("mass", self.mass, "kg")
        self.com = np.array(self.com, dtype=float).reshape(2)
        self.com_vel = np.array(self.com_vel, dtype=float).reshape(2)
        self.cop = np.array(self.cop, dtype=float).reshape(2)

    @property
    def capture_point(self) -> np.ndarray:
        """ξ = x + ẋ/ω in the world, x y."""
        return capture_point(self.com, self.com_vel, self.w)

    def set_cop(self, p: ArrayLike2) -> None:
        """Move the CoP (or, for a point foot, the stance ankle after a step)."""
        self.cop = np.array(p, dtype=float).reshape(2)

    def apply_impulse(self, impulse: ArrayLike2) -> None:
        """An instantaneous horizontal impulse (N·s): ẋ += J / m."""
        self.com_vel = self.com_vel + np.asarray(impulse, dtype=float).reshape(2) / self.mass

    def acceleration(self, force: ArrayLike2 | None = None) -> np.ndarray:
        """ẍ for the current state, CoP and external force (N)."""
        a = self.w**2 * (self.com - self.cop)
        if force is not None:
            a = a + np.asarray(force, dtype=float).reshape(2) / self.mass
        return a

    def step(
        self,
        dt: float,
        force: ArrayLike2 | None = None,
        method: Literal["exact", "euler"] = "exact",
        substeps: int = 100,
    ) -> None:
        """Advance ``dt`` s with the CoP and ``force`` (N, x y) held constant."""
        dt = _non_negative("time step dt", dt, "s")
        f = np.zeros(2) if force is None else np.asarray(force, dtype=float).reshape(2)
        if method == "exact":
            pivot = self.cop - f / (self.mass * self.w**2)
            rel = self.com - pivot
            ch, sh = math.cosh(self.w * dt), math.sinh(self.w * dt)
            new_rel = rel * ch + self.com_vel / self.w * sh
            self.com_vel = rel * self.w * sh + self.com_vel * ch
            self.com = pivot + new_rel
        elif method == "euler":
            if substeps < 1:
                raise ParameterError(f"substeps = {substeps} is invalid; it must be >= 1")
            h = dt / substeps
            for _ in range(substeps):
                self.com_vel = self.com_vel + h * self.acceleration(f)
                self.com = self.com + h * self.com_vel
        else:
            raise ParameterError(f"unknown LIPM integration method '{method}' (exact, euler)")
        self.t += dt


# --------------------------------------------------------------------------- capturability


def _step_decay(w: float, dt_step: float) -> float:
    return math.exp(-w * _non_negative("minimum step time dt_step", dt_step, "s"))


def _check_bounds_args(r_max: float, l_max: float) -> tuple[float, float]:
    return (
        _non_negative("foot reach r_max", r_max, "m"),
        _non_negative("step reach l_max", l_max, "m"),
    )


def capture_bounds(
    n_steps: int, w: float, r_max: float, l_max: float, dt_step: float
) -> np.ndarray:
    """[d_0, …, d_N]: largest ICP-to-ankle distance (m) capturable in 0…N steps.

    The Koolen et al. (2012) recursion, evaluated step by step.
    """
    if int(n_steps) != n_steps or n_steps < 0:
        raise ParameterError(f"n_steps = {n_steps} is invalid; it must be an integer >= 0")
    r_max, l_max = _check_bounds_args(r_max, l_max)
    b = _step_decay(w, dt_step)
    d = [r_max]
    for _ in range(int(n_steps)):
        d.append((d[-1] - r_max + l_max) * b + r_max)
    return np.array(d)


def capture_bound(
    n_steps: int | float, w: float, r_max: float, l_max: float, dt_step: float
) -> float:
    """d_N in closed form, ``r_max + l_max Σ_{k=1..N} b^k``; ``n_steps=math.inf`` gives d_∞."""
    r_max, l_max = _check_bounds_args(r_max, l_max)
    b = _step_decay(w, dt_step)
    if n_steps == math.inf:
        if b >= 1.0:  # zero step time: unbounded
            return math.inf
        return r_max + l_max * b / (1.0 - b)
    if int(n_steps) != n_steps or n_steps < 0:
        raise ParameterError(f"n_steps = {n_steps} is invalid; it must be an integer >= 0 or inf")
    n = int(n_steps)
    geometric = n * b if b >= 1.0 else b * (1.0 - b**n) / (1.0 - b)
    return r_max + l_max * geometric


def max_recoverable_impulse(
    n_steps: int | float,
    mass: float,
    z0: float,
    r_max: float,
    l_max: float,
    dt_step: float,
    g: float = G,
) -> float:
    """Largest horizontal impulse (N·s) a standing robot can be given and stop in N steps.

    Standing still with the CoM above the ankle, an impulse ``J`` gives ``ẋ = J/m`` and
    so ``ξ = J/(m ω)``: the robot is N-step capturable while ``ξ ≤ d_N``, hence
    ``J_max = m ω d_N``.  Same assumptions as :func:`capture_bound`.
    """
    mass = _positive("robot mass", mass, "kg")
    w = omega(z0, g)
    return mass * w * capture_bound(n_steps, w, r_max, l_max, dt_step)


def max_recoverable_push(
    n_steps: int | float,
    mass: float,
    z0: float,
    r_max: float,
    l_max: float,
    dt_step: float,
    duration: float,
    g: float = G,
) -> float:
    """Largest impulse ``J = F·Δ`` of a constant force held ``duration`` s that a standing
    robot stops in N steps, with its CoP at the best edge ``r_max`` while the force lasts.

    With ``ξ̇ = ω (ξ − p) + F/(mω)``, ``p = r_max`` and ``ξ(0) = 0`` the DCM after the push
    is ``ξ(Δ) = (F/(mω²) − r_max)(e^{ωΔ} − 1)``; N-step capturable while ``ξ(Δ) ≤ d_N``
    (:func:`capture_bound`, steps counted from the push's end), so
    ``J ≤ Δ m ω² (d_N / (e^{ωΔ} − 1) + r_max)``.  For N = 0 that is the instantaneous
    bound times ``ωΔ e^{ωΔ} / (e^{ωΔ} − 1)`` (1.26 for Polaris's 0.1 s); Δ → 0 gives
    :func:`max_recoverable_impulse`.  A step taken during the push is not counted, so the
    N ≥ 1 values are conservative on that count.
    """
    mass = _positive("robot mass", mass, "kg")
    dur = _positive("push duration", duration, "s")
    w = omega(z0, g)
    d_n = capture_bound(n_steps, w, r_max, l_max, dt_step)
    if d_n == math.inf:
        return math.inf
    return dur * mass * w * w * (d_n / math.expm1(w * dur) + r_max)


def min_steps_to_capture(
    icp_distance: float,
    w: float,
    r_max: float,
    l_max: float,
    dt_step: float,
    max_steps: int = 50,
) -> int | None:
    """Fewest steps N with ``icp_distance ≤ d_N``; None if even d_∞ (or max_steps) fails."""
    d = capture_bounds(max_steps, w, r_max, l_max, dt_step)
    ok = np.nonzero(float(icp_distance) <= d + 1e-12)[0]
    return int(ok[0]) if ok.size else None


# --------------------------------------------------------------------------- support polygon


def convex_hull(points: ArrayLike2 | Sequence[ArrayLike2]) -> np.ndarray:
    """Counter-clockwise convex hull (Andrew's monotone chain) of 2-D points, (k, 2)."""
    pts = np.unique(np.asarray(points, dtype=float).reshape(-1, 2), axis=0)
    if len(pts) < 3:
        return pts

    def cross(o: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
        return float((a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0]))

    lower: list[np.ndarray] = []
    for p in pts:
        while len(lower) >= 2 and cross(lower[-2], lower[-1], p) <= 0:
            lower.pop()
        lower.append(p)
    upper: list[np.ndarray] = []
    for p in pts[::-1]:
        while len(upper) >= 2 and cross(upper[-2], upper[-1], p) <= 0:
            upper.pop()
        upper.append(p)
    return np.array(lower[:-1] + upper[:-1])


def foot_rectangle(
    center: ArrayLike2,
    yaw: float = 0.0,
    front: float = 0.1,
    back: float = 0.05,
    left: float = 0.04,
    right: float = 0.04,
) -> np.ndarray:
    """Corners (4, 2) of a sole: distances from the ankle to each edge, rotated by yaw."""
    local = np.array([[front, left], [-back, left], [-back, -right], [front, -right]])
    c, s = math.cos(yaw), math.sin(yaw)
    rot = np.array([[c, -s], [s, c]])
    return local @ rot.T + np.asarray(center, dtype=float).reshape(2)


def signed_distance(point: ArrayLike2, polygon: np.ndarray) -> float:
    """Distance (m) from ``point`` to a convex polygon: negative inside, positive outside."""
    poly = convex_hull(polygon)
    p = np.asarray(point, dtype=float).reshape(2)
    if len(poly) == 1:
        return float(np.linalg.norm(p - poly[0]))
    edges = np.roll(poly, -1, axis=0) - poly
    # distance to each segment
    rel = p - poly
    lens2 = np.maximum(np.einsum("ij,ij->i", edges, edges), 1e-300)
    tt = np.clip(np.einsum("ij,ij->i", rel, edges) / lens2, 0.0, 1.0)
    nearest = poly + tt[:, None] * edges
    dist = float(np.min(np.linalg.norm(p - nearest, axis=1)))
    if len(poly) < 3:
        return dist
    inside = bool(np.all(edges[:, 0] * rel[:, 1] - edges[:, 1] * rel[:, 0] >= 0.0))
    return -dist if inside else dist


@dataclass(frozen=True)
class CaptureVerdict:
    """What the reduced-order judge saw: ICP, its margin outside support, steps needed."""

    capturable: bool
    capture_point: np.ndarray  # m, world x y
    margin: float  # m, ICP distance outside the support polygon (negative = inside)
    steps_needed: int | None  # 0 = ankle/CoP alone suffices, None = not with n_steps


def judge_capture(
    com_xy: ArrayLike2,
    com_vel_xy: ArrayLike2,
    support: np.ndarray,
    z0: float,
    n_steps: int = 0,
    l_max: float = 0.0,
    dt_step: float = 0.3,
    g: float = G,
) -> CaptureVerdict:
    """Can the LIPM stop over ``support`` (convex polygon, (k, 2)) with ``n_steps`` steps?

    The polygon replaces the foot disk of the Koolen bound (``r_max = 0`` measured from
    its edge): the ICP may lie ``l_max (b + … + b^N)`` outside it.  With ``n_steps = 0``
    this is the classic rule "capture point outside the support polygon → fall".
    """
    w = omega(z0, g)
    xi = capture_point(np.asarray(com_xy, float).reshape(2), np.asarray(com_vel_xy, float), w)
    margin = signed_distance(xi, support)
    outside = max(margin, 0.0)
    steps = min_steps_to_capture(outside, w, 0.0, l_max, dt_step, max_steps=int(n_steps))
    return CaptureVerdict(steps is not None, xi, margin, steps)


def is_capturable(
    com_xy: ArrayLike2,
    com_vel_xy: ArrayLike2,
    support: np.ndarray,
    z0: float,
    n_steps: int = 0,
    l_max: float = 0.0,
    dt_step: float = 0.3,
    g: float = G,
) -> bool:
    """True unless the capture point is beyond reach: see :func:`judge_capture`."""
    return judge_capture(com_xy, com_vel_xy, support, z0, n_steps, l_max, dt_step, g).capturable


# --------------------------------------------------------------------------- a robot's bounds


def ray_to_polygon(origin: ArrayLike2, direction: ArrayLike2, polygon: np.ndarray) -> float:
    """Distance (m) from ``origin`` (inside a convex polygon) to its edge along ``direction``."""
    poly = convex_hull(polygon)
    o = np.asarray(origin, dtype=float).reshape(2)
    u = np.asarray(direction, dtype=float).reshape(2)
    u = u / np.linalg.norm(u)
    best = math.inf
    for a, b in zip(poly, np.roll(poly, -1, axis=0), strict=True):
        e = b - a
        den = u[0] * e[1] - u[1] * e[0]
        if abs(den) < 1e-12:
            continue
        rel = a - o
        t = (rel[0] * e[1] - rel[1] * e[0]) / den  # along the ray
        s = (rel[0] * u[1] - rel[1] * u[0]) / den  # along the edge
        if t >= 0 and -1e-12 <= s <= 1 + 1e-12:
            best = min(best, t)
    return 0.0 if best == math.inf else float(best)


@dataclass(frozen=True)
class RobotBounds:
    """The N-step capturability limits of one robot, with the values they came from."""

    robot: str
    mass: float  # kg
    z0: float  # m, CoM height above the soles in the walking stance
    omega: float  # 1/s
    dt_step: float  # s, the shortest step_pace in robot.toml
    #: side hit -> r_max, l_max, J0, J1, J2, J_inf (instantaneous), finite_r_max,
    #: finite_l_max, F0, F1, F2, F_inf (a force held push_duration)
    by_direction: dict[str, dict[str, float]]
    push_duration: float = 0.1  # s

    def impulse(self, direction: str, n_steps: int | float) -> float:
        key = "J_inf" if n_steps == math.inf else f"J{int(n_steps)}"
        return self.by_direction[direction][key]


def robot_bounds(spec: RobotSpec, steps: Sequence[int] = (0, 1, 2),
                 push_duration: float = 0.1) -> RobotBounds:
    """Largest impulse (N·s) Polaris-like ``spec`` survives with 0, 1, 2, ∞ steps, per side hit.

    ``J*`` (instantaneous impulse): mass and the CoM from Pinocchio at the home pose;
    ``r_max`` = distance from the CoM's ground point to the edge of the home support
    polygon (both feet) along the push; ``l_max`` = how far the Table 3.4 step ranges
    (step_x, step_y) reach along the push; ``dt_step`` = the shortest step_pace.
    ``F*`` (the push we deliver: a force held ``push_duration`` s, CoP at the best edge
    while it lasts, :func:`max_recoverable_push`): the step reach is the robot's
    ``[reach]``; for side pushes the robot stands on one foot (walking), so ``r_max`` is
    half the foot's width and the free foot steps out from the stance foot
    (``2 y_offset`` + the lateral reach): the favourable case, the free foot on the
    pushed side.  Standing start, point-mass LIPM at constant height: upper bounds.
    """
    from polaris_cli.kinematics import Kinematics
    from polaris_cli.types import Direction, push_unit_vector

    kin = Kinematics(spec)
    q = spec.home_q
    com = kin.com(q)
    z0 = kin.home_com_height()
    mass = kin.total_mass()
    poly = kin.support_polygon(q)
    w = omega(z0)
    dt_step = spec.ranges["step_pace"][0]
    sx = max(abs(v) for v in spec.ranges["step_x"])
    sy = max(abs(v) for v in spec.ranges["step_y"])
    # the finite push: the robot's reach, and one foot under it for side pushes (walking)
    rx = max(abs(v) for v in spec.step_range("step_x"))
    ry = 2.0 * spec.walk.y_offset + max(abs(v) for v in spec.step_range("step_y"))
    half_width = 0.5 * spec.foot.width
    out: dict[str, dict[str, float]] = {}
    for d in Direction:
        u = push_unit_vector(d.value)[:2]
        r_max = ray_to_polygon(com[:2], u, poly)
        l_max = min(sx / abs(u[0]) if abs(u[0]) > 1e-9 else math.inf,
                    sy / abs(u[1]) if abs(u[1]) > 1e-9 else math.inf)
        row = {"r_max_m": r_max, "l_max_m": l_max}
        for n in (*steps, math.inf):
            key = "J_inf" if n == math.inf else f"J{n}"
            row[key] = max_recoverable_impulse(n, mass, z0, r_max, l_max, dt_step)
        lateral = abs(u[1]) > abs(u[0])
        fr = half_width if lateral else r_max
        fl = ry if lateral else rx
        row.update({"finite_r_max_m": fr, "finite_l_max_m": fl})
        for n in (*steps, math.inf):
            key = "F_inf" if n == math.inf else f"F{n}"
            row[key] = max_recoverable_push(n, mass, z0, fr, fl, dt_step, push_duration)
        out[d.label] = row
    return RobotBounds(spec.name, mass, z0, w, dt_step, out, push_duration)
