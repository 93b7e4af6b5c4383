"""`polaris bounds`: the robot's capturability limits from its own numbers."""

import json
import math

import numpy as np
import pytest

from polaris_cli.bounds import robot_bounds
from polaris_cli.polygon import ray_to_polygon
from polaris_cli.robot import load_robot
from polaris_cli.testing import run_cli


def test_ray_to_polygon_square() -> None:
    sq = np.array([[1.0, 1.0], [-1.0, 1.0], [-1.0, -1.0], [1.0, -1.0]])
    assert ray_to_polygon([0, 0], [1, 0], sq) == pytest.approx(1.0)
    assert ray_to_polygon([0.5, 0], [1, 0], sq) == pytest.approx(0.5)
    assert ray_to_polygon([0, 0], [1, 1], sq) == pytest.approx(math.sqrt(2))


def test_polaris_bounds_follow_the_recursion_by_hand() -> None:
    b = robot_bounds(load_robot("polaris"))
    assert 6.76 < b.mass < 7.04
    w = math.sqrt(9.81 / b.z0)
    decay = math.exp(-w * 0.125)
    for side, row in b.by_direction.items():
        r, lm = row["r_max_m"], row["l_max_m"]
        d0 = r
        d1 = (d0 - r + lm) * decay + r
        d2 = (d1 - r + lm) * decay + r
        dinf = r + lm * decay / (1 - decay)
        for key, d in (("J0", d0), ("J1", d1), ("J2", d2), ("J_inf", dinf)):
            assert row[key] == pytest.approx(b.mass * w * d, rel=1e-9), (side, key)
        assert row["J0"] < row["J1"] < row["J2"] < row["J_inf"]
    # the batteries sit on the back, so the CoM is behind the foot centre: a hit on the
    # front (pushing backwards) leaves less heel than a hit on the back leaves toe
    assert b.by_direction["front"]["r_max_m"] < b.by_direction["back"]["r_max_m"]


def test_a_side_push_with_the_inner_foot_in_the_air_is_bounded_far_below_one_step() -> None:
    """Polaris: with the inner foot in the air the best (standing on the stance sole's
    edge, here) is about half the favourable 1-step bound; from a standing start the
    protocol's 50 cm push is beyond it, from the walk's DCM offset within it."""
    b = robot_bounds(load_robot("polaris"))
    for side in ("left", "right"):
        row = b.by_direction[side]
        assert row["F_inner"] == pytest.approx(row["F0"], rel=1e-3)
        assert row["F_inner"] < b.pushes["50cm"] < row["F_inner_walking"] < row["F1"] / 1.5
    assert "F_inner" not in b.by_direction["front"]
    assert b.beyond_inner(b.pushes["50cm"]) == []
    assert b.beyond_inner(3.5) == ["right", "left"]


def test_bounds_cli_json() -> None:
    out = run_cli("bounds", "--json", timeout=120)
    assert out.returncode == 0, out.stderr
    doc = json.loads(out.stdout)
    assert set(doc["directions"]) == {"front", "back", "left", "right"}
    assert doc["thesis_push_impulses_ns"]["50cm"] == pytest.approx(2.69, abs=0.01)
    assert doc["protocol_pushes"]["50cm"]["beyond_inner_foot_in_the_air"] == []
