"""Issue 7's acceptance figures on the emulated robot (``pytest -m slow``).

The same code prints them in ``benchmarks/serial_loop.py``.
"""

from __future__ import annotations

import pytest

from polaris_cli.emulated.soak import KINDS, control_loop, fault_soak
from polaris_cli.robot import RobotSpec

pytestmark = pytest.mark.slow


@pytest.mark.parametrize("proto", [1.0, 2.0])
def test_control_loop_10_s_at_the_robot_rate(robot: RobotSpec, proto: float) -> None:
    r = control_loop(robot, proto, seconds=10.0)
    print(f"\nprotocol {proto:g}: {r}")
    assert r["ticks"] == round(10.0 * robot.control_hz)
    # a regression guard, not a promise: emulator, IMU and host share this CPU; 2.0's
    # 21-byte status block costs 3.2 ms of wire time per tick at 2 Mbit/s on its own
    assert r["overruns"] <= (0.05 if proto == 1.0 else 0.25) * r["ticks"]
    assert r["out_of_limit_goals"] == 0 and r["goal_writes"] >= 20 * r["ticks"]
    assert r["torque_on_after_close"] == 0


@pytest.mark.parametrize("proto", [1.0, 2.0])
def test_fault_soak_100_each(robot: RobotSpec, proto: float) -> None:
    r = fault_soak(robot, proto, injections=100)
    print(
        f"\nprotocol {proto:g}: "
        + ", ".join(
            f"{k}: {v['survived']} survived / {v['torque_off']} torque-off / {v['failed']} failed"
            for k, v in r["kinds"].items()
        )
    )
    assert r["out_of_limit_goals"] == 0
    for kind in KINDS:
        k = r["kinds"][kind]
        assert k["injected"] == 100 and k["failed"] == 0, (kind, k["messages"])
        assert k["survived"] + k["torque_off"] == 100
    for kind in ("drop", "corrupt", "late", "port_vanish"):  # single faults are ridden out
        assert r["kinds"][kind]["survived"] >= 95, (kind, r["kinds"][kind])
    assert r["kinds"]["error_bits"]["torque_off"] == 100  # never ridden out
