"""An emulated Dynamixel bus on a pseudo-terminal, for tests and for people without servos.

The host side is a real tty path (``/dev/pts/N``, with a stable ``ttyEMU<k>`` symlink the
way udev gives ``/dev/ttyUSB0``), so the official ``dynamixel_sdk`` PortHandler and
pyserial open it exactly as they open a U2D2.  A thread answers on the master side with
the servos' real wire protocol:

* protocol 1.0 (``FF FF id len inst params checksum``) and 2.0 (``FF FF FD 00 id len_l
  len_h inst params crc_l crc_h``, CRC-16 poly 0x8005, byte stuffing ``FF FF FD`` ->
  ``FF FF FD FD``), checked on receive and produced on send;
* PING, READ, WRITE, SYNC_WRITE, BULK_READ and (2.0) SYNC_READ, broadcast PING (2.0);
* status return level, return delay time and the wire time of every byte at the host's
  baud; a servo only hears the host when the tty's baud (a termios setting on a pty)
  matches the servo's Baud Rate register, so a baud change is observable;
* stateful control tables built from ``polaris_cli/data/servos``; EEPROM refuses writes
  while torque is on (2.0 firmware does this; 1.0 firmware accepts them, so the emulator
  accepts and *counts* them), goal positions slew at the model's no-load speed;
* fault injection (:meth:`EmulatedBus.inject`, or at random rates with
  :meth:`EmulatedBus.set_fault_rates`): dropped, corrupted and late replies,
  servo error bits, a servo that vanishes, and the port vanishing and coming back at a
  new path (:meth:`EmulatedBus.vanish_port` / :meth:`EmulatedBus.reappear_port`).

Every goal position that reaches the bus outside the servo's angle-limit registers or
outside :attr:`EmulatedServo.goal_range` (set from robot.toml by the tests) is counted in
:attr:`EmulatedServo.goals_out_of_limits`.
"""

from __future__ import annotations

import contextlib
import math
import os
import pty
import random
import select
import tempfile
import termios
import threading
import time
import tty
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

from polaris_cli.backends.serial.control_table import ControlTable, load_table
from polaris_cli.errors import PolarisError
from polaris_cli.servos import servo_model


def no_load_rpm(model: str) -> float:
    """The model's datasheet no-load speed at its highest rated voltage (14.8 V for the
    MX series), rpm; 60 for a model the servo data does not know."""

    try:
        return round(servo_model(model, 14.8).no_load_speed * 60.0 / (2.0 * math.pi), 6)
    except PolarisError:
        return 60.0
#: firmware version register values the emulator reports
FIRMWARE = {1.0: 36, 2.0: 41}

# Hardware error bits: the same positions in 1.0's error byte and 2.0's Hardware Error
# Status register.
ERR_VOLTAGE = 0x01
ERR_ANGLE = 0x02  # 1.0 only: goal outside the angle limits
ERR_OVERHEAT = 0x04
ERR_RANGE = 0x08  # 1.0 only: instruction parameter out of range
ERR_CHECKSUM = 0x10  # 1.0 only
ERR_OVERLOAD = 0x20
ERR_INSTRUCTION = 0x40  # 1.0 only

# 2.0 status error numbers (low 7 bits), alert flag bit 7
P2_RESULT_FAIL, P2_INST_ERR, P2_CRC_ERR, P2_RANGE_ERR = 1, 2, 3, 4
P2_LENGTH_ERR, P2_LIMIT_ERR, P2_ACCESS_ERR, P2_ALERT = 5, 6, 7, 0x80

INST_PING, INST_READ, INST_WRITE = 0x01, 0x02, 0x03
INST_SYNC_READ, INST_SYNC_WRITE, INST_BULK_READ = 0x82, 0x83, 0x92
INST_STATUS = 0x55
BROADCAST = 0xFE

FAULT_KINDS = ("drop", "corrupt", "late")


def _crc_table() -> list[int]:
    table = []
    for i in range(256):
        crc = i << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x8005) if crc & 0x8000 else (crc << 1)
        table.append(crc & 0xFFFF)
    return table


_CRC = _crc_table()


def crc16(data: bytes | bytearray) -> int:
    """Dynamixel 2.0 CRC-16 (poly 0x8005, init 0, no reflection)."""
    crc = 0
    for b in data:
        crc = ((crc << 8) ^ _CRC[((crc >> 8) ^ b) & 0xFF]) & 0xFFFF
    return crc


def checksum1(body: bytes | bytearray) -> int:
    """Dynamixel 1.0 checksum over id..params: the inverted low byte of the sum."""
    return ~sum(body) & 0xFF


def stuff(payload: bytes) -> bytes:
    """2.0 byte stuffing: after every ``FF FF FD`` insert an extra ``FD``."""
    out = bytearray()
    for b in payload:
        out.append(b)
        if b == 0xFD and len(out) >= 3 and out[-3] == 0xFF and out[-2] == 0xFF:
            out.append(0xFD)
    return bytes(out)


def unstuff(payload: bytes) -> bytes:
    out = bytearray()
    i = 0
    while i < len(payload):
        b = payload[i]
        out.append(b)
        if (
            b == 0xFD
            and len(out) >= 3
            and out[-3] == 0xFF
            and out[-2] == 0xFF
            and (i + 1 < len(payload) and payload[i + 1] == 0xFD)
        ):
            i += 1  # skip the stuffed byte
        i += 1
    return bytes(out)


def packet1(dxl_id: int, inst_or_err: int, params: bytes = b"") -> bytes:
    body = bytes([dxl_id, len(params) + 2, inst_or_err]) + params
    return b"\xff\xff" + body + bytes([checksum1(body)])


def packet2(dxl_id: int, inst: int, params: bytes = b"") -> bytes:
    payload = stuff(bytes([inst]) + params)
    length = len(payload) + 2
    head = bytes([0xFF, 0xFF, 0xFD, 0x00, dxl_id, length & 0xFF, length >> 8]) + payload
    crc = crc16(head)
    return head + bytes([crc & 0xFF, crc >> 8])


def _baud_of_tty(fd: int) -> int:
    speed = termios.tcgetattr(fd)[5]
    return _SPEEDS.get(speed, 0)


_SPEEDS = {
    getattr(termios, f"B{b}"): b
    for b in (
        9600,
        19200,
        38400,
        57600,
        115200,
        230400,
        460800,
        500000,
        576000,
        921600,
        1000000,
        1152000,
        2000000,
        2500000,
        3000000,
        3500000,
        4000000,
    )
    if hasattr(termios, f"B{b}")
}


def _baud_matches(host: int, servo: int | None) -> bool:
    return servo is not None and abs(host - servo) <= 0.03 * servo


# --------------------------------------------------------------------------- a servo


class EmulatedServo:
    """One servo: a byte-addressed control table and a first-order position model."""

    def __init__(
        self,
        servo_id: int,
        model: str,
        protocol: float = 1.0,
        *,
        baud: int = 57600,
        position: int | None = None,
    ) -> None:
        self.table: ControlTable = load_table(model, protocol)
        self.model = self.table.model
        self._rpm = no_load_rpm(self.model)
        self.protocol = float(protocol)
        self.mem = bytearray(256)
        for reg in self.table.registers.values():
            if reg.default is not None:
                self._poke(reg.addr, reg.size, reg.default)
        self.set("model_number", self.table.model_number)
        self.set("firmware_version", FIRMWARE[self.protocol])
        self.set("id", servo_id)
        self.set("baud_rate", self.table.baud_value(baud))
        self.pos = float(self.table.centre_tick if position is None else position)
        self.set("goal_position", int(self.pos))
        self.voltage = 14.8  # V
        self.temperature = 38.0  # deg C
        self.hw_error = 0  # hardware error bits (see ERR_*)
        self.present = True  # False: the servo has vanished from the bus
        self.jammed = False  # True: answers and takes goals, but the horn does not move
        #: True: a physics simulation sets the horn's state (:meth:`drive`), not the slew
        self.driven = False
        self._load = 0.0
        self.goal_range: tuple[int, int] | None = None  # robot.toml limits in ticks
        self.goals_out_of_limits = 0
        self.goal_writes = 0
        self.eeprom_writes = 0
        self.eeprom_writes_under_torque = 0
        self._last = time.monotonic()
        self._speed = 0.0  # ticks/s, signed
        self.lock = threading.RLock()

    # -- raw memory
    def _poke(self, addr: int, size: int, value: int) -> None:
        self.mem[addr : addr + size] = int(value & ((1 << (8 * size)) - 1)).to_bytes(size, "little")

    def _peek(self, addr: int, size: int) -> int:
        return int.from_bytes(self.mem[addr : addr + size], "little")

    def get(self, name: str) -> int:
        reg = self.table.reg(name)
        return self._peek(reg.addr, reg.size)

    def set(self, name: str, value: int) -> None:
        reg = self.table.reg(name)
        self._poke(reg.addr, reg.size, value)

    @property
    def id(self) -> int:
        return self.get("id")

    @property
    def baud(self) -> int | None:
        return self.table.baud_rate(self.get("baud_rate"))

    @property
    def torque_on(self) -> bool:
        return bool(self.get("torque_enable"))

    # -- physics
    def update(self, now: float | None = None) -> None:
        """Slew towards the goal at the no-load speed (or Moving Speed when set)."""
        now = time.monotonic() if now is None else now
        dt = max(0.0, now - self._last)
        self._last = now
        if self.hw_error & self.get("shutdown"):
            self.set("torque_enable", 0)  # the firmware's own shutdown
        if self.driven:
            pass  # position and speed come from the simulation (drive)
        elif not self.torque_on or dt == 0.0 or self.jammed:
            self._speed = 0.0
        else:
            rpm = self._rpm
            vmax = rpm / 60.0 * self.table.ticks_per_rev
            goal = float(self.get("goal_position"))
            err = goal - self.pos
            step = max(-vmax * dt, min(vmax * dt, err))
            self.pos += step
            self._speed = step / dt
        self.set("present_position", int(round(self.pos)) & 0xFFFF_FFFF)
        self.set("present_speed", self.table.encode_speed(self._speed * 2 * math.pi / 4096))
        if self.driven:
            load = self._load
        else:
            load = 0.0 if not self.torque_on else 0.2 * max(
                -1.0, min(1.0, (self.get("goal_position") - self.pos) / 400.0))
        self.set("present_load", self.table.encode_load(load))
        self.set("present_voltage", int(round(self.voltage / self.table.voltage_unit)))
        self.set("present_temperature", int(round(self.temperature)))
        self.set("moving", int(abs(self._speed) > 1.0))
        if self.table.has("hardware_error_status"):
            self.set("hardware_error_status", self.hw_error)

    def drive(self, pos: float, speed: float, load: float) -> None:
        """The horn's state from a physics simulation: ``pos`` ticks, ``speed`` ticks/s,
        ``load`` the signed fraction of stall torque (``polaris serve-sim``)."""
        with self.lock:
            self.driven = True
            self.pos, self._speed, self._load = float(pos), float(speed), float(load)
            self.update()

    def goal(self) -> float:
        """The goal position register, ticks (signed under protocol 2.0)."""
        value = self.get("goal_position")
        if self.protocol == 2.0 and value & 0x8000_0000:
            value -= 1 << 32
        return float(value)

    def error_byte(self, extra: int = 0) -> int:
        """The status packet's error field for this servo."""
        if self.protocol == 1.0:
            return (self.hw_error | extra) & 0x7F
        return (P2_ALERT if self.hw_error else 0) | (extra & 0x7F)

    def read(self, addr: int, length: int) -> bytes:
        self.update()
        return bytes(self.mem[addr : addr + length])

    def write(self, addr: int, data: bytes) -> int:
        """Apply a WRITE; returns the extra error bits (1.0) or error number (2.0)."""
        self.update()
        end = addr + len(data)
        touched = [
            r for r in self.table.registers.values() if r.addr < end and addr < r.addr + r.size
        ]
        if not touched or any(not r.writable for r in touched):
            return ERR_RANGE if self.protocol == 1.0 else P2_ACCESS_ERR
        if any(r.eeprom for r in touched):
            if self.torque_on:
                self.eeprom_writes_under_torque += 1
                if self.table.eeprom_locked_under_torque:
                    return P2_ACCESS_ERR
            self.eeprom_writes += 1
        extra = 0
        goal = self.table.reg("goal_position")
        new = bytearray(self.mem)
        new[addr:end] = data
        if goal.addr < end and addr < goal.addr + goal.size:
            value = int.from_bytes(new[goal.addr : goal.addr + goal.size], "little")
            if self.protocol == 2.0 and value & 0x8000_0000:
                value -= 1 << 32
            lo, hi = self.get("min_position_limit"), self.get("max_position_limit")
            self.goal_writes += 1
            outside = not lo <= value <= hi
            if self.goal_range is not None:
                outside |= not self.goal_range[0] <= value <= self.goal_range[1]
            if outside:
                self.goals_out_of_limits += 1
            if not lo <= value <= hi:
                value = max(lo, min(hi, value))
                extra = ERR_ANGLE if self.protocol == 1.0 else 0
            new[goal.addr : goal.addr + goal.size] = (
                value & ((1 << (8 * goal.size)) - 1)
            ).to_bytes(goal.size, "little")
        self.mem[:] = new
        return extra


# --------------------------------------------------------------------------- the bus


@dataclass
class _Fault:
    kind: str
    remaining: int
    servo_id: int | None
    delay_s: float


@dataclass
class BusStats:
    """What the emulator saw and did; tests assert against these."""

    packets: int = 0
    bad_packets: int = 0
    ignored_wrong_baud: int = 0
    applied: dict[str, int] = field(default_factory=lambda: dict.fromkeys(FAULT_KINDS, 0))


class EmulatedBus:
    """A half-duplex Dynamixel bus on a pty; use as a context manager."""

    def __init__(
        self,
        servos: Iterable[EmulatedServo],
        protocol: float = 1.0,
        *,
        link_dir: str | Path | None = None,
        wire_time: bool = True,
        late_delay_s: float = 0.05,
    ) -> None:
        self.servos = list(servos)
        self.protocol = float(protocol)
        if any(s.protocol != self.protocol for s in self.servos):
            raise ValueError("every servo on an emulated bus speaks the bus's protocol")
        self._own_dir = link_dir is None
        self.link_dir = (
            Path(tempfile.mkdtemp(prefix="polaris-emu-")) if link_dir is None else Path(link_dir)
        )
        self.wire_time = wire_time
        self.late_delay_s = late_delay_s
        self.stats = BusStats()
        self._faults: list[_Fault] = []
        self._lock = threading.RLock()
        self._master: int | None = None
        self._slave: int | None = None
        self._link: Path | None = None
        self._generation = 0
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._buf = bytearray()
        self._timers: list[threading.Timer] = []
        #: per fault kind, the chance that any one status packet is spoiled that way
        self.fault_rates: dict[str, float] = {}
        self._rate_rng = random.Random(0)

    # -- life cycle
    @property
    def path(self) -> str:
        """The port's current name (a ``ttyEMU<k>`` link to the pts, like /dev/ttyUSB0)."""
        if self._link is None:
            raise RuntimeError("the emulated port is not open")
        return str(self._link)

    @property
    def pattern(self) -> str:
        """A glob that finds the port wherever it comes back (like ``/dev/ttyUSB*``)."""
        return str(self.link_dir / "ttyEMU*")

    def start(self) -> EmulatedBus:
        self._open_pty()
        self._stop.clear()
        self._thread = threading.Thread(target=self._serve, name="emulated-dxl-bus", daemon=True)
        self._thread.start()
        return self

    def _open_pty(self) -> None:
        master, slave = pty.openpty()
        tty.setraw(master)
        tty.setraw(slave)
        self._master, self._slave = master, slave
        self._generation += 1
        link = self.link_dir / f"ttyEMU{self._generation - 1}"
        with contextlib.suppress(FileNotFoundError):
            link.unlink()
        link.symlink_to(os.ttyname(slave))
        self._link = link
        self._buf.clear()

    def _close_pty(self) -> None:
        for fd in (self._master, self._slave):
            if fd is not None:
                with contextlib.suppress(OSError):
                    os.close(fd)
        self._master = self._slave = None
        if self._link is not None:
            with contextlib.suppress(FileNotFoundError):
                self._link.unlink()
            self._link = None

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        for t in self._timers:
            t.cancel()
        with self._lock:
            self._close_pty()
        if self._own_dir:
            with contextlib.suppress(OSError):
                for p in self.link_dir.iterdir():
                    p.unlink()
                self.link_dir.rmdir()

    def __enter__(self) -> EmulatedBus:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # -- faults
    def inject(
        self, kind: str, count: int = 1, servo_id: int | None = None, delay_s: float | None = None
    ) -> None:
        """Spoil the next ``count`` status packets (of ``servo_id``, or any servo).

        ``drop``: never sent.  ``corrupt``: one byte flipped (checksum / CRC fails).
        ``late``: sent ``delay_s`` (default ``late_delay_s``) later than it should be,
        after the host has given up on it, which is how stale replies arise.
        """
        if kind not in FAULT_KINDS:
            raise ValueError(f"fault kind {kind!r}; choose one of {FAULT_KINDS}")
        with self._lock:
            self._faults.append(
                _Fault(kind, count, servo_id, self.late_delay_s if delay_s is None else delay_s)
            )

    def set_fault_rates(self, seed: int = 0, **rates: float) -> None:
        """Spoil status packets at random: ``drop=0.02`` loses 2% of all replies (each
        reply drawn on its own), likewise ``corrupt`` and ``late``; all zero: none."""
        for kind, p in rates.items():
            if kind not in FAULT_KINDS or not 0.0 <= p <= 1.0:
                raise ValueError(f"fault rate {kind}={p}; kinds {FAULT_KINDS}, rates 0..1")
        with self._lock:
            self.fault_rates = {k: float(p) for k, p in rates.items() if p > 0.0}
            self._rate_rng = random.Random(seed)

    def clear_faults(self) -> None:
        with self._lock:
            self._faults.clear()
            self.fault_rates = {}

    def servo(self, servo_id: int) -> EmulatedServo:
        for s in self.servos:
            if s.id == servo_id:
                return s
        raise KeyError(servo_id)

    def set_error_bits(self, servo_id: int, bits: int) -> None:
        with self._lock:
            self.servo(servo_id).hw_error = bits

    def vanish_servo(self, servo_id: int, gone: bool = True) -> None:
        """The servo stops answering (a cable pulled out of one limb)."""
        with self._lock:
            self.servo(servo_id).present = not gone

    def vanish_port(self) -> None:
        """The USB adapter disappears: the pts and its link go away, open files fail."""
        with self._lock:
            self._close_pty()

    def reappear_port(self) -> str:
        """The adapter comes back, at a new path (``ttyEMU<k+1>``); returns it."""
        with self._lock:
            self._open_pty()
            return self.path

    @property
    def goals_out_of_limits(self) -> int:
        return sum(s.goals_out_of_limits for s in self.servos)

    # -- serving
    def _serve(self) -> None:
        while not self._stop.is_set():
            with self._lock:
                fd = self._master
            if fd is None:
                time.sleep(0.002)
                continue
            try:
                ready, _, _ = select.select([fd], [], [], 0.02)
                if not ready:
                    continue
                chunk = os.read(fd, 4096)
            except OSError:
                time.sleep(0.002)
                continue
            with self._lock:
                if fd != self._master:
                    continue
                self._buf += chunk
                self._drain_buffer()

    def _drain_buffer(self) -> None:
        parse = self._parse1 if self.protocol == 1.0 else self._parse2
        while True:
            consumed = parse()
            if not consumed:
                return

    def _host_baud(self) -> int:
        try:
            return _baud_of_tty(self._master) if self._master is not None else 0
        except termios.error:
            return 0

    def _parse1(self) -> bool:
        buf = self._buf
        start = buf.find(b"\xff\xff")
        if start < 0:
            del buf[: max(0, len(buf) - 1)]
            return False
        del buf[:start]
        while len(buf) >= 3 and buf[2] == 0xFF:  # FF FF FF ...: slide to the last pair
            del buf[0]
        if len(buf) < 4:
            return False
        length = buf[3]
        total = length + 4
        if len(buf) < total:
            return False
        pkt = bytes(buf[:total])
        del buf[:total]
        self.stats.packets += 1
        if checksum1(pkt[2:-1]) != pkt[-1]:
            self.stats.bad_packets += 1
            self._handle(pkt[2], None, b"", crc_ok=False)
            return True
        self._handle(pkt[2], pkt[4], pkt[5:-1], crc_ok=True)
        return True

    def _parse2(self) -> bool:
        buf = self._buf
        start = buf.find(b"\xff\xff\xfd\x00")
        if start < 0:
            del buf[: max(0, len(buf) - 3)]
            return False
        del buf[:start]
        if len(buf) < 7:
            return False
        length = buf[5] | (buf[6] << 8)
        total = length + 7
        if length < 3 or length > 1024:
            del buf[:4]
            return True
        if len(buf) < total:
            return False
        pkt = bytes(buf[:total])
        del buf[:total]
        self.stats.packets += 1
        crc = pkt[-2] | (pkt[-1] << 8)
        if crc16(pkt[:-2]) != crc:
            self.stats.bad_packets += 1
            self._handle(pkt[4], None, b"", crc_ok=False)
            return True
        body = unstuff(pkt[7:-2])
        self._handle(pkt[4], body[0], body[1:], crc_ok=True)
        return True

    # -- instruction semantics
    def _listening(self) -> list[EmulatedServo]:
        host = self._host_baud()
        out = [s for s in self.servos if s.present and _baud_matches(host, s.baud)]
        if len(out) < sum(1 for s in self.servos if s.present):
            self.stats.ignored_wrong_baud += 1
        return out

    def _handle(self, dxl_id: int, inst: int | None, params: bytes, crc_ok: bool) -> None:
        servos = self._listening()
        p1 = self.protocol == 1.0
        targets = [s for s in servos if s.id == dxl_id]
        if not crc_ok:
            for s in targets:  # a corrupted instruction: 1.0 says so, 2.0 says CRC error
                self._reply(s, s.error_byte(ERR_CHECKSUM if p1 else P2_CRC_ERR), b"", srl_needed=0)
            return
        replies: list[tuple[EmulatedServo, int, bytes]] = []
        if inst == INST_PING:
            if dxl_id == BROADCAST and not p1:
                for s in sorted(servos, key=lambda s: s.id):
                    replies.append((s, s.error_byte(), self._ping_params(s)))
            for s in targets:
                replies.append((s, s.error_byte(), b"" if p1 else self._ping_params(s)))
            self._send(replies, srl_needed=0)
        elif inst == INST_READ:
            addr, length = (
                (params[0], params[1])
                if p1
                else (params[0] | params[1] << 8, params[2] | params[3] << 8)
            )
            for s in targets:
                replies.append((s, s.error_byte(), s.read(addr, length)))
            self._send(replies, srl_needed=1)
        elif inst == INST_WRITE:
            split = 1 if p1 else 2
            addr = params[0] if p1 else params[0] | params[1] << 8
            data = params[split:]
            recipients = servos if dxl_id == BROADCAST else targets
            for s in list(recipients):
                extra = s.write(addr, data)
                if dxl_id != BROADCAST:
                    replies.append((s, s.error_byte(extra), b""))
            self._send(replies, srl_needed=2)
        elif inst == INST_SYNC_WRITE and dxl_id == BROADCAST:
            if p1:
                addr, length, rest = params[0], params[1], params[2:]
            else:
                addr, length, rest = (
                    params[0] | params[1] << 8,
                    params[2] | params[3] << 8,
                    params[4:],
                )
            step = length + 1
            by_id = {s.id: s for s in servos}
            for i in range(0, len(rest) - step + 1, step):
                s = by_id.get(rest[i])
                if s is not None:
                    s.write(addr, rest[i + 1 : i + step])
        elif inst == INST_BULK_READ and dxl_id == BROADCAST:
            by_id = {s.id: s for s in servos}
            if p1:
                body = params[1:]  # leading 0x00
                items = [(body[i + 1], body[i + 2], body[i]) for i in range(0, len(body) - 2, 3)]
            else:
                items = [
                    (
                        params[i],
                        params[i + 1] | params[i + 2] << 8,
                        params[i + 3] | params[i + 4] << 8,
                    )
                    for i in range(0, len(params) - 4, 5)
                ]
            for sid, addr, length in items:
                s = by_id.get(sid)
                if s is not None:
                    replies.append((s, s.error_byte(), s.read(addr, length)))
            self._send(replies, srl_needed=1, broadcast=True)
        elif inst == INST_SYNC_READ and not p1 and dxl_id == BROADCAST:
            addr, length = params[0] | params[1] << 8, params[2] | params[3] << 8
            by_id = {s.id: s for s in servos}
            for sid in params[4:]:
                s = by_id.get(sid)
                if s is not None:
                    replies.append((s, s.error_byte(), s.read(addr, length)))
            self._send(replies, srl_needed=1, broadcast=True)
        else:
            for s in targets:
                replies.append((s, s.error_byte(ERR_INSTRUCTION if p1 else P2_INST_ERR), b""))
            self._send(replies, srl_needed=2)

    def _ping_params(self, s: EmulatedServo) -> bytes:
        return s.get("model_number").to_bytes(2, "little") + bytes([s.get("firmware_version")])

    def _reply(self, s: EmulatedServo, err: int, params: bytes, srl_needed: int) -> None:
        self._send([(s, err, params)], srl_needed)

    def _send(
        self,
        replies: list[tuple[EmulatedServo, int, bytes]],
        srl_needed: int,
        broadcast: bool = False,
    ) -> None:
        """Serialise status packets the way the wire would, applying injected faults."""
        out = bytearray()
        host = self._host_baud() or 1_000_000
        wait = 0.0
        ids = [s.id for s, _, _ in replies]
        collided = {i for i in ids if ids.count(i) > 1} if not broadcast else set()
        for s, err, params in replies:
            if s.get("status_return_level") < srl_needed:
                continue
            pkt = (
                packet1(s.id, err, params)
                if self.protocol == 1.0
                else packet2(s.id, INST_STATUS, bytes([err]) + params)
            )
            if s.id in collided:  # two servos with one ID answer on top of each other
                pkt = bytes(b ^ 0x5A for b in pkt)
            fault = self._take_fault(s.id)
            wait += s.get("return_delay_time") * 2e-6
            if fault is not None and fault.kind == "drop":
                self.stats.applied["drop"] += 1
                continue
            if fault is not None and fault.kind == "corrupt":
                self.stats.applied["corrupt"] += 1
                pkt = pkt[:-1] + bytes([pkt[-1] ^ 0xA5])
            if fault is not None and fault.kind == "late":
                self.stats.applied["late"] += 1
                self._later(fault.delay_s, pkt)
                continue
            if self.wire_time:
                wait += len(pkt) * 10.0 / host
            if wait > 0.0005 and out:  # what is on the wire so far goes out first
                self._write(bytes(out))
                out.clear()
            if wait > 0.0005:
                time.sleep(wait)
                wait = 0.0
            out += pkt
        if out:
            self._write(bytes(out))

    def _take_fault(self, servo_id: int) -> _Fault | None:
        for f in self._faults:
            if f.remaining > 0 and (f.servo_id is None or f.servo_id == servo_id):
                f.remaining -= 1
                if f.remaining == 0:
                    self._faults.remove(f)
                return f
        if self.fault_rates:
            u = self._rate_rng.random()
            for kind, p in self.fault_rates.items():
                if u < p:
                    return _Fault(kind, 0, servo_id, self.late_delay_s)
                u -= p
        return None

    def _write(self, data: bytes) -> None:
        fd = self._master
        if fd is None:
            return
        with contextlib.suppress(OSError):
            os.write(fd, data)

    def _later(self, delay: float, data: bytes) -> None:
        gen = self._generation

        def fire() -> None:
            with self._lock:
                if gen == self._generation:
                    self._write(data)

        t = threading.Timer(delay, fire)
        t.daemon = True
        self._timers = [x for x in self._timers if x.is_alive()] + [t]
        t.start()


def polaris_bus(
    protocol: float = 1.0,
    *,
    baud: int = 2_000_000,
    ids: Iterable[int] | None = None,
    models: dict[int, str] | None = None,
    **kwargs: object,
) -> EmulatedBus:
    """The Polaris robot's bus: ids 1..20, MX-106 legs (1-12), MX-64 arms (13-18),
    MX-28 neck (19-20), unless ``models`` says otherwise."""
    ids = list(range(1, 21)) if ids is None else list(ids)
    models = models or {i: ("MX-106" if i <= 12 else "MX-64" if i <= 18 else "MX-28") for i in ids}
    servos = [EmulatedServo(i, models[i], protocol, baud=baud) for i in ids]
    return EmulatedBus(servos, protocol, **kwargs)  # type: ignore[arg-type]


def robot_bus(
    robot: object,
    protocol: float = 1.0,
    *,
    baud: int = 2_000_000,
    at: str = "home",
    **kwargs: object,
) -> EmulatedBus:
    """A bus with one emulated servo per joint of ``robot`` (a RobotSpec).

    Each servo's :attr:`~EmulatedServo.goal_range` is robot.toml's joint range in ticks,
    computed here independently of the backend, so every goal that leaves the process
    outside the limits is counted.  ``at``: "home" (servos start at ``home_q``) or
    "centre" (tick 2048).
    """
    servos = []
    joints = robot.joints  # type: ignore[attr-defined]
    home = robot.home_q  # type: ignore[attr-defined]
    for i, j in enumerate(joints):
        table = load_table(j.servo_model, protocol)

        def tick(q: float, j: object = j, table: ControlTable = table) -> float:
            return table.centre_tick + (j.sign * q + j.offset) / table.rad_per_tick  # type: ignore[attr-defined]

        pos = tick(float(home[i])) if at == "home" else table.centre_tick
        s = EmulatedServo(j.servo_id, j.servo_model, protocol, baud=baud, position=int(round(pos)))
        s.set("return_delay_time", 0)  # as `polaris servo setup` leaves it
        a, b = sorted((tick(j.lower), tick(j.upper)))
        s.goal_range = (math.floor(a + 1e-9), math.ceil(b - 1e-9))
        servos.append(s)
    return EmulatedBus(servos, protocol, **kwargs)  # type: ignore[arg-type]
