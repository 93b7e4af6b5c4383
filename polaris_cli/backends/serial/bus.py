"""One Dynamixel bus through the official ``dynamixel_sdk``, with its known traps handled.

Traps (each has a test against the emulated bus):

* The SDK's reply timeout is ``tx_time * length + 2 * LATENCY_TIMER + 2`` ms, with the
  module constant ``LATENCY_TIMER = 16``.  :class:`LatencyPortHandler` uses the
  adapter's real latency instead (1 ms once the FTDI timer is set to 1), so a lost reply
  costs ~4 ms instead of 34 ms, and never touches the global.
* ``GroupBulkRead`` under protocol 1.0 calls ``bulkReadTx`` with an argument the 1.0
  handler does not take (TypeError in 4.x).  :meth:`DynamixelBus.read_block` sends the
  BULK_READ (1.0) or SYNC_READ (2.0) itself and collects the status packets with
  ``rxPacket``, sorted by servo id, keeping each servo's error byte (the group classes
  drop it).  ``readRx(id)`` is not used: it discards every other servo's packet while it
  waits for ``id``, so one lost reply failed every servo after it in that read.
* Replies that arrive after their timeout would be taken as the answer to the next
  request (dynamixel-sdk < 4.0.5 returned such stale data; the pin is checked).  After
  any failed transaction the bus waits a short guard time and flushes its input.
* The SDK polls the port in a busy loop; :class:`LatencyPortHandler` waits in
  ``select`` instead, so a weak CPU (the thesis's i3 / Celeron) keeps its cycles.
* FTDI adapters default to a 16 ms latency timer: :func:`ftdi_latency_ms` reads it from
  sysfs and :func:`latency_warning` says how to set it to 1.

Every call holds one lock: the control loop, a watchdog and a CLI never interleave
packets on the half-duplex wire.
"""

from __future__ import annotations

import contextlib
import glob
import os
import select
import termios
import threading
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path

from polaris_cli.backends.serial.control_table import ControlTable, Register, table_for_number
from polaris_cli.errors import DeviceError

MIN_SDK = (4, 0, 5)
FTDI_DEFAULT_LATENCY_MS = 16

COMM_SUCCESS = 0
COMM_RX_TIMEOUT = -3001
COMM_RX_CORRUPT = -3002
#: pings per id that must not be missed (the robot's ids, or a short --ids list)
SCAN_TRIES = 3


class PortLost(DeviceError):
    """The serial port itself failed (unplugged adapter); reconnecting may help."""


def _sdk():  # noqa: ANN202 - the module
    """Import dynamixel_sdk, checking the version pin (stale replies before 4.0.5)."""
    try:
        import dynamixel_sdk
    except ImportError as exc:  # pragma: no cover - it is a dependency
        raise DeviceError(
            "the serial backend needs dynamixel-sdk: pip install 'dynamixel-sdk>=4.0.5'"
        ) from exc
    try:
        version = metadata.version("dynamixel-sdk")
        parts = tuple(int(p) for p in version.split(".")[:3] if p.isdigit())
    except (metadata.PackageNotFoundError, ValueError):  # pragma: no cover
        return dynamixel_sdk
    if parts < MIN_SDK:
        raise DeviceError(
            f"dynamixel-sdk {version} returns stale replies after a timeout; "
            "pip install -U 'dynamixel-sdk>=4.0.5'"
        )
    return dynamixel_sdk


def ftdi_latency_ms(port: str) -> int | None:
    """The FTDI latency timer of ``port`` from sysfs; None if it is not an FTDI tty."""
    try:
        real = Path(os.path.realpath(port)).name
    except OSError:
        return None
    node = Path("/sys/bus/usb-serial/devices") / real / "latency_timer"
    try:
        return int(node.read_text().strip())
    except (OSError, ValueError):
        return None


def latency_warning(port: str, latency: int | None) -> str | None:
    """The one-line warning for a slow FTDI latency timer, or None."""
    if latency is None or latency <= 1:
        return None
    tty = Path(os.path.realpath(port)).name
    return (
        f"{port}: FTDI latency timer is {latency} ms, so every bus read waits up to "
        f"{latency} ms; set it to 1: echo 1 | sudo tee "
        f"/sys/bus/usb-serial/devices/{tty}/latency_timer (or a udev rule: "
        'ACTION=="add", SUBSYSTEM=="usb-serial", DRIVER=="ftdi_sio", '
        'ATTR{latency_timer}="1")'
    )


def resolve_port(port: str | Callable[[], Sequence[str]]) -> list[str]:
    """Candidate paths for ``port``: a path, a glob (``/dev/ttyUSB*``) or a callable.

    After an unplug the adapter often comes back under another name (ttyUSB0 ->
    ttyUSB1); a pattern or a ``/dev/serial/by-id/...`` link finds it again.
    """
    if callable(port):
        return list(port())
    if any(c in port for c in "*?["):
        return sorted(glob.glob(port))
    return [port] if os.path.exists(port) else []


def make_port_handler(path: str, latency_ms: float, margin_ms: float):  # noqa: ANN201
    """A PortHandler whose reply timeout uses this adapter's latency, not the global."""
    sdk = _sdk()

    class LatencyPortHandler(sdk.PortHandler):
        def readPort(self, length: int) -> bytes:  # noqa: N802 - SDK name
            """Wait (without spinning) up to 1 ms for bytes: the SDK polls a timeout-0
            port in a busy loop, which starves a weak CPU and every other thread."""
            data = self.ser.read(length)
            if not data:
                left_ms = self.packet_timeout - self.getTimeSinceStart()
                if left_ms > 0:
                    select.select([self.ser.fileno()], [], [], min(left_ms, 1.0) / 1000.0)
                    data = self.ser.read(length)
            return data

        def setPacketTimeout(self, packet_length: int) -> None:  # noqa: N802 - SDK name
            self.packet_start_time = self.getCurrentTime()
            self.packet_timeout = (
                self.tx_time_per_byte * packet_length + 2.0 * latency_ms + margin_ms
            )

    return LatencyPortHandler(path)


@dataclass(frozen=True)
class Found:
    """A servo that answered a ping."""

    id: int
    model_number: int
    model: str | None
    protocol: float
    baud: int


@dataclass
class BlockReply:
    """One servo's answer to the per-cycle block read."""

    ok: bool
    values: dict[str, int]
    error: int = 0
    result: int = COMM_SUCCESS


class DynamixelBus:
    """A port, a protocol, a baud rate, and one lock around every packet."""

    def __init__(
        self,
        port: str,
        baud: int,
        protocol: float,
        *,
        latency_ms: float | None = None,
        margin_ms: float | None = None,
        flush_guard_s: float = 0.002,
    ) -> None:
        self.port_name = port
        self.baud = int(baud)
        self.protocol = float(protocol)
        self.lock = threading.RLock()
        self.measured_latency = ftdi_latency_ms(port)
        if latency_ms is None:
            latency_ms = 1.0 if self.measured_latency is None else float(self.measured_latency)
        self.latency_ms = latency_ms
        if margin_ms is None:  # slow adapters (or a loaded CPU hosting an emulator) need more
            margin_ms = float(os.environ.get("POLARIS_DXL_MARGIN_MS", "5"))
        self.margin_ms = margin_ms
        self.flush_guard_s = flush_guard_s
        self._sdk = _sdk()
        self.ph = self._sdk.PacketHandler(self.protocol)
        self.port = None
        self.failures = 0  # transactions that timed out or were corrupt

    # -- port
    def open(self) -> DynamixelBus:
        with self.lock:
            port = make_port_handler(self.port_name, self.latency_ms, self.margin_ms)
            try:
                port.setBaudRate(self.baud) if port.getCFlagBaud(self.baud) > 0 else None
                ok = port.is_open
            except Exception as exc:  # serial.SerialException, OSError
                raise PortLost(
                    f"cannot open {self.port_name}: {exc}; check the cable and --port"
                ) from exc
            if not ok:
                raise DeviceError(f"{self.baud} bit/s is not a baud rate the SDK can set")
            self.port = port
        return self

    def close(self) -> None:
        with self.lock:
            if self.port is not None:
                with contextlib.suppress(Exception):
                    self.port.closePort()
            self.port = None

    def set_host_baud(self, baud: int) -> None:
        """Re-open the host side at ``baud`` (the servos' register is another matter)."""
        with self.lock:
            self.baud = int(baud)
            try:
                ok = self._port.setBaudRate(self.baud)
            except Exception as exc:
                raise PortLost(f"{self.port_name}: {exc}") from exc
            if not ok:
                raise DeviceError(f"{baud} bit/s is not a baud rate the SDK can set")

    def __enter__(self) -> DynamixelBus:
        return self.open()

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def _port(self):  # noqa: ANN202
        if self.port is None:
            raise PortLost(f"{self.port_name} is not open")
        return self.port

    def _call(self, fn: Callable, *args: object):  # noqa: ANN202
        """Run one SDK call under the lock; port-level exceptions become PortLost."""
        with self.lock:
            port = self._port
            try:
                out = fn(port, *args)
            except (OSError, termios.error) as exc:
                self._poison()
                raise PortLost(f"{self.port_name}: {exc}") from exc
            except Exception as exc:
                if type(exc).__name__ == "SerialException":
                    self._poison()
                    raise PortLost(f"{self.port_name}: {exc}") from exc
                raise
            finally:
                port.is_using = False
            return out

    def _poison(self) -> None:
        with contextlib.suppress(Exception):
            self._port.closePort()
        self.port = None

    def _after_failure(self, wait: bool = True) -> None:
        """Wait out a late reply, then drop it, so it never answers the next request.

        ``wait=False`` (the per-tick block read) only flushes: its status packets are
        sorted by id and the SDK flushes the input before every request anyway, so the
        guard time would only make the tick late."""
        self.failures += 1
        if wait:
            time.sleep(self.flush_guard_s)
        with contextlib.suppress(Exception):
            self._port.clearPort()

    # -- single-servo access
    def ping(self, dxl_id: int) -> int | None:
        """The model number, or None if nothing answered."""
        model, result, _ = self._call(self.ph.ping, dxl_id)
        if result != COMM_SUCCESS:
            self._after_failure()
            return None
        return int(model)

    def broadcast_ping(self) -> dict[int, int] | None:
        """2.0 only: {id: model_number} in one round trip; None under 1.0."""
        if self.protocol != 2.0:
            return None
        data, result = self._call(self.ph.broadcastPing)
        if result != COMM_SUCCESS and not data:
            return {}
        return {int(i): int(v[0]) for i, v in data.items()}

    def scan(self, ids: Iterable[int] = range(0, 253), expect: Iterable[int] = ()) -> list[Found]:
        """The servos among ``ids`` that answer a ping.

        A lost reply must not lose a servo: the ids in ``expect`` (the robot's) get
        :data:`SCAN_TRIES` pings, and so does every id of a short list; under 2.0 a long
        list is one broadcast ping, sent twice, and then single pings for the expected
        ids that did not answer it (a broadcast reply lost among 20 is a servo lost)."""
        wanted = set(ids)
        expect = set(expect) & wanted
        found: list[Found] = []
        models: dict[int, int] = {}
        short = len(wanted) <= 40
        # 2.0's broadcast ping waits ~0.8 s whatever answers; per-id pings beat it for few ids
        if self.protocol == 2.0 and not short:
            for _ in range(2):
                models.update(self.broadcast_ping() or {})
            left = sorted(expect - set(models))
        else:
            left = sorted(wanted)
        for i in left:
            for _ in range(SCAN_TRIES if short or i in expect else 1):
                m = self.ping(i)
                if m is not None:
                    models[i] = m
                    break
        for i, number in sorted(models.items()):
            if i not in wanted:
                continue
            table = table_for_number(number, self.protocol)
            found.append(Found(i, number, table.model if table else None, self.protocol, self.baud))
        return found

    def read(self, dxl_id: int, reg: Register) -> tuple[int | None, int]:
        """(value, error byte); value None when the servo did not answer.

        The SDK matches a status packet to its request by id alone, so a late reply to
        an earlier request (a write's empty status, a shorter read) can be taken as this
        one's answer; its ``readNByteTxRx`` then fails with IndexError.  The length is
        checked here instead and such a packet counts as a failed read.
        """
        data, result, error = self._call(self.ph.readTxRx, dxl_id, reg.addr, reg.size)
        if result != COMM_SUCCESS or len(data) != reg.size:
            self._after_failure()
            return None, 0
        return int.from_bytes(bytes(data), "little"), int(error)

    def write(
        self, dxl_id: int, reg: Register, value: int, *, torque_off_checked: bool = False
    ) -> tuple[bool, int]:
        """Write one register; EEPROM only when the caller has checked torque is off."""
        if reg.eeprom and not torque_off_checked:
            raise DeviceError(f"refusing to write EEPROM register {reg.name} with torque unknown")
        fn = {1: self.ph.write1ByteTxRx, 2: self.ph.write2ByteTxRx, 4: self.ph.write4ByteTxRx}[
            reg.size
        ]
        result, error = self._call(fn, dxl_id, reg.addr, int(value) & ((1 << (8 * reg.size)) - 1))
        if result != COMM_SUCCESS:
            self._after_failure()
            return False, 0
        return True, int(error)

    def write_broadcast(self, reg: Register, value: int) -> None:
        """Unacknowledged write to every servo (torque off in an emergency)."""
        fn = {
            1: self.ph.write1ByteTxOnly,
            2: self.ph.write2ByteTxOnly,
            4: self.ph.write4ByteTxOnly,
        }[reg.size]
        self._call(fn, 0xFE, reg.addr, int(value))

    # -- group access
    def sync_write(self, reg: Register, values: dict[int, int]) -> None:
        """One SYNC_WRITE packet carrying ``reg`` for every servo (no replies)."""
        if not values:
            return
        size = reg.size
        param: list[int] = []
        for dxl_id, v in values.items():
            param.append(dxl_id)
            param.extend((int(v) & ((1 << (8 * size)) - 1)).to_bytes(size, "little"))
        result = self._call(self.ph.syncWriteTxOnly, reg.addr, size, param, len(param))
        if result != COMM_SUCCESS:
            raise PortLost(f"{self.port_name}: sync write failed ({self.ph.getTxRxResult(result)})")

    def read_block(
        self, tables: dict[int, ControlTable], first: str, last: str, names: Sequence[str]
    ) -> dict[int, BlockReply]:
        """One BULK_READ (1.0) or SYNC_READ (2.0) of registers ``first``..``last``.

        Replies are collected as they come (:meth:`_status_packets`); a servo that does
        not answer (or answers corrupt, or late) gets ``ok=False`` and costs no other
        servo its reading.
        """
        ids = list(tables)
        spans = {}
        for i in ids:
            t = tables[i]
            start = t.reg(first).addr
            end = t.reg(last).addr + t.reg(last).size
            spans[i] = (start, end - start)
        with self.lock:
            port = self._port
            same = len({spans[i] for i in ids}) == 1
            if self.protocol == 2.0 and same:
                start, length = spans[ids[0]]
                result = self._call(self.ph.syncReadTx, start, length, ids, len(ids), False)
            else:
                param: list[int] = []
                for i in ids:
                    start, length = spans[i]
                    if self.protocol == 1.0:
                        param += [length, i, start]
                    else:
                        param += [i, start & 0xFF, start >> 8, length & 0xFF, length >> 8]
                if self.protocol == 1.0:  # the 1.0 handler takes no fast_option (SDK trap)
                    result = self._call(self.ph.bulkReadTx, param, len(param))
                else:
                    result = self._call(self.ph.bulkReadTx, param, len(param), False)
            if result != COMM_SUCCESS:
                raise PortLost(
                    f"{self.port_name}: bulk read not sent ({self.ph.getTxRxResult(result)})"
                )
            out: dict[int, BlockReply] = {}
            failed = False
            packets = self._call(self._status_packets, set(ids))
            for i in ids:
                start, length = spans[i]
                data, err = packets.get(i, ([], 0))
                if len(data) < length:  # no packet (timed out), or a short one
                    out[i] = BlockReply(False, {}, 0, COMM_RX_TIMEOUT)
                    failed = True
                    continue
                t = tables[i]
                vals = {}
                for n in names:
                    r = t.reg(n)
                    off = r.addr - start
                    vals[n] = int.from_bytes(bytes(data[off : off + r.size]), "little")
                out[i] = BlockReply(True, vals, int(err))
            port.is_using = False
            if failed:
                self._after_failure(wait=False)
            return out

    def _status_packets(self, port: object, ids: set[int]) -> dict[int, tuple[list[int], int]]:
        """The status packets of one bulk/sync read, by servo id: (parameters, error
        byte), until every id has answered or the reply window has passed.

        Packets are taken as they come and sorted by their id, so a lost, late or corrupt
        reply costs only its own servo's reading.  (The SDK's ``readRx(id)`` discards
        every packet that is not ``id`` while it waits: one lost reply made every servo
        after it in that read fail too.)  A packet for an id already answered, or not
        asked, is dropped."""
        p2 = self.protocol == 2.0
        id_at, err_at, data_at = (4, 8, 9) if p2 else (2, 4, 5)
        got: dict[int, tuple[list[int], int]] = {}
        for _ in range(3 * len(ids) + 3):  # corrupt packets are skipped, but not for ever
            if len(got) == len(ids):
                break
            rx, res = self.ph.rxPacket(port, False) if p2 else self.ph.rxPacket(port)
            if res == COMM_RX_CORRUPT:
                continue
            if res != COMM_SUCCESS:
                break
            i = int(rx[id_at])
            if i in ids and i not in got:
                got[i] = (list(rx[data_at:]), int(rx[err_at]))
        return got


def scan_bauds(
    port: str,
    bauds: Sequence[int],
    protocols: Sequence[float],
    ids: Iterable[int] = range(0, 253),
    *,
    expect: Iterable[int] = (),
    latency_ms: float | None = None,
) -> list[Found]:
    """Every servo at every (baud, protocol) tried; the first sighting of an id wins;
    ``expect`` (the robot's ids) are pinged until they answer (:meth:`DynamixelBus.scan`)."""
    ids = list(ids)
    expect = set(expect)
    found: dict[int, Found] = {}
    for proto in protocols:
        for baud in bauds:
            with DynamixelBus(port, baud, proto, latency_ms=latency_ms) as bus:
                for f in bus.scan([i for i in ids if i not in found], expect - set(found)):
                    found.setdefault(f.id, f)
    return [found[i] for i in sorted(found)]
