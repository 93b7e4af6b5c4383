"""The LIPM relation of DCM stepping: the steady offset makes walking in place periodic."""

from __future__ import annotations

import math

import pytest

from polaris_cli.stepping import nominal_offset


@pytest.mark.parametrize("T", [0.2, 0.325, 0.5])
def test_the_nominal_offset_repeats_the_step(T):
    y, w = 0.055, 4.85
    b = nominal_offset(y, w, T, "left")  # the left foot lands at +y; stance at -y
    assert b[0] == 0.0 and b[1] < 0  # inside the new (left) foot, toward the stance
    # the DCM starts b inside the old stance (right, at -y), diverges about it for T, and
    # must arrive b inside the new foot: -y + |b| e^{wT} = y - |b|
    assert -y + abs(b[1]) * math.exp(w * T) == pytest.approx(y - abs(b[1]))
    assert nominal_offset(y, w, T, "right")[1] == pytest.approx(-b[1])
