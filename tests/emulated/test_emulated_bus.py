"""The emulated bus speaks the real protocols: the official SDK is the judge."""

from __future__ import annotations

import os
import random
import time

import dynamixel_sdk as sdk
import pytest

from polaris_cli.emulated.dynamixel import (
    EmulatedBus,
    EmulatedServo,
    checksum1,
    crc16,
    polaris_bus,
    stuff,
    unstuff,
)

ADDR = {
    1.0: {"torque": 24, "goal": 30, "pos": 36, "id": 3, "srl": 16, "delay": 5},
    2.0: {"torque": 64, "goal": 116, "pos": 132, "id": 7, "srl": 68, "delay": 9},
}


def _open(path: str, baud: int = 2_000_000):
    port = sdk.PortHandler(path)
    assert port.setBaudRate(baud)
    return port


def test_crc_and_stuffing_match_the_sdk() -> None:
    ph = sdk.Protocol2PacketHandler()
    rng = random.Random(1)
    for _ in range(200):
        data = bytes(rng.choice([0xFF, 0xFD, 0x00, rng.randrange(256)]) for _ in range(40))
        assert crc16(data) == ph.updateCRC(0, list(data), len(data))
        assert unstuff(stuff(data)) == data
    raw = bytes([0x55, 0x00, 0xFF, 0xFF, 0xFD, 0x01])
    assert stuff(raw) == bytes([0x55, 0x00, 0xFF, 0xFF, 0xFD, 0xFD, 0x01])
    assert checksum1(bytes([1, 4, 2, 36, 2])) == (~(1 + 4 + 2 + 36 + 2)) & 0xFF


@pytest.mark.parametrize("proto", [1.0, 2.0])
def test_ping_read_write_sync_write(proto: float) -> None:
    a = ADDR[proto]
    with polaris_bus(proto) as bus:
        port, ph = _open(bus.path), sdk.PacketHandler(proto)
        assert ph.ping(port, 1)[:2] == (320 + (proto == 2.0), 0)
        assert ph.ping(port, 19)[0] == 29 + (proto == 2.0)
        assert ph.ping(port, 42)[1] == sdk.COMM_RX_TIMEOUT
        assert ph.write1ByteTxRx(port, 5, a["torque"], 1) == (0, 0)
        size = 2 if proto == 1.0 else 4
        gw = sdk.GroupSyncWrite(port, ph, a["goal"], size)
        gw.addParam(5, list((2048 + 300).to_bytes(size, "little")))
        assert gw.txPacket() == sdk.COMM_SUCCESS
        # MX-106: 55 rpm = 3755 ticks/s, 300 ticks in 80 ms; on a loaded CPU the emulator
        # thread runs late, so poll (up to 3 s) instead of one fixed sleep
        deadline = time.monotonic() + 3.0
        while True:
            time.sleep(0.1)
            pos, res, _ = ph.read2ByteTxRx(port, 5, a["pos"])
            if (res == 0 and pos == 2348) or time.monotonic() > deadline:
                break
        assert res == 0 and pos == 2348
        port.closePort()


def test_bulk_read_p1_and_sync_read_p2() -> None:
    with polaris_bus(2.0) as bus:
        for s in bus.servos:
            s.set("return_delay_time", 0)
        port, ph = _open(bus.path), sdk.PacketHandler(2.0)
        gr = sdk.GroupSyncRead(port, ph, 132, 4)
        for i in range(1, 21):
            gr.addParam(i)
        # the stock PortHandler busy-polls and can starve the emulator thread on a loaded
        # CPU; the protocol is what is under test here, so one retry is allowed
        assert gr.txRxPacket() == 0 or gr.txRxPacket() == 0
        assert all(gr.getData(i, 132, 4) == 2048 for i in range(1, 21))
        assert sorted(ph.broadcastPing(port)[0]) == list(range(1, 21))
        port.closePort()
    with polaris_bus(1.0) as bus:
        port, ph = _open(bus.path), sdk.PacketHandler(1.0)
        br = sdk.GroupBulkRead(port, ph)
        br.addParam(1, 36, 2)
        with pytest.raises(TypeError):  # the SDK trap our bus works around
            br.txRxPacket()
        port.closePort()


@pytest.mark.parametrize("proto", [1.0, 2.0])
def test_status_return_level(proto: float) -> None:
    a = ADDR[proto]
    with polaris_bus(proto) as bus:
        port, ph = _open(bus.path), sdk.PacketHandler(proto)
        bus.servo(3).set("status_return_level", 1)  # reads answer, writes do not
        assert ph.read2ByteTxRx(port, 3, a["pos"])[1] == 0
        assert ph.write1ByteTxRx(port, 3, a["torque"], 1)[0] == sdk.COMM_RX_TIMEOUT
        assert bus.servo(3).torque_on  # the write still happened
        bus.servo(3).set("status_return_level", 0)
        assert ph.read2ByteTxRx(port, 3, a["pos"])[1] == sdk.COMM_RX_TIMEOUT
        if proto == 2.0:
            assert ph.ping(port, 3)[1] == 0  # ping always answers
        else:  # the 1.0 SDK's ping also reads the model number; send a bare PING
            assert ph.txRxPacket(port, [0, 0, 3, 2, 1, 0])[1] == 0
        port.closePort()


@pytest.mark.parametrize("proto", [1.0, 2.0])
def test_eeprom_under_torque(proto: float) -> None:
    a = ADDR[proto]
    with polaris_bus(proto) as bus:
        port, ph = _open(bus.path), sdk.PacketHandler(proto)
        ph.write1ByteTxRx(port, 2, a["torque"], 1)
        res, err = ph.write1ByteTxRx(port, 2, a["delay"], 0)
        s = bus.servo(2)
        assert s.eeprom_writes_under_torque == 1
        if proto == 2.0:  # the firmware refuses: access error, value unchanged
            assert err == 7 and s.get("return_delay_time") == 250
        else:  # 1.0 firmware accepts; the emulator counts it
            assert res == 0 and s.get("return_delay_time") == 0
        port.closePort()


@pytest.mark.parametrize("proto", [1.0, 2.0])
def test_servo_only_hears_its_baud(proto: float) -> None:
    a = ADDR[proto]
    with polaris_bus(proto, baud=57600) as bus:
        port, ph = _open(bus.path, 2_000_000), sdk.PacketHandler(proto)
        assert ph.ping(port, 1)[1] == sdk.COMM_RX_TIMEOUT
        port.setBaudRate(57600)
        assert ph.ping(port, 1)[1] == 0
        value = 0 if proto == 1.0 else 4  # 2 Mbit/s
        ph.write1ByteTxRx(port, 1, 4 if proto == 1.0 else 8, value)
        assert ph.ping(port, 1)[1] == sdk.COMM_RX_TIMEOUT
        port.setBaudRate(2_000_000)
        assert ph.ping(port, 1)[1] == 0
        assert ph.read1ByteTxRx(port, 1, a["id"])[0] == 1
        port.closePort()


@pytest.mark.parametrize("proto", [1.0, 2.0])
def test_injected_faults(proto: float) -> None:
    a = ADDR[proto]
    with polaris_bus(proto, late_delay_s=0.06) as bus:
        port, ph = _open(bus.path), sdk.PacketHandler(proto)
        bus.inject("drop", 1, servo_id=4)
        assert ph.read2ByteTxRx(port, 4, a["pos"])[1] == sdk.COMM_RX_TIMEOUT
        bus.inject("corrupt", 1, servo_id=4)
        assert ph.read2ByteTxRx(port, 4, a["pos"])[1] == sdk.COMM_RX_CORRUPT
        bus.inject("late", 1, servo_id=4)
        assert ph.read2ByteTxRx(port, 4, a["pos"])[1] == sdk.COMM_RX_TIMEOUT
        time.sleep(0.1)
        assert port.getBytesAvailable() > 0  # the stale reply arrived after all
        bus.set_error_bits(4, 0x20)
        err = ph.read2ByteTxRx(port, 4, a["pos"])[2]
        assert err == (0x20 if proto == 1.0 else 0x80)
        bus.vanish_servo(6)
        assert ph.ping(port, 6)[1] == sdk.COMM_RX_TIMEOUT
        assert bus.stats.applied == {"drop": 1, "corrupt": 1, "late": 1}
        port.closePort()


def test_port_vanishes_and_returns_at_a_new_path() -> None:
    with polaris_bus(1.0) as bus:
        first = bus.path
        port, ph = _open(first), sdk.PacketHandler(1.0)
        bus.vanish_port()
        assert not os.path.exists(first)
        with pytest.raises(Exception):  # noqa: B017 - serial.SerialException
            ph.ping(port, 1)
        second = bus.reappear_port()
        assert second != first and os.path.exists(second)
        port2 = _open(second)
        assert ph.ping(port2, 1)[1] == 0
        port2.closePort()


def test_two_servos_with_one_id_garble() -> None:
    servos = [EmulatedServo(1, "MX-28", 1.0, baud=2_000_000) for _ in range(2)]
    with EmulatedBus(servos, 1.0) as bus:
        port, ph = _open(bus.path), sdk.PacketHandler(1.0)
        assert ph.ping(port, 1)[1] != 0
        port.closePort()
