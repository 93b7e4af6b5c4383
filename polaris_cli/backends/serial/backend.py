"""The real robot: Dynamixel servos on one bus and an IMU, behind the Backend interface.

One tick is: ``read()`` = one BULK_READ (1.0) / SYNC_READ (2.0) of position, speed,
load, voltage and temperature for every servo, plus the newest IMU sample;
``write()`` = one SYNC_WRITE of goal positions; ``step()`` = sleep to the next tick.

Safety, in the order a goal position meets it:

1. clamped to robot.toml's joint limits, converted to ticks, clamped again to the
   integer tick range inside those limits and to the servo's own angle-limit registers,
   so nothing outside the limits ever leaves the process;
2. after a reconnect, goals are slewed from where the robot *is* (present positions)
   at ``resume_speed``, never resumed from where the controller thinks it is;
3. watchdogs on every read: temperature, voltage, servo error bits, an IMU silent for
   more than 20 ms, and read failures per servo (5 in a row, or no valid reply for
   50 ms; one lost reply costs only its own servo's reading).  Any of them switches
   torque off and raises :class:`~polaris_cli.errors.SafetyStop` with one message;
4. ``close()`` always switches torque off (broadcast, then confirmed per servo).

Unplug/replug: when the port itself fails (the USB2Dynamixel "disconnected and
reconnected regularly", thesis §3.2.1.3), the backend looks for the port again for
``reconnect_timeout_s`` through its port spec (a path, a glob such as ``/dev/ttyUSB*``,
or a callable), reopens it, pings every servo, reads present positions, holds them, and
ramps from there.  The servos keep their last goal while the adapter is away.
"""

from __future__ import annotations

import contextlib
import math
import os
import statistics
import time
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, ClassVar

import numpy as np

from polaris_cli.backends.base import Backend
from polaris_cli.backends.serial.bus import (
    BlockReply,
    DynamixelBus,
    PortLost,
    latency_warning,
    resolve_port,
)
from polaris_cli.backends.serial.control_table import ControlTable, load_table
from polaris_cli.backends.serial.imu import ImuReader, nan_sample
from polaris_cli.backends.serial.setup import gain_registers
from polaris_cli.errors import DeviceError, SafetyStop
from polaris_cli.types import JointTargets, Observation, ServoStatus, Surface

if TYPE_CHECKING:
    from polaris_cli.robot import JointSpec, RobotSpec

STATUS_REGS = (
    "present_position",
    "present_speed",
    "present_load",
    "present_voltage",
    "present_temperature",
)
#: error bits that stop the robot: input voltage, overheating, overload
HARDWARE_ERROR_MASK = 0x01 | 0x04 | 0x20


@dataclass(frozen=True)
class SafetyConfig:
    """Watchdog thresholds; the defaults suit MX servos on a 4-cell (14.8 V) battery."""

    max_temperature_c: float = 70.0
    min_voltage: float = 10.5
    max_voltage: float = 16.8
    error_mask: int = HARDWARE_ERROR_MASK
    imu_silence_s: float = 0.020
    max_consecutive_failures: int = 5
    #: s: a servo with no valid reply for this long stops the robot, however few reads
    #: that was (reads that time out make ticks late: 5 of them took 102 ms, measured)
    max_silence_s: float = 0.05
    torque_limit: float = 0.8  # fraction of the servo's maximum
    reconnect_timeout_s: float = 2.0
    resume_speed: float = 0.5  # rad/s while catching up after a reconnect


@dataclass
class TickStats:
    """Tick timing: each tick's lateness against its schedule; overruns = ticks whose
    read + control + write ran past the deadline."""

    period: float
    lateness: list[float] = field(default_factory=list)
    overruns: int = 0

    def summary(self) -> dict[str, float | int]:
        late = sorted(self.lateness) or [0.0]
        p99 = late[min(len(late) - 1, int(math.ceil(0.99 * len(late))) - 1)]
        return {
            "ticks": len(self.lateness),
            "period_ms": self.period * 1e3,
            "jitter_median_ms": statistics.median(late) * 1e3,
            "jitter_p99_ms": p99 * 1e3,
            "jitter_max_ms": late[-1] * 1e3,
            "overruns": self.overruns,
        }


@dataclass
class _Joint:
    spec: JointSpec
    table: ControlTable
    lo_tick: int
    hi_tick: int


class SerialBackend(Backend):
    """Dynamixel servos (protocol 1.0 or 2.0) plus an optional IMU reader."""

    name: ClassVar[str] = "serial"
    description: ClassVar[str] = "real robot: Dynamixel bus (dynamixel-sdk) and IMU"

    def __init__(
        self,
        port: str | Callable[[], Sequence[str]] | None = None,
        baud: int = 2_000_000,
        protocol: float = 1.0,
        imu: ImuReader | None = None,
        safety: SafetyConfig | None = None,
        *,
        latency_ms: float | None = None,
        home_on_reset: bool = True,
        home_speed: float = 0.5,
    ) -> None:
        self.port_spec = (
            port if port is not None else os.environ.get("POLARIS_PORT", "/dev/ttyUSB*")
        )
        self.baud = baud
        self.protocol = float(protocol)
        self.imu = imu
        self.safety = safety or SafetyConfig()
        self.latency_ms = latency_ms
        self.home_on_reset = home_on_reset
        self.home_speed = home_speed
        self.bus: DynamixelBus | None = None
        self.robot: RobotSpec | None = None
        self._joints: list[_Joint] = []
        self._cmd_q: np.ndarray | None = None  # last goal sent, rad
        self._ramping = False
        self._fails: np.ndarray = np.zeros(0, dtype=int)
        self._good_at: np.ndarray = np.zeros(0)  # monotonic time of each servo's last reply
        self._last_good: dict[int, dict[str, int]] = {}
        self._t0 = 0.0
        self._next_tick = 0.0
        self._lag = 0.0  # s of schedule given up since take_lag (see step)
        self.stats = TickStats(self.dt)
        self.stopped: str | None = None
        self.reconnects = 0
        self.stale_reads = 0
        self.events: list[str] = []
        self._burst: tuple = ()
        self._imu_offset = math.inf  # s: IMU clock -> backend clock

    # ------------------------------------------------------------------ conversions
    def _to_ticks(self, j: _Joint, q: float) -> float:
        return j.table.centre_tick + (j.spec.sign * q + j.spec.offset) / j.table.rad_per_tick

    def _to_q(self, j: _Joint, tick: float) -> float:
        return j.spec.sign * ((tick - j.table.centre_tick) * j.table.rad_per_tick - j.spec.offset)

    def goal_ticks(self, q: np.ndarray) -> dict[int, int]:
        """Joint angles to goal ticks, clamped twice: nothing outside the limits leaves."""
        out = {}
        for j, qi in zip(self._joints, q, strict=True):
            qi = min(max(float(qi), j.spec.lower), j.spec.upper)
            tick = int(round(self._to_ticks(j, qi)))
            out[j.spec.servo_id] = min(max(tick, j.lo_tick), j.hi_tick)
        return out

    def tick_range(self, j: _Joint, servo_lo: int, servo_hi: int) -> tuple[int, int]:
        a, b = sorted((self._to_ticks(j, j.spec.lower), self._to_ticks(j, j.spec.upper)))
        lo = max(math.ceil(a - 1e-9), servo_lo, 0)
        hi = min(math.floor(b + 1e-9), servo_hi, j.table.max_tick)
        if lo > hi:
            raise DeviceError(
                f"servo {j.spec.servo_id} ({j.spec.name}): its angle limits [{servo_lo}, "
                f"{servo_hi}] ticks leave no room inside robot.toml's limits; "
                "run `polaris servo setup` to write them"
            )
        return lo, hi

    # ------------------------------------------------------------------ life cycle
    def _open_bus(self, deadline: float | None = None) -> DynamixelBus:
        """Find the port (a path, glob or callable), open it, and check a servo answers:
        with ``/dev/ttyUSB*`` the IMU's Arduino may be a candidate too."""
        assert self.robot is not None
        probe = [j.servo_id for j in self.robot.joints[:3]]
        tried: list[str] = []
        while True:
            for path in resolve_port(self.port_spec):
                tried.append(path)
                bus = DynamixelBus(path, self.baud, self.protocol, latency_ms=self.latency_ms)
                try:
                    bus.open()
                except PortLost:
                    continue
                if any(bus.ping(i) is not None for i in probe):
                    return bus
                bus.close()
            if deadline is None or time.monotonic() > deadline:
                where = ", ".join(sorted(set(tried))) or "no such device"
                raise DeviceError(
                    f"no Dynamixel bus at {self.port_spec} ({where}) at {self.baud} bit/s, "
                    f"protocol {self.protocol:g}; check the cable, or pass --port/--baud/--protocol"
                )
            time.sleep(0.01)

    def reset(self, robot: RobotSpec, surface: Surface | None = None, seed: int = 0) -> Observation:
        """Open the bus, check every servo, hold where the robot is, torque on, go home."""
        self.robot = robot
        self.dt = 1.0 / robot.control_hz
        self.stats = TickStats(self.dt)
        self.stopped = None
        self._joints = []
        bus = self._open_bus()
        self.bus = bus
        msg = latency_warning(bus.port_name, bus.measured_latency)
        if msg:
            warnings.warn(msg, stacklevel=2)
            self.events.append(msg)
        joints: list[_Joint] = []
        for js in robot.joints:
            table = load_table(js.servo_model, self.protocol)
            number = bus.ping(js.servo_id)
            if number is None:
                number = bus.ping(js.servo_id)  # one retry: a reply may be lost
            if number is None:
                self._abort()
                raise DeviceError(
                    f"servo {js.servo_id} ({js.name}) does not answer on {bus.port_name} at "
                    f"{self.baud} bit/s, protocol {self.protocol:g}; run `polaris servo scan`"
                )
            if number != table.model_number:
                self._abort()
                raise DeviceError(
                    f"servo {js.servo_id} ({js.name}) reports model number {number}, robot.toml "
                    f"says {js.servo_model} ({table.model_number}); fix robot.toml or the wiring"
                )
            lo = self._read_reg(js.servo_id, table, "min_position_limit")
            hi = self._read_reg(js.servo_id, table, "max_position_limit")
            j = _Joint(js, table, 0, table.max_tick)
            j.lo_tick, j.hi_tick = self.tick_range(j, lo, hi)
            joints.append(j)
        for name in ("goal_position", "torque_enable"):  # one SYNC_WRITE serves them all
            if len({(j.table.reg(name).addr, j.table.reg(name).size) for j in joints}) != 1:
                self._abort()
                raise DeviceError(
                    f"the servos' {name} registers differ between models; one sync write "
                    "cannot serve them (use one protocol and one servo family per bus)"
                )
        self._joints = joints
        self._fails = np.zeros(len(joints), dtype=int)
        self._good_at = np.full(len(joints), time.monotonic())
        self._last_good = {}
        present = self._present_q(tries=5)
        for j in joints:
            reg = j.table.reg(j.table.torque_limit_register)
            value = int(round(self.safety.torque_limit * j.table.torque_limit_max))
            bus.write(j.spec.servo_id, reg, value)
            # robot.toml's position-loop gains: RAM registers, so written at every start
            for name, value in gain_registers(j.table, j.spec).items():
                bus.write(j.spec.servo_id, j.table.reg(name), value)
        if self.imu is not None:  # before torque on: a dead IMU must leave the robot limp
            try:
                self.imu.open()
                self.imu.wait_first()
            except DeviceError:
                self.imu.close()
                self._abort()
                raise
        self._imu_offset = math.inf
        if self.imu is not None:
            self.imu.drain()  # what came before t = 0 is not this run's
        self._cmd_q = present.copy()
        self._send_goals(present)  # hold where the robot is (clamped into the limits)
        bus.sync_write(joints[0].table.reg("torque_enable"), {j.spec.servo_id: 1 for j in joints})
        self._t0 = time.monotonic()
        self._next_tick = time.perf_counter() + self.dt
        if self.home_on_reset:
            self.move_to(robot.home_q, self.home_speed)
        self._lag = 0.0  # the walk's clock starts here: slots lost homing are not its own
        return self.read()

    def _read_reg(self, dxl_id: int, table: ControlTable, name: str) -> int:
        assert self.bus is not None
        for _ in range(3):
            value, _err = self.bus.read(dxl_id, table.reg(name))
            if value is not None:
                return value
        self._abort()
        raise DeviceError(f"servo {dxl_id} does not answer reads of {name}; check the bus")

    def _present_q(self, tries: int = 3) -> np.ndarray:
        """Present positions of every joint; every servo must answer within ``tries``."""
        missing = list(range(len(self._joints)))
        q = np.zeros(len(self._joints))
        for _ in range(tries):
            replies = self._block([self._joints[i] for i in missing])
            still = []
            for i in missing:
                r = replies.get(self._joints[i].spec.servo_id)
                if r is None or not r.ok:
                    still.append(i)
                    continue
                q[i] = self._to_q(self._joints[i], self._pos_tick(self._joints[i], r.values))
                self._last_good[self._joints[i].spec.servo_id] = r.values
            missing = still
            if not missing:
                return q
        names = ", ".join(
            f"{self._joints[i].spec.servo_id} ({self._joints[i].spec.name})" for i in missing
        )
        raise DeviceError(f"no present position from servo(s) {names}; check the bus")

    def _pos_tick(self, j: _Joint, values: dict[str, int]) -> float:
        raw = values["present_position"]
        size = j.table.reg("present_position").size
        if raw & (1 << (8 * size - 1)):
            raw -= 1 << (8 * size)
        return float(raw)

    def _block(self, joints: list[_Joint]) -> dict[int, BlockReply]:
        assert self.bus is not None
        tables = {j.spec.servo_id: j.table for j in joints}
        first = min(STATUS_REGS, key=lambda n: joints[0].table.reg(n).addr)
        last = max(STATUS_REGS, key=lambda n: joints[0].table.reg(n).addr)
        return self.bus.read_block(tables, first, last, STATUS_REGS)

    def _abort(self) -> None:
        if self.bus is not None:
            self.bus.close()

    # ------------------------------------------------------------------ the tick
    def read(self) -> Observation:
        self._check_running()
        for attempt in range(3):  # the adapter may drop out again while coming back
            try:
                replies = self._block(self._joints)
                break
            except PortLost as exc:
                if attempt == 2:
                    self._trip(f"the bus port keeps failing ({exc})")
                self._reconnect(str(exc))
        now = time.monotonic()
        n = len(self._joints)
        q, dq = np.zeros(n), np.zeros(n)
        load, volt, temp, err = np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(n, dtype=int)
        for i, j in enumerate(self._joints):
            sid = j.spec.servo_id
            r = replies.get(sid)
            if r is not None and r.ok:
                self._fails[i] = 0
                self._good_at[i] = now
                vals = r.values
                self._last_good[sid] = vals
                err[i] = self._error_bits(j, r.error)
            else:
                self._fails[i] += 1
                self.stale_reads += 1
                silent = now - self._good_at[i]
                if (self._fails[i] >= self.safety.max_consecutive_failures
                        or silent > self.safety.max_silence_s):
                    self._trip(
                        f"servo {sid} ({j.spec.name}) gave no valid reply {self._fails[i]} "
                        f"reads in a row, {silent * 1e3:.0f} ms (timeout or corrupt)"
                    )
                vals = self._last_good[sid]
            t = j.table
            q[i] = self._to_q(j, self._pos_tick(j, vals))
            dq[i] = j.spec.sign * t.decode_speed(vals["present_speed"])
            load[i] = j.spec.sign * t.decode_load(vals["present_load"])
            volt[i] = vals["present_voltage"] * t.voltage_unit
            temp[i] = float(vals["present_temperature"])
        self._watch(volt, temp, err)
        imu = self._imu_sample()
        return Observation(
            t=time.monotonic() - self._t0,
            q=q,
            dq=dq,
            imu=imu,
            servo=ServoStatus(load=load, voltage=volt, temperature=temp, error_bits=err),
        )

    def _error_bits(self, j: _Joint, status_error: int) -> int:
        if self.protocol == 1.0:
            return status_error & 0x7F
        if status_error & 0x80:  # 2.0: the alert bit; the details are in a register
            assert self.bus is not None
            value, _ = self.bus.read(j.spec.servo_id, j.table.reg("hardware_error_status"))
            return int(value) if value is not None else 0x80
        return 0

    def _watch(self, volt: np.ndarray, temp: np.ndarray, err: np.ndarray) -> None:
        s = self.safety
        for i, j in enumerate(self._joints):
            who = f"servo {j.spec.servo_id} ({j.spec.name})"
            if err[i] & s.error_mask:
                self._trip(
                    f"{who} reports error bits 0x{int(err[i]):02x} ({_describe(int(err[i]))})"
                )
            if temp[i] > s.max_temperature_c:
                self._trip(f"{who} at {temp[i]:.0f} degC, above {s.max_temperature_c:.0f} degC")
            if not s.min_voltage <= volt[i] <= s.max_voltage:
                self._trip(
                    f"{who} supply {volt[i]:.1f} V, "
                    f"outside {s.min_voltage:.1f}-{s.max_voltage:.1f} V"
                )

    def _imu_sample(self):  # noqa: ANN202 - ImuSample
        """The newest IMU sample; every sample since the last read goes to the burst.

        Sample times are the IMU's own clock (the Arduino's micros, the Phidget's
        timestamp) moved onto this backend's clock by the smallest arrival delay seen
        so far (a clock offset, not a latency: jitter in delivery does not move it)."""
        now = time.monotonic()
        if self.imu is None:
            self._burst = ()
            return nan_sample(now - self._t0)
        got = self.imu.latest()
        limit = self.safety.imu_silence_s
        if got is None or now - got[1] > limit:
            # after this process was not scheduled for a while the reader thread may not
            # have read what waits in the port yet: silent means nothing came, so let it
            grace = time.monotonic() + 0.005
            while time.monotonic() < grace:
                time.sleep(0.0005)
                got = self.imu.latest()
                if got is not None and time.monotonic() - got[1] <= limit:
                    break
            now = time.monotonic()
        if got is None or now - got[1] > limit:
            age = "never" if got is None else f"{(now - got[1]) * 1e3:.0f} ms"
            self._trip(
                f"IMU {self.imu.name} silent ({age}; "
                f"limit {self.safety.imu_silence_s * 1e3:.0f} ms)"
            )
        fresh = self.imu.drain()
        for s, arrived in fresh:
            self._imu_offset = min(self._imu_offset, arrived - self._t0 - s.t)
        off = self._imu_offset
        self._burst = tuple(replace(s, t=s.t + off) for s, _ in fresh)
        return self._burst[-1] if self._burst else replace(got[0], t=got[0].t + off)

    def imu_burst(self) -> tuple:
        """The IMU samples that arrived since the read before the last one, oldest
        first, on the backend's clock (the detector reads every one)."""
        return self._burst

    def write(self, targets: JointTargets) -> None:
        self._check_running()
        assert self._cmd_q is not None and self.robot is not None
        q = np.asarray(targets.q, dtype=float)
        if q.shape != self._cmd_q.shape:
            raise DeviceError(f"{q.shape[0]} targets for {self._cmd_q.shape[0]} joints")
        q = np.where(np.isfinite(q), q, self._cmd_q)  # NaN never reaches a servo
        q = np.clip(q, self.robot.lower, self.robot.upper)
        if self._ramping:
            step = self.safety.resume_speed * self.dt
            target = q
            q = self._cmd_q + np.clip(target - self._cmd_q, -step, step)
            if np.allclose(q, target, atol=1e-9):
                self._ramping = False
        try:
            self._send_goals(q)
        except PortLost as exc:
            self._reconnect(str(exc))
            return
        self._cmd_q = q

    def _send_goals(self, q: np.ndarray) -> None:
        assert self.bus is not None
        self.bus.sync_write(self._joints[0].table.reg("goal_position"), self.goal_ticks(q))

    def step(self) -> None:
        """Sleep to the next tick.  A tick whose work ran past its deadline is an overrun;
        one more than a whole period late gives up its slot instead of bursting, and the
        time given up is kept for :meth:`take_lag` (the gait must not fall behind)."""
        now = time.perf_counter()
        late = now - self._next_tick
        if late > 0.0:
            self.stats.overruns += 1
            self.stats.lateness.append(late)
            if late > self.dt:
                self._next_tick = now + self.dt
                self._lag += late
            else:
                self._next_tick += self.dt
            return
        time.sleep(max(0.0, -late - 0.0005))
        while time.perf_counter() < self._next_tick:
            pass
        self.stats.lateness.append(time.perf_counter() - self._next_tick)
        self._next_tick += self.dt

    def take_lag(self) -> float:
        """Seconds of schedule given up since the last call (ticks that ran more than a
        period late re-anchor the schedule instead of bursting).  The control loop adds
        them to the gait's next step, so the walk keeps to the robot's clock: measured
        on serve-sim, every given-up slot put the gait 10-60 ms behind the IMU's clock
        for good, and the walk template (indexed by IMU time) drifted off the walk."""
        lag, self._lag = self._lag, 0.0
        return lag

    def move_to(
        self, q_goal: np.ndarray, speed: float, settle_tol: float = 0.01, settle_s: float = 1.0
    ) -> Observation:
        """Ramp the goal to ``q_goal`` at ``speed`` rad/s (homing), then wait up to
        ``settle_s`` for the servos to arrive within ``settle_tol`` rad; the last reading."""
        assert self._cmd_q is not None and self.robot is not None
        goal = np.clip(np.asarray(q_goal, dtype=float), self.robot.lower, self.robot.upper)
        while True:
            step = speed * self.dt
            q = self._cmd_q + np.clip(goal - self._cmd_q, -step, step)
            obs = self.read()
            self._send_goals(q)
            self._cmd_q = q
            self.step()
            if np.allclose(q, goal):
                break
        deadline = time.monotonic() + settle_s
        while True:
            obs = self.read()
            if np.max(np.abs(obs.q - goal)) <= settle_tol or time.monotonic() > deadline:
                return obs
            self.step()

    # ------------------------------------------------------------------ safety
    def _check_running(self) -> None:
        if self.stopped is not None:
            raise SafetyStop(self.stopped)
        if self.bus is None or not self._joints:
            raise DeviceError("the serial backend is not reset; call reset(robot) first")

    def _trip(self, why: str) -> None:
        """Torque off, remember why, raise the one message."""
        left = self._torque_off()
        if left is None:
            state = "torque could NOT be switched off (no bus): switch the robot's power off"
        elif left:
            names = ", ".join(str(i) for i in left)
            state = f"torque switched off, not confirmed by servo(s) {names}"
        else:
            state = "torque switched off"
        msg = f"safety stop: {why}; {state}"
        self.stopped = msg
        self.events.append(msg)
        raise SafetyStop(msg)

    def torque_off(self) -> bool:
        """Broadcast torque off, then confirm per servo; True when every servo confirmed."""
        return self._torque_off() == []

    def _torque_off(self) -> list[int] | None:
        """Torque off; the ids that did not confirm it, or None when there is no bus."""
        if self.bus is None or not self._joints:
            return None
        reg = self._joints[0].table.reg("torque_enable")
        try:
            for _ in range(2):
                self.bus.write_broadcast(reg, 0)
            pending = [j.spec.servo_id for j in self._joints]
            for _ in range(3):
                left = []
                for sid in pending:
                    value, _ = self.bus.read(sid, reg)
                    if value != 0:
                        if value is not None:
                            self.bus.write(sid, reg, 0)
                        left.append(sid)
                pending = left
                if not pending:
                    break
            return pending
        except PortLost:
            return None

    def _reconnect(self, why: str) -> None:
        """The port failed: find it again, re-ping, hold present positions, ramp from there."""
        self.events.append(f"port lost ({why}); reconnecting")
        if self.bus is not None:
            self.bus.close()
        deadline = time.monotonic() + self.safety.reconnect_timeout_s
        try:
            bus = self._open_bus(deadline=deadline)
        except DeviceError:
            msg = (
                f"safety stop: the bus port {self.port_spec} was lost ({why}) and did not come "
                f"back within {self.safety.reconnect_timeout_s:g} s; the servos hold their last "
                "goal with torque on: switch the robot's power off"
            )
            self.stopped = msg
            self.bus = None
            raise SafetyStop(msg) from None
        self.bus = bus
        for j in self._joints:
            if bus.ping(j.spec.servo_id) is None and bus.ping(j.spec.servo_id) is None:
                self._trip(f"servo {j.spec.servo_id} ({j.spec.name}) missing after reconnect")
        present = self._present_q(tries=5)
        self._send_goals(present)  # hold where the robot is
        self._cmd_q = present
        self._ramping = True
        self._fails[:] = 0
        self._good_at[:] = time.monotonic()
        self.reconnects += 1
        self.events.append(f"reconnected at {bus.port_name}; resuming from present positions")

    def close(self) -> None:
        """Torque off, always, then release the port and the IMU."""
        try:
            if self._joints:
                ok = self.torque_off()
                if not ok:  # the port may have just gone: one quick look for it
                    with contextlib.suppress(DeviceError):
                        if self.bus is not None:
                            self.bus.close()
                        self.bus = self._open_bus(deadline=time.monotonic() + 0.5)
                        ok = self.torque_off()
                if not ok:
                    warnings.warn(
                        "serial backend closed without confirming torque off on every servo; "
                        "switch the robot's power off",
                        stacklevel=2,
                    )
        finally:
            if self.bus is not None:
                self.bus.close()
                self.bus = None
            if self.imu is not None:
                self.imu.close()


def _describe(bits: int) -> str:
    names = {
        0x01: "input voltage",
        0x04: "overheating",
        0x20: "overload",
        0x08: "range",
        0x10: "checksum",
        0x40: "instruction",
        0x02: "angle limit",
        0x80: "alert",
    }
    return ", ".join(v for k, v in names.items() if bits & k) or "unknown"
