"""LIPM closed form, capture point and the Koolen et al. (2012) capturability bounds."""

from __future__ import annotations

import math

import numpy as np
import pytest

from polaris_cli.errors import ParameterError
from polaris_cli.lipm import (
    Lipm3D,
    capture_bound,
    capture_bounds,
    capture_point,
    is_capturable,
    judge_capture,
    lipm_coefficients,
    lipm_state,
    max_recoverable_impulse,
    min_steps_to_capture,
    omega,
)
from polaris_cli.polygon import convex_hull, foot_rectangle, signed_distance
from polaris_cli.types import G

# z0 = g/16 gives ω = 4 /s exactly; a step time ln2/4 gives b = e^{-ωΔt} = 1/2
Z0 = G / 16.0
W = 4.0
DT_HALF = math.log(2.0) / 4.0


def test_omega() -> None:
    assert omega(Z0) == pytest.approx(W)
    assert omega(1.0, g=9.0) == pytest.approx(3.0)
    with pytest.raises(ParameterError, match="z0"):
        omega(0.0)
    with pytest.raises(ParameterError, match="z0"):
        omega(-0.3)


def test_coefficients_signs_and_closed_form() -> None:
    c1, c2 = lipm_coefficients(0.1, 0.2, W)
    assert (c1, c2) == pytest.approx((0.075, 0.025))
    x, v = lipm_state(0.1, 0.2, W, 0.0)
    assert (x, v) == pytest.approx((0.1, 0.2))
    t = 0.37
    x, v = lipm_state(0.1, 0.2, W, t)
    assert x == pytest.approx(0.075 * math.exp(W * t) + 0.025 * math.exp(-W * t))
    # it satisfies ẍ = ω² x (central difference)
    h = 1e-4
    xp, _ = lipm_state(0.1, 0.2, W, t + h)
    xm, _ = lipm_state(0.1, 0.2, W, t - h)
    assert (xp - 2 * x + xm) / h**2 == pytest.approx(W**2 * x, rel=1e-5)
    assert (xp - xm) / (2 * h) == pytest.approx(v, rel=1e-6)


def test_exact_and_fine_euler_agree_with_force() -> None:
    a = Lipm3D(z0=0.45, mass=6.9, com=[0.01, -0.02], com_vel=[0.1, 0.05], cop=[0.0, 0.0])
    b = Lipm3D(z0=0.45, mass=6.9, com=[0.01, -0.02], com_vel=[0.1, 0.05], cop=[0.0, 0.0])
    f = np.array([21.0, -5.0])
    for _ in range(10):
        a.step(0.01, force=f)
        b.step(0.01, force=f, method="euler", substeps=400)
    for _ in range(20):
        a.step(0.01)
        b.step(0.01, method="euler", substeps=400)
    np.testing.assert_allclose(a.com, b.com, rtol=1e-3, atol=1e-6)
    np.testing.assert_allclose(a.com_vel, b.com_vel, rtol=1e-3, atol=1e-6)
    assert a.t == pytest.approx(0.3)


def test_force_pushes_com_along_force() -> None:
    # standing exactly over the CoP, a +x force must accelerate the CoM by F/m in +x
    m = Lipm3D(z0=0.45, mass=2.0)
    np.testing.assert_allclose(m.acceleration([4.0, 0.0]), [2.0, 0.0])
    m.step(0.1, force=[4.0, 0.0])
    assert m.com[0] > 0 and m.com_vel[0] > 0
    assert m.com[1] == pytest.approx(0.0) and m.com_vel[1] == pytest.approx(0.0)


def test_capture_point_is_where_the_pendulum_stops() -> None:
    x0 = np.array([0.05, -0.03])
    v0 = -W * x0  # ξ = x0 + v0/ω = 0: on the CoP
    assert capture_point(x0, v0, W) == pytest.approx([0.0, 0.0])
    m = Lipm3D(z0=Z0, com=x0, com_vel=v0)
    m.step(2.0)
    assert np.linalg.norm(m.com) < 1e-4 and np.linalg.norm(m.com_vel) < 1e-3
    # ξ just beyond the CoP: diverges in that direction
    m = Lipm3D(z0=Z0, com=[0.0, 0.0], com_vel=[0.02, 0.0])
    m.step(2.0)
    assert m.com[0] > 0.5


def test_impulse_changes_velocity() -> None:
    m = Lipm3D(z0=0.45, mass=4.0)
    m.apply_impulse([2.0, -1.0])
    np.testing.assert_allclose(m.com_vel, [0.5, -0.25])


def test_recursion_hand_computed() -> None:
    # r_max = 0.1, l_max = 0.3, b = 1/2:
    # d0 = 0.1; d1 = 0.3*0.5+0.1 = 0.25; d2 = (0.25-0.1+0.3)*0.5+0.1 = 0.325;
    # d3 = (0.325-0.1+0.3)*0.5+0.1 = 0.3625; d_inf = 0.1 + 0.3*0.5/0.5 = 0.4
    d = capture_bounds(3, W, 0.1, 0.3, DT_HALF)
    np.testing.assert_allclose(d, [0.1, 0.25, 0.325, 0.3625])
    for n, dn in enumerate(d):
        assert capture_bound(n, W, 0.1, 0.3, DT_HALF) == pytest.approx(dn)
    assert capture_bound(math.inf, W, 0.1, 0.3, DT_HALF) == pytest.approx(0.4)
    long = capture_bounds(60, W, 0.1, 0.3, DT_HALF)
    assert np.all(np.diff(long[:20]) > 0) and np.all(np.diff(long) >= 0)
    assert long[-1] == pytest.approx(0.4, abs=1e-12)


def test_infinite_bound_is_the_fixed_point() -> None:
    w, r, l, dt = omega(0.45), 0.06, 0.05, 0.3  # noqa: E741
    b = math.exp(-w * dt)
    d_inf = capture_bound(math.inf, w, r, l, dt)
    assert (d_inf - r + l) * b + r == pytest.approx(d_inf)
    assert d_inf == pytest.approx(l * b / (1 - b) + r)


def test_max_recoverable_impulse_hand_computed() -> None:
    # m = 2 kg, ω = 4: J = m ω d_N = 8 d_N
    assert max_recoverable_impulse(0, 2.0, Z0, 0.1, 0.3, DT_HALF) == pytest.approx(0.8)
    assert max_recoverable_impulse(2, 2.0, Z0, 0.1, 0.3, DT_HALF) == pytest.approx(2.6)
    assert max_recoverable_impulse(math.inf, 2.0, Z0, 0.1, 0.3, DT_HALF) == pytest.approx(3.2)
    with pytest.raises(ParameterError):
        max_recoverable_impulse(1, 0.0, Z0, 0.1, 0.3, DT_HALF)
    with pytest.raises(ParameterError):
        max_recoverable_impulse(-1, 2.0, Z0, 0.1, 0.3, DT_HALF)
    with pytest.raises(ParameterError):
        max_recoverable_impulse(1.5, 2.0, Z0, 0.1, 0.3, DT_HALF)
    with pytest.raises(ParameterError, match="r_max"):
        max_recoverable_impulse(1, 2.0, Z0, -0.1, 0.3, DT_HALF)


def _one_step_recovery(v0: float, r: float, l: float, dt_step: float) -> bool:  # noqa: E741
    """Simulate Koolen's best 1-step strategy and say whether the LIPM comes to rest."""
    m = Lipm3D(z0=Z0, mass=1.0, com_vel=[v0, 0.0])
    m.set_cop([r, 0.0])  # CoP at the foot edge, toward the push
    for _ in range(100):
        m.step(dt_step / 100)
    ankle = np.array([l, 0.0])  # step as far as allowed
    xi = m.capture_point
    m.set_cop(ankle + np.clip(xi - ankle, -r, r))  # the CoP as close to ξ as the foot allows
    m.step(3.0)
    return bool(np.linalg.norm(m.com_vel) < 1e-3)


def test_one_step_bound_matches_simulation() -> None:
    r, l, dt = 0.1, 0.3, DT_HALF  # noqa: E741
    v1 = W * capture_bound(1, W, r, l, dt)
    assert _one_step_recovery(0.99 * v1, r, l, dt)
    assert not _one_step_recovery(1.01 * v1, r, l, dt)
    v0 = W * capture_bound(0, W, r, l, dt)
    assert 0.99 * v0 < v1  # stepping helps


def test_min_steps_to_capture() -> None:
    assert min_steps_to_capture(0.05, W, 0.1, 0.3, DT_HALF) == 0
    assert min_steps_to_capture(0.2, W, 0.1, 0.3, DT_HALF) == 1
    assert min_steps_to_capture(0.3, W, 0.1, 0.3, DT_HALF) == 2
    assert min_steps_to_capture(0.35, W, 0.1, 0.3, DT_HALF) == 3
    assert min_steps_to_capture(0.41, W, 0.1, 0.3, DT_HALF) is None


def test_polygon_helpers() -> None:
    sq = np.array([[1, 1], [-1, 1], [-1, -1], [1, -1], [0, 0]], dtype=float)
    hull = convex_hull(sq)
    assert len(hull) == 4
    assert signed_distance([0, 0], hull) == pytest.approx(-1.0)
    assert signed_distance([3, 0], hull) == pytest.approx(2.0)
    assert signed_distance([2, 2], hull) == pytest.approx(math.sqrt(2))
    foot = foot_rectangle([0.0, 0.0], yaw=math.pi / 2, front=0.1, back=0.05, left=0.04, right=0.04)
    # rotated 90°: the toe points along +y
    assert signed_distance([0.0, 0.099], foot) < 0
    assert signed_distance([0.099, 0.0], foot) > 0


def test_judge_capture_with_and_without_steps() -> None:
    foot = foot_rectangle([0.0, 0.0], front=0.1, back=0.05, left=0.04, right=0.04)
    # at rest over the ankle: fine
    assert is_capturable([0.0, 0.0], [0.0, 0.0], foot, Z0)
    # ξ = v/ω = 0.5/4 = 0.125 > 0.1 toe: falls without a step
    v = judge_capture([0.0, 0.0], [0.5, 0.0], foot, Z0)
    assert not v.capturable and v.margin == pytest.approx(0.025)
    # one step of up to 0.3 m reaches 0.3*b = 0.15 beyond the toe
    v1 = judge_capture([0.0, 0.0], [0.5, 0.0], foot, Z0, n_steps=1, l_max=0.3, dt_step=DT_HALF)
    assert v1.capturable and v1.steps_needed == 1
    # sideways the foot is narrower
    assert not is_capturable([0.0, 0.0], [0.0, 0.2], foot, Z0)
    assert is_capturable([0.0, 0.0], [0.0, 0.15], foot, Z0)


def test_polaris_sample_bounds_are_ordered() -> None:
    # a robot like Polaris: 6.9 kg, CoM 0.45 m, toe 0.1 m ahead of the ankle, 5 cm steps
    js = [max_recoverable_impulse(n, 6.9, 0.45, 0.1, 0.05, 0.3) for n in (0, 1, 2)]
    j_inf = max_recoverable_impulse(math.inf, 6.9, 0.45, 0.1, 0.05, 0.3)
    assert js[0] < js[1] < js[2] < j_inf
    assert js[0] == pytest.approx(6.9 * omega(0.45) * 0.1)


# ---------------------------------------------------------------- finite pushes (by hand)


def test_a_finite_push_at_the_zero_step_bound_leaves_the_dcm_on_the_edge():
    """Integrate ξ̇ = ω(ξ − r) + F/(mω) through the push by hand (Euler, fine steps): at
    F = J0/Δ the DCM ends exactly on the CoP edge r, so the robot can still stop."""
    from polaris_cli.lipm import max_recoverable_push

    m, z0, r, dur = 6.9, 0.417, 0.10, 0.1
    w = omega(z0)
    J = max_recoverable_push(0, m, z0, r, 0.05, 0.125, dur)
    F = J / dur
    xi, n = 0.0, 100_000
    h = dur / n
    for _ in range(n):
        xi += h * (w * (xi - r) + F / (m * w))
    assert xi == pytest.approx(r, rel=1e-4)


def test_the_finite_push_bounds_by_hand():
    from polaris_cli.lipm import max_recoverable_impulse, max_recoverable_push

    m, z0, r, reach, dt, dur = 6.9, 0.417, 0.10, 0.05, 0.125, 0.1
    w = omega(z0)
    wd = w * dur
    j0 = max_recoverable_impulse(0, m, z0, r, reach, dt)
    # 0 steps: the instantaneous bound times ωΔ e^{ωΔ} / (e^{ωΔ} − 1) (1.26 at ωΔ = 0.485)
    assert max_recoverable_push(0, m, z0, r, reach, dt, dur) == pytest.approx(
        j0 * wd * math.exp(wd) / math.expm1(wd))
    assert wd * math.exp(wd) / math.expm1(wd) == pytest.approx(1.26, abs=0.01)
    # 1 step: ξ(Δ) = (F/(mω²) − r)(e^{ωΔ} − 1) must not pass d_1 = r + l e^{−ω dt}
    d1 = r + reach * math.exp(-w * dt)
    j1 = max_recoverable_push(1, m, z0, r, reach, dt, dur)
    assert (j1 / dur / (m * w * w) - r) * math.expm1(wd) == pytest.approx(d1)
    # a short push tends to the instantaneous impulse
    assert max_recoverable_push(1, m, z0, r, reach, dt, 1e-6) == pytest.approx(
        max_recoverable_impulse(1, m, z0, r, reach, dt), rel=1e-4)


def test_inner_foot_in_the_air_by_hand():
    """Pushed toward the stance foot's outside with the other foot in the air: by hand
    (Euler), the largest force of each choice puts the DCM exactly on its limit: the
    stance sole's edge after the push (standing), or ``r`` past where the stepping foot
    lands (stepping out once the inner foot is down); the step's favourable limit (no
    stance width, an instant swing, a lift-off at the push's end) is the 1-step bound."""
    from polaris_cli.lipm import max_push_inner_foot_in_air, max_recoverable_push

    m, z0, r, width, reach, dur = 6.9, 0.417, 0.055, 0.11, 0.26, 0.1
    w = omega(z0)
    _, fav = max_push_inner_foot_in_air(m, z0, r, 0.0, reach, 1e6, dur, 0.0, 0.125, dur)
    assert fav == pytest.approx(max_recoverable_push(1, m, z0, r, reach, 0.125, dur), rel=1e-9)

    def euler(j: float, until: float, cop, xi0: float = 0.0) -> float:  # noqa: ANN001
        xi, t, h = xi0, 0.0, 1e-5
        while t < until - 1e-12:
            xi += h * (w * (xi - cop(t)) + (j / dur if t < dur else 0.0) / (m * w))
            t += h
        return xi

    stand, step = max_push_inner_foot_in_air(m, z0, r, width, reach, 0.6, 0.04, 0.065, 0.08,
                                             dur)
    assert euler(stand, dur, lambda t: r) == pytest.approx(r, abs=2e-4)
    slack = max(min(0.6 * T, reach - width) + r
                - euler(step, 0.105 + T, lambda t: r if t < 0.105 else r - width)
                for T in np.linspace(0.08, 1.08, 401))
    assert slack == pytest.approx(0.0, abs=2e-4)
    assert stand == pytest.approx(max_recoverable_push(0, m, z0, r, reach, 0.125, dur),
                                  rel=1e-3)
    # the DCM starting inside helps both; a wider stance or a slower swing hurts the step
    walking = max_push_inner_foot_in_air(m, z0, r, width, reach, 0.6, 0.04, 0.065, 0.08, dur,
                                         xi0=-0.02)
    assert walking[0] > stand and walking[1] > step
    assert max_push_inner_foot_in_air(m, z0, r, 0.15, reach, 0.6, 0.04, 0.065, 0.08,
                                      dur)[1] < step
    assert max_push_inner_foot_in_air(m, z0, r, width, reach, 0.4, 0.04, 0.065, 0.08,
                                      dur)[1] < step
    assert step < fav / 2
