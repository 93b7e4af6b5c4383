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
per-tick judge in the fake backend.  The polygon geometry is polygon.py's, a robot's
bounds (which need its kinematic model) bounds.py's.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from polaris_cli.errors import ParameterError

# the polygon geometry is polygon.py's; the hull and the sole stay importable from here
from polaris_cli.polygon import ArrayLike2, signed_distance
from polaris_cli.polygon import convex_hull as convex_hull
from polaris_cli.polygon import foot_rectangle as foot_rectangle
from polaris_cli.types import G  # one gravity for every model (types.py)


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


def _dcm_after(xi: float, segments: Sequence[tuple[float, float]], w: float, force: float,
               duration: float) -> float:
    """1-D DCM after ``segments`` of (length s, CoP m), a force ``force``/m (m/s²) acting
    for the first ``duration`` s: ``ξ̇ = ω (ξ − p) + a/ω``, exact per piece."""
    t = 0.0
    for length, p in segments:
        while length > 1e-12:
            tau, a = (min(length, duration - t), force) if t < duration else (length, 0.0)
            pe = p - a / (w * w)
            xi = pe + (xi - pe) * math.exp(w * tau)
            t += tau
            length -= tau
    return xi


def max_push_inner_foot_in_air(
    mass: float,
    z0: float,
    r_max: float,
    width: float,
    l_max: float,
    speed: float,
    t_land: float,
    t_ds: float,
    t_swing: float,
    duration: float,
    xi0: float = 0.0,
    g: float = G,
) -> tuple[float, float]:
    """Largest side push (N·s, a force held ``duration`` s) a walking robot survives when
    the foot in the air is the inner one: (standing on the stance sole's edge, stepping
    out with the stance foot).  The bound is the larger of the two.

    Pushed toward its stance foot's outside, the robot cannot step out at once (no
    cross-over).  It can stay on the stance foot, the CoP at the sole's outer edge
    ``r_max``: it survives while the DCM after the push is not past that edge.  Or the
    foot in the air lands ``t_land`` s after the push starts, ``width`` m to the
    inside, the feet share the weight for ``t_ds`` s (CoP still at the edge), then the
    stance foot lifts, so the CoP jumps to the other foot's inner edge
    (``r_max − width``), and swings for at least ``t_swing`` s at ``speed`` m/s, at
    most ``l_max`` from the other foot: captured when the DCM at touchdown is within
    ``r_max`` past the landed foot.  ``xi0``: the DCM when the push starts, m from the
    stance ankle toward the push (0: standing start; walking in place it is at least
    ``b₀`` inside, stepping.nominal_offset).  ξ is linear in the force, so each bound is
    the force that puts ξ exactly on its limit (the best over the swing time for the
    step).  Point-mass LIPM: upper bounds, far below the favourable case (the free foot
    on the pushed side, :func:`max_recoverable_push`).
    """
    mass = _positive("robot mass", mass, "kg")
    dur = _positive("push duration", duration, "s")
    r_max, l_max = _check_bounds_args(r_max, l_max)
    width = _non_negative("stance width", width, "m")
    speed = _positive("swing speed", speed, "m/s")
    t_swing = _positive("shortest swing", t_swing, "s")
    down = _non_negative("landing time", t_land, "s") + _non_negative("double support", t_ds,
                                                                      "s")
    w = omega(z0, g)

    def force(segs: tuple[tuple[float, float], ...], limit: float) -> float:
        a0 = _dcm_after(xi0, segs, w, 0.0, dur)
        return (limit - a0) / (_dcm_after(xi0, segs, w, 1.0, dur) - a0)

    stand = force(((dur, r_max),), r_max)
    step = max(force(((down, r_max), (float(T), r_max - width)),
                     min(speed * float(T), max(0.0, l_max - width)) + r_max)
               for T in np.linspace(t_swing, t_swing + 1.0, 401))
    return mass * dur * stand, mass * dur * step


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


# --------------------------------------------------------------------------- capture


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
