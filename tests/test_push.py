"""The pendulum push model (thesis §3.4.4, Table 3.5)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from polaris_cli.errors import ParameterError, PolarisError
from polaris_cli.push import (
    make_push,
    parse_direction,
    pendulum_force,
    pendulum_impulse,
    pendulum_speed,
    release_angle,
    strength_distance,
    table_3_5,
)
from polaris_cli.types import Direction, Strength, push_unit_vector


@pytest.mark.parametrize(("d", "expected_n"), [(0.30, 16), (0.40, 21), (0.50, 27)])
def test_table_3_5_forces_to_one_newton(d: float, expected_n: int) -> None:
    assert pendulum_force(d) == pytest.approx(expected_n, abs=1.0)
    assert round(pendulum_force(d)) == expected_n


def test_speed_matches_energy_conservation() -> None:
    # m g h = ½ m v², h = l (1 - cos θ): check against the height computed independently
    d, l = 0.4, 1.4  # noqa: E741
    h = l - math.sqrt(l**2 - d**2)
    assert pendulum_speed(d, l) == pytest.approx(math.sqrt(2 * 9.81 * h), rel=1e-12)


def test_force_scales_with_mass_and_inverse_dt() -> None:
    base = pendulum_force(0.3)
    assert pendulum_force(0.3, m=4.0) == pytest.approx(2 * base)
    assert pendulum_force(0.3, dt=0.05) == pytest.approx(2 * base)
    assert pendulum_impulse(0.3) == pytest.approx(base * 0.1)


def test_longer_rope_smaller_angle_same_distance() -> None:
    # same horizontal pull on a longer rope lifts the mass less -> slower
    assert pendulum_speed(0.3, 2.0) < pendulum_speed(0.3, 1.4)
    assert release_angle(0.7, 1.4) == pytest.approx(math.pi / 6)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"d": 0.0},
        {"d": -0.1},
        {"d": 1.4},
        {"d": 2.0},
        {"d": float("nan")},
        {"d": 0.3, "m": 0.0},
        {"d": 0.3, "m": -1.0},
        {"d": 0.3, "dt": 0.0},
        {"d": 0.3, "l": 0.0},
    ],
)
def test_invalid_values_raise_parameter_error(kwargs: dict[str, float]) -> None:
    with pytest.raises(ParameterError) as err:
        pendulum_force(**kwargs)
    msg = str(err.value)
    assert "\n" not in msg
    assert "must" in msg  # says the valid range
    assert isinstance(err.value, PolarisError)


def test_distance_error_names_value_and_range() -> None:
    with pytest.raises(ParameterError, match=r"d = 1\.5 m .*0 < d < l = 1\.4 m"):
        pendulum_force(1.5)


@pytest.mark.parametrize(
    ("text", "angle"),
    [
        ("back", 0.0),
        ("RIGHT", 90.0),
        (" front ", 180.0),
        ("left", 270.0),
        ("45", 45.0),
        ("-90", 270.0),
        ("-350", 10.0),
        (135, 135.0),
        (12.5, 12.5),
        ("30deg", 30.0),
        (Direction.LEFT, 270.0),
    ],
)
def test_parse_direction(text: str | float, angle: float) -> None:
    assert parse_direction(text) == pytest.approx(angle)


def test_parse_direction_rejects_a_full_turn_or_more() -> None:
    with pytest.raises(ParameterError, match=r"400 deg: give an angle in \(-360, 360\)"):
        parse_direction("400")


@pytest.mark.parametrize("bad", ["up", "", "fronte", "nan", "inf"])
def test_parse_direction_rejects_with_choices(bad: str) -> None:
    with pytest.raises(ParameterError) as err:
        parse_direction(bad)
    if bad not in ("nan", "inf"):
        for name in ("front", "back", "left", "right"):
            assert name in str(err.value)


def test_make_push_direction_force_and_impulse() -> None:
    p = make_push("right", 0.4, t_start=2.0)
    assert p.angle_deg == 90.0
    assert p.t_start == 2.0
    assert p.duration == pytest.approx(0.1)
    assert p.force == pytest.approx(pendulum_force(0.4))
    assert p.impulse == pytest.approx(pendulum_impulse(0.4))
    # a hit on the right pushes the torso to its left (+y)
    np.testing.assert_allclose(p.force_vector() / p.force, push_unit_vector(90.0), atol=1e-12)
    assert p.force_vector()[1] > 0


def test_make_push_overrides_are_used() -> None:
    p = make_push(0.0, 0.3, mass=1.0, length=1.0, dt=0.2, g=9.0)
    v = math.sqrt(2 * 9.0 * 1.0 * (1 - math.cos(math.asin(0.3))))
    assert p.force == pytest.approx(1.0 * v / 0.2)
    assert p.duration == 0.2
    with pytest.raises(ParameterError):
        make_push("back", 0.3, t_start=-1.0)


def test_strengths_and_table() -> None:
    assert strength_distance("medium") == 0.40
    assert strength_distance(Strength.STRONG) == 0.50
    with pytest.raises(ParameterError, match="light"):
        strength_distance("huge")
    table = table_3_5()
    assert [round(table[s]["force_n"]) for s in ("light", "medium", "strong")] == [16, 21, 27]
    forces = [table[s.label]["force_n"] for s in Strength]
    assert forces == sorted(forces)
