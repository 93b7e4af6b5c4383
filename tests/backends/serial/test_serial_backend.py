"""The serial backend against the emulated robot, through the real dynamixel-sdk."""

from __future__ import annotations

import re
import threading
import time

import numpy as np
import pytest

from polaris_cli.backends.serial.backend import SafetyConfig, SerialBackend
from polaris_cli.backends.serial.bus import (
    DynamixelBus,
    latency_warning,
    make_port_handler,
    resolve_port,
)
from polaris_cli.backends.serial.imu import Mpu6050SerialReader
from polaris_cli.control import ControlLoop
from polaris_cli.emulated.dynamixel import ERR_OVERLOAD, EmulatedBus, robot_bus
from polaris_cli.emulated.imu import EmulatedImu
from polaris_cli.emulated.soak import sweep_targets
from polaris_cli.errors import DeviceError, SafetyStop
from polaris_cli.gait import SingleStepEngine
from polaris_cli.robot import RobotSpec
from polaris_cli.types import JointTargets


def _backend(
    bus: EmulatedBus, protocol: float, imu: EmulatedImu | None = None, **safety: float
) -> SerialBackend:
    return SerialBackend(
        bus.pattern,
        protocol=protocol,
        home_on_reset=False,
        imu=Mpu6050SerialReader(imu.path) if imu is not None else None,
        safety=SafetyConfig(**safety),  # type: ignore[arg-type]
    )


def _run(be: SerialBackend, robot: RobotSpec, ticks: int, k0: int = 0) -> None:
    for k in range(k0, k0 + ticks):
        be.read()
        be.write(JointTargets(sweep_targets(robot, k)))
        be.step()


def _all_off(bus: EmulatedBus) -> bool:
    return not any(s.torque_on for s in bus.servos)


def test_reset_read_write(
    bus: EmulatedBus, robot: RobotSpec, protocol: float, imu: EmulatedImu
) -> None:
    with _backend(bus, protocol, imu) as be:
        obs = be.reset(robot)
        np.testing.assert_allclose(obs.q, robot.home_q, atol=2e-3)  # 1 tick = 1.5 mrad
        assert obs.servo is not None and np.allclose(obs.servo.voltage, 14.8)
        assert abs(np.linalg.norm(obs.imu.acc) - 9.81) < 0.5
        assert all(s.torque_on for s in bus.servos)
        target = robot.home_q.copy()
        target[3] += 0.2  # l_knee
        for _ in range(15):
            be.write(JointTargets(target))
            be.step()
        assert abs(be.read().q[3] - target[3]) < 2e-3
    assert _all_off(bus)  # close() torques off


def test_a_stalled_tick_is_handed_to_the_gait_so_the_walk_keeps_the_robots_clock(
    bus: EmulatedBus, robot: RobotSpec, protocol: float, imu: EmulatedImu
) -> None:
    """A tick far past its slot re-anchors the schedule; the time given up goes to the
    gait, whose clock then stays the robot's (the IMU's, which the walk template reads).
    Before, every such slot left the walk behind for good."""
    with _backend(bus, protocol, imu) as be:
        be.reset(robot)
        gait = SingleStepEngine.for_backend(robot, be)
        n = {"tick": 0}

        def stall_once(obs, burst):  # noqa: ANN001, ANN202 - a tick hook
            n["tick"] += 1
            if n["tick"] == 15:
                time.sleep(0.08)  # the host stalls 8 periods
            return None

        loop = ControlLoop(be, robot, gait, hooks=[stall_once])
        for _ in range(5):  # warm up: the schedule is the loop's from here
            loop.tick()
        wall0, gait0, late0 = time.monotonic(), gait.t, be.stats.overruns
        for _ in range(30):
            loop.tick()
        wall = time.monotonic() - wall0
        assert be.stats.overruns > late0
        assert gait.t - gait0 > 30 * be.dt + 0.06  # it caught up with the stall
        assert gait.t - gait0 == pytest.approx(wall, abs=3 * be.dt)
        assert be.take_lag() == 0.0  # handed over, not kept


def test_no_goal_outside_limits_ever_reaches_the_bus(
    bus: EmulatedBus, robot: RobotSpec, protocol: float
) -> None:
    with _backend(bus, protocol) as be:
        be.reset(robot)
        wild = [
            robot.upper + 5.0,
            robot.lower - 5.0,
            np.full(robot.dof, np.nan),
            np.full(robot.dof, np.inf),
            robot.upper + 1e-7,
            robot.lower - 1e-7,
        ]
        for q in wild:
            be.write(JointTargets(q))
        _run(be, robot, 30)
        obs = be.read()
    assert bus.goals_out_of_limits == 0
    assert sum(s.goal_writes for s in bus.servos) >= 20 * 36
    assert np.all(obs.q >= robot.lower - 2e-3) and np.all(obs.q <= robot.upper + 2e-3)


def test_single_spoiled_replies_are_survived(
    bus: EmulatedBus, robot: RobotSpec, protocol: float
) -> None:
    # one lost, corrupt or late reply costs that servo's reading of that tick and no
    # other servo's (the SDK's readRx dropped every packet after a lost one); a late reply
    # that still comes inside the reply window is just slow
    with _backend(bus, protocol) as be:
        be.reset(robot)
        cost = {}
        for kind in ("drop", "corrupt", "late"):
            before = be.stale_reads
            bus.inject(kind, 1, servo_id=7)
            _run(be, robot, 6)
            cost[kind] = be.stale_reads - before
        assert cost["drop"] == cost["corrupt"] == 1 and cost["late"] <= 1
        assert be.stopped is None
        assert bus.stats.applied == {"drop": 1, "corrupt": 1, "late": 1}


@pytest.mark.parametrize("fault", ["error_bits", "temperature", "voltage", "servo_vanish"])
def test_watchdogs_torque_off_with_one_message(
    bus: EmulatedBus, robot: RobotSpec, protocol: float, fault: str
) -> None:
    be = _backend(bus, protocol)
    be.reset(robot)
    _run(be, robot, 3)
    s = bus.servo(9)
    if fault == "error_bits":
        bus.set_error_bits(9, ERR_OVERLOAD)
        want = "error bits 0x20 (overload)"
    elif fault == "temperature":
        s.temperature = 75.0
        want = "75 degC"
    elif fault == "voltage":
        s.voltage = 9.6
        want = "9.6 V"
    else:
        bus.vanish_servo(9)
        want = "no valid reply"
    with pytest.raises(SafetyStop, match=re.escape(want)) as info:
        _run(be, robot, 10)
    assert "servo 9 (r_hip_pitch)" in str(info.value) and "\n" not in str(info.value)
    if fault == "servo_vanish":
        assert "not confirmed by servo(s) 9" in str(info.value)
        assert sum(x.torque_on for x in bus.servos) == 1  # the one that cannot hear
        bus.vanish_servo(9, gone=False)
    else:
        assert "torque switched off" in str(info.value)
    be.close()
    assert _all_off(bus)
    with pytest.raises(SafetyStop):
        be.read()  # a stopped backend stays stopped


def test_a_flaky_bus_costs_only_the_lost_readings(
    bus: EmulatedBus, robot: RobotSpec, protocol: float
) -> None:
    # 2% of all replies lost at random: every loss costs exactly its own servo's reading
    # of that tick, and the robot walks on (5 losses in a row of one servo are ~1e-9)
    with _backend(bus, protocol) as be:
        be.reset(robot)
        bus.set_fault_rates(seed=3, drop=0.02)
        _run(be, robot, 150)
        assert be.stopped is None
        assert bus.stats.applied["drop"] > 20
        assert be.stale_reads == bus.stats.applied["drop"]


def test_a_silent_servo_stops_the_robot_by_time_too(
    bus: EmulatedBus, robot: RobotSpec, protocol: float
) -> None:
    # reads that time out make ticks late, so a count of reads alone can take longer than
    # it says: no valid reply for max_silence_s stops the robot whatever the count
    be = _backend(bus, protocol, max_consecutive_failures=1000, max_silence_s=0.05)
    be.reset(robot)
    _run(be, robot, 3)
    bus.vanish_servo(9)
    with pytest.raises(SafetyStop, match=r"servo 9 \(r_hip_pitch\) gave no valid reply \d+ "
                       r"reads in a row, \d+ ms") as info:
        _run(be, robot, 30)
    reads = int(re.search(r"reply (\d+) reads", str(info.value)).group(1))
    assert 1 <= reads < 30  # stopped by the 50 ms, not by the 1000 reads
    bus.vanish_servo(9, gone=False)
    be.close()


def test_fault_rates_name_the_kinds(bus: EmulatedBus) -> None:
    with pytest.raises(ValueError, match="drop"):
        bus.set_fault_rates(lost=0.1)
    with pytest.raises(ValueError, match="0..1"):
        bus.set_fault_rates(drop=1.5)


def test_imu_silence_stops(robot: RobotSpec) -> None:
    with robot_bus(robot, 1.0) as bus, EmulatedImu(rate_hz=1000.0) as emu:
        be = _backend(bus, 1.0, emu)
        be.reset(robot)
        _run(be, robot, 5)
        emu.silence(0.2)
        with pytest.raises(SafetyStop, match=r"IMU MPU-6050 silent \(\d+ ms; limit 20 ms\)"):
            _run(be, robot, 10)
        be.close()
        assert _all_off(bus)


def test_unplug_replug_at_new_path_resumes_from_present(robot: RobotSpec) -> None:
    with robot_bus(robot, 1.0) as bus:
        be = _backend(bus, 1.0)
        be.reset(robot)
        first = bus.path
        _run(be, robot, 5)
        bus.vanish_port()
        # while the adapter is away the robot is moved (pushed): servo 4 is elsewhere
        knee = bus.servo(4)
        knee.pos += 200
        knee.set("goal_position", int(knee.pos))
        threading.Timer(0.05, bus.reappear_port).start()
        obs = be.read()
        assert be.reconnects == 1 and bus.path != first
        assert be.bus is not None and be.bus.port_name == bus.path
        time.sleep(0.02)
        held = knee.get("goal_position")
        assert abs(held - int(knee.pos)) <= 1  # holds where the robot is, not the old goal
        far = robot.home_q.copy()
        be.write(JointTargets(far))  # the controller asks for the old pose at once...
        time.sleep(0.02)  # SYNC_WRITE has no reply: let the emulator take it
        step = abs(knee.get("goal_position") - held)
        assert 0 < step <= int(0.5 * be.dt / (2 * np.pi / 4096)) + 1  # ...it gets a ramp
        assert obs.q.shape == (robot.dof,)
        be.close()
        assert _all_off(bus)


def test_port_that_never_comes_back_is_one_clear_stop(robot: RobotSpec) -> None:
    with robot_bus(robot, 2.0) as bus:
        be = _backend(bus, 2.0, reconnect_timeout_s=0.2)
        be.reset(robot)
        bus.vanish_port()
        t = time.monotonic()
        with pytest.raises(SafetyStop, match="did not come back within 0.2 s"):
            _run(be, robot, 3)
        assert time.monotonic() - t < 1.0
        with pytest.warns(UserWarning, match="without confirming torque off"):
            be.close()  # must not raise; it says the one thing left to do


def test_wrong_model_or_missing_servo(robot: RobotSpec) -> None:
    models = {j.servo_id: j.servo_model for j in robot.joints}
    models[20] = "MX-64"
    from polaris_cli.emulated.dynamixel import polaris_bus

    wrong = r"servo 20 \(neck_pitch\) reports model number 310"
    with polaris_bus(1.0, models=models) as bus, pytest.raises(DeviceError, match=wrong):
        _backend(bus, 1.0).reset(robot)
    missing = r"servo 20 \(neck_pitch\) does not answer"
    with polaris_bus(1.0, ids=range(1, 20)) as bus, pytest.raises(DeviceError, match=missing):
        _backend(bus, 1.0).reset(robot)
    with pytest.raises(DeviceError, match="no Dynamixel bus at /nonexistent/tty"):
        SerialBackend("/nonexistent/tty*").reset(robot)


def test_sdk_traps(robot: RobotSpec, tmp_path) -> None:  # noqa: ANN001
    # the reply timeout follows the adapter's latency, not the SDK's LATENCY_TIMER = 16
    port = make_port_handler("/dev/null", latency_ms=1.0, margin_ms=2.0)
    port.tx_time_per_byte = 0.005
    port.setPacketTimeout(100)
    assert port.packet_timeout == pytest.approx(0.5 + 2.0 + 2.0)
    import dynamixel_sdk.port_handler as ph

    assert ph.LATENCY_TIMER == 16  # untouched global
    msg = latency_warning("/dev/ttyUSB0", 16)
    assert msg is not None and "set it to 1" in msg and "latency_timer" in msg
    assert latency_warning("/dev/ttyUSB0", 1) is None
    for name in ("ttyUSB3", "ttyUSB1"):
        (tmp_path / name).touch()
    assert resolve_port(str(tmp_path / "ttyUSB*")) == [
        str(tmp_path / n) for n in ("ttyUSB1", "ttyUSB3")
    ]
    # protocol 1.0 block read works although the SDK's GroupBulkRead raises TypeError
    with robot_bus(robot, 1.0) as bus, DynamixelBus(bus.path, 2_000_000, 1.0) as dxl:
        from polaris_cli.backends.serial.control_table import load_table

        tables = {i: load_table("MX-106", 1.0) for i in range(1, 13)}
        out = dxl.read_block(
            tables,
            "present_position",
            "present_temperature",
            ["present_position", "present_temperature"],
        )
        assert all(r.ok and r.values["present_temperature"] == 38 for r in out.values())


def test_a_late_reply_is_never_taken_for_the_next_answer(robot: RobotSpec) -> None:
    from polaris_cli.backends.serial.control_table import load_table

    with (
        robot_bus(robot, 2.0, late_delay_s=0.012) as bus,
        DynamixelBus(bus.path, 2_000_000, 2.0, margin_ms=5.0, flush_guard_s=0.02) as dxl,
    ):  # timeout ~7 ms < the late reply at 12 ms < the flush at ~27 ms
        reg = load_table("MX-106", 2.0).reg("present_position")
        before, _ = dxl.read(5, reg)
        bus.inject("late", 1, servo_id=5)
        assert dxl.read(5, reg) == (None, 0)  # timed out; its reply lands after the flush
        s = bus.servo(5)
        s.pos += 100
        s.set("goal_position", int(s.pos))
        time.sleep(0.01)
        assert dxl.read(5, reg)[0] == before + 100


def test_a_silent_imu_at_start_leaves_the_robot_limp(robot: RobotSpec) -> None:
    import os
    import pty

    master, slave = pty.openpty()
    try:
        with robot_bus(robot, 1.0) as bus:
            be = SerialBackend(
                bus.pattern,
                protocol=1.0,
                home_on_reset=False,
                imu=Mpu6050SerialReader(os.ttyname(slave)),
            )
            with pytest.raises(DeviceError, match="MPU-6050: no sample within 1 s"):
                be.reset(robot)
            assert _all_off(bus)
    finally:
        os.close(master)
        os.close(slave)


def test_the_glob_skips_a_port_that_is_not_the_bus(robot: RobotSpec, tmp_path) -> None:  # noqa: ANN001
    """With /dev/ttyUSB* the IMU's Arduino is a candidate too: it must be passed over."""
    import os
    import pty

    master, slave = pty.openpty()
    (tmp_path / "ttyEMU-").symlink_to(os.ttyname(slave))  # sorts before the bus's ttyEMU0
    try:
        with robot_bus(robot, 1.0, link_dir=tmp_path) as bus:
            be = _backend(bus, 1.0)
            be.reset(robot)
            assert be.bus is not None and be.bus.port_name == bus.path
            be.close()
    finally:
        os.close(master)
        os.close(slave)


def test_the_robots_servo_gains_are_written_at_every_start(
        robot_copy, protocol: float) -> None:  # noqa: ANN001
    """robot.toml's Position P / D Gain reach the servos' RAM registers (lost at power
    off, so the backend writes them on each reset)."""
    from polaris_cli.robot import load_robot

    toml = robot_copy / "robot.toml"
    text = toml.read_text().replace('servo_id = 4\nservo = "MX-106"\n',
                                    'servo_id = 4\nservo = "MX-106"\np_gain = 1700\n')
    toml.write_text(text.replace("[servo_gains]\np = 850\n", "[servo_gains]\np = 1200\n"))
    spec = load_robot(robot_copy)
    with robot_bus(spec, protocol) as bus, _backend(bus, protocol) as be:
        be.reset(spec)
        knee, hip = bus.servo(4), bus.servo(3)
        if protocol == 2.0:
            assert (knee.get("position_p_gain"), hip.get("position_p_gain")) == (1700, 1200)
            assert hip.get("position_d_gain") == 0
        else:  # the 1.0 firmware's Kp = P/8 against 2.0's P/128
            assert (knee.get("p_gain"), hip.get("p_gain")) == (106, 75)
