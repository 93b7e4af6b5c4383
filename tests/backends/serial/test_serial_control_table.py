"""Control tables are data: every model loads under both protocols with sane contents."""

from __future__ import annotations

import math

import pytest

from polaris_cli.backends.serial.backend import STATUS_REGS
from polaris_cli.backends.serial.control_table import load_table, models, table_for_number
from polaris_cli.errors import UnknownNameError

NUMBERS = {
    ("MX-28", 1.0): 29,
    ("MX-28", 2.0): 30,
    ("MX-64", 1.0): 310,
    ("MX-64", 2.0): 311,
    ("MX-106", 1.0): 320,
    ("MX-106", 2.0): 321,
    ("XM430-W350", 2.0): 1020,  # the X series speak protocol 2.0 only
    ("XM540-W270", 2.0): 1120,
    ("XL430-W250", 2.0): 1060,
}


def test_all_models_both_protocols() -> None:
    assert models() == ["MX-106", "MX-28", "MX-64", "XL430-W250", "XM430-W350", "XM540-W270"]
    assert models(1.0) == ["MX-106", "MX-28", "MX-64"]
    for (model, proto), number in NUMBERS.items():
        t = load_table(model, proto)
        assert t.model_number == number
        assert table_for_number(number, proto) is t
        assert t.ticks_per_rev == 4096 and t.centre_tick == 2048


@pytest.mark.parametrize("proto", [1.0, 2.0])
def test_status_block_is_one_contiguous_read(proto: float) -> None:
    """Position, speed, load, voltage, temperature fit one block read of < 32 bytes."""
    for model in models(proto):
        t = load_table(model, proto)
        regs = sorted((t.reg(n) for n in STATUS_REGS), key=lambda r: r.addr)
        span = regs[-1].addr + regs[-1].size - regs[0].addr
        assert span <= 21
        assert not any(r.eeprom for r in regs)


def test_eeprom_and_baud() -> None:
    p1, p2 = load_table("MX-106", 1), load_table("MX-106", 2)
    assert p1.reg("baud_rate").eeprom and p1.reg("id").addr == 3
    assert p2.reg("baud_rate").addr == 8 and p2.reg("goal_position").size == 4
    assert p1.baud_value(57600) == 34 and p1.baud_value(2_000_000) == 0  # 57,142 bit/s
    assert p2.baud_value(57600) == 1 and p2.baud_value(2_000_000) == 4
    assert not p1.eeprom_locked_under_torque and p2.eeprom_locked_under_torque


def test_unit_round_trips() -> None:
    for proto in (1.0, 2.0):
        t = load_table("MX-64", proto)
        for w in (-3.0, -0.5, 0.0, 0.7, 4.0):
            assert math.isclose(t.decode_speed(t.encode_speed(w)), w, abs_tol=0.03)
        for f in (-0.5, 0.0, 0.25):
            assert math.isclose(t.decode_load(t.encode_load(f)), f, abs_tol=0.01)


def test_unknown_model_lists_choices() -> None:
    with pytest.raises(UnknownNameError, match="MX-106"):
        load_table("AX-12", 1)
