"""Servo set-up (thesis §3.2.2): find servos, assign IDs, raise the baud rate, limits, home.

Every change is planned first (:func:`plan_setup` returns :class:`Change` rows, which
``--dry-run`` prints) and applied second (:func:`apply_setup`).  EEPROM is written only
with torque confirmed off and only where the value differs, so a second run changes
nothing.  The baud rate is written last on each servo, because the servo stops
hearing the old rate the moment it takes the new one.

Offsets: robot.toml's ``offset_deg`` is applied in software by the backend under both
protocols (1.0 firmware has no homing offset in joint mode), so set-up writes the
servos' own offset registers to 0 where they are not: the offset is never applied
twice.  ``polaris servo home --capture`` measures offsets; see :func:`capture_offsets`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from polaris_cli.backends.serial.bus import DynamixelBus, Found, PortLost
from polaris_cli.backends.serial.control_table import ControlTable, Register, load_table
from polaris_cli.errors import DeviceError

if TYPE_CHECKING:
    from polaris_cli.robot import JointSpec, RobotSpec

#: baud rates tried when looking for servos: Polaris's rate, then the factory default
SEARCH_BAUDS = (2_000_000, 57_600, 1_000_000)


@dataclass(frozen=True)
class Change:
    """One register on one servo that set-up would change."""

    servo_id: int  # the id the servo has when this change is written
    joint: str
    register: str
    old: int
    new: int
    eeprom: bool


@dataclass
class SetupPlan:
    """What set-up found and what it would write."""

    port: str
    protocol: float
    baud: int
    found: list[Found]
    changes: list[Change] = field(default_factory=list)
    missing: list[str] = field(default_factory=list)  # joints with no servo found

    @property
    def nothing_to_do(self) -> bool:
        return not self.changes and not self.missing


def joint_ticks(table: ControlTable, j: JointSpec, q: float) -> float:
    """The servo tick of joint angle ``q`` (sign and offset applied)."""
    return table.centre_tick + (j.sign * q + j.offset) / table.rad_per_tick


def limit_ticks(table: ControlTable, j: JointSpec) -> tuple[int, int]:
    """robot.toml's joint range as the servo's angle-limit registers (inclusive)."""
    a, b = sorted((joint_ticks(table, j, j.lower), joint_ticks(table, j, j.upper)))
    return max(0, math.floor(a + 1e-9)), min(table.max_tick, math.ceil(b - 1e-9))


def gain_registers(table: ControlTable, j: JointSpec) -> dict[str, int]:
    """robot.toml's Position P / D Gain of joint ``j`` as the servo's registers.

    The gains are kept in protocol 2.0 units (KPP = P/128, KPD = D/16, the MX(2.0) and
    X e-manuals).  The 1.0 firmware's P Gain means Kp = P/8, so P/16 there gives the
    same Kp by the two tables' formulas (our reading; not checked on a servo).  Its D
    term has other units: a D gain under protocol 1.0 is refused rather than guessed.
    Both are RAM: the serial backend writes them at every start.
    """
    if table.has("position_p_gain"):
        return {"position_p_gain": int(round(j.p_gain)), "position_d_gain": int(round(j.d_gain))}
    if j.d_gain:
        raise DeviceError(f"{j.name}: robot.toml sets a D gain of {j.d_gain:g}, which protocol "
                          "1.0 firmware takes in other units; set d_gain = 0 or use protocol 2.0")
    return {"p_gain": min(254, max(1, int(round(j.p_gain / 16.0))))}


def desired_registers(table: ControlTable, j: JointSpec, baud: int) -> dict[str, int]:
    """The EEPROM values a set-up servo of joint ``j`` holds, baud rate last."""
    lo, hi = limit_ticks(table, j)
    want = {
        "return_delay_time": 0,  # 2 us units: the default 500 us per reply x 20 servos
        "min_position_limit": lo,
        "max_position_limit": hi,
    }
    if table.has("homing_offset"):
        want["homing_offset"] = 0
    if table.has("multi_turn_offset"):
        want["multi_turn_offset"] = 0
    want["baud_rate"] = table.baud_value(baud)
    return want


def find_servos(
    port: str,
    protocol: float,
    bauds: Sequence[int],
    ids: Sequence[int],
    *,
    latency_ms: float | None = None,
) -> list[Found]:
    """Ping ``ids`` at each baud in turn; the first baud an id answers at is its baud."""
    found: dict[int, Found] = {}
    for baud in bauds:
        left = [i for i in ids if i not in found]
        if not left:
            break
        try:
            with DynamixelBus(port, baud, protocol, latency_ms=latency_ms) as bus:
                for f in bus.scan(left):
                    found[f.id] = f
        except PortLost as exc:
            raise DeviceError(f"cannot open {port}: {exc}; check --port") from None
    return [found[i] for i in sorted(found)]


def plan_setup(
    robot: RobotSpec,
    port: str,
    protocol: float,
    baud: int = 2_000_000,
    *,
    search_bauds: Sequence[int] = SEARCH_BAUDS,
    joint: str | None = None,
    scan_ids: Sequence[int] | None = None,
    latency_ms: float | None = None,
) -> SetupPlan:
    """Read every servo and list the changes; writes nothing."""
    bauds = [baud] + [b for b in search_bauds if b != baud]
    by_name = {j.name: j for j in robot.joints}
    if joint is not None and joint not in by_name:
        from polaris_cli.errors import UnknownNameError

        raise UnknownNameError("joint", joint, by_name)
    if scan_ids is not None:
        ids = list(scan_ids)
    else:
        ids = list(range(0, 253)) if joint is not None else [j.servo_id for j in robot.joints]
    found = find_servos(port, protocol, bauds, ids, latency_ms=latency_ms)
    plan = SetupPlan(port, float(protocol), baud, found)
    if joint is not None:
        if len(found) != 1:
            raise DeviceError(
                f"found {len(found)} servos on {port}; to give {joint} its id, connect only "
                f"that servo (found ids: {[f.id for f in found] or 'none'})"
            )
        pairs = [(by_name[joint], found[0])]
    else:
        seen = {f.id: f for f in found}
        pairs = []
        for j in robot.joints:
            if j.servo_id in seen:
                pairs.append((j, seen[j.servo_id]))
            else:
                plan.missing.append(j.name)
    for j, f in pairs:
        table = load_table(j.servo_model, protocol)
        if f.model_number != table.model_number:
            raise DeviceError(
                f"servo {f.id} is a {f.model or f'model {f.model_number}'}, robot.toml puts "
                f"a {j.servo_model} at {j.name}; swap the servo or fix robot.toml"
            )
        with DynamixelBus(port, f.baud, protocol, latency_ms=latency_ms) as bus:
            sid = f.id
            if sid != j.servo_id:
                plan.changes.append(Change(sid, j.name, "id", sid, j.servo_id, True))
            for name, value in desired_registers(table, j, baud).items():
                current = _read_retry(bus, sid, table.reg(name))
                if current is None:
                    raise DeviceError(f"servo {sid} ({j.name}) does not answer reads of {name}")
                if current != value:
                    target_id = j.servo_id
                    plan.changes.append(
                        Change(target_id, j.name, name, current, value, table.reg(name).eeprom)
                    )
    return plan


def _read_retry(bus: DynamixelBus, sid: int, reg: Register, tries: int = 3) -> int | None:
    for _ in range(tries):
        value, _ = bus.read(sid, reg)
        if value is not None:
            return value
    return None


def _torque_off(bus: DynamixelBus, table: ControlTable, sid: int) -> None:
    reg = table.reg("torque_enable")
    for _ in range(5):
        value, _ = bus.read(sid, reg)
        if value == 0:
            return
        bus.write(sid, reg, 0)
    raise DeviceError(f"servo {sid}: cannot confirm torque off; EEPROM left unchanged")


def apply_setup(
    robot: RobotSpec, plan: SetupPlan, *, latency_ms: float | None = None
) -> list[Change]:
    """Write the plan: per servo, torque off (confirmed), EEPROM, baud last; verify."""
    by_name = {j.name: j for j in robot.joints}
    found_by_joint: dict[str, Found] = {}
    for c in plan.changes:
        if c.register == "id":
            found_by_joint[c.joint] = next(f for f in plan.found if f.id == c.old)
    for f in plan.found:
        for j in robot.joints:
            if j.servo_id == f.id and j.name not in found_by_joint:
                found_by_joint[j.name] = f
    done: list[Change] = []
    for name in dict.fromkeys(c.joint for c in plan.changes):
        j = by_name[name]
        f = found_by_joint[name]
        table = load_table(j.servo_model, plan.protocol)
        changes = [c for c in plan.changes if c.joint == name]
        with DynamixelBus(plan.port, f.baud, plan.protocol, latency_ms=latency_ms) as bus:
            sid = f.id
            _torque_off(bus, table, sid)
            ordered = sorted(changes, key=lambda c: (c.register == "baud_rate", c.register != "id"))
            for c in ordered:
                ok, err = bus.write(sid, table.reg(c.register), c.new, torque_off_checked=True)
                if not ok and c.register not in ("baud_rate", "id"):
                    # the acknowledgement was lost, not necessarily the write: look before
                    # writing the EEPROM again
                    back = _read_retry(bus, sid, table.reg(c.register))
                    if back == c.new:
                        ok, err = True, 0
                    else:
                        ok, err = bus.write(
                            sid, table.reg(c.register), c.new, torque_off_checked=True
                        )
                if c.register == "id":  # firmware may answer from either id: ask the new one
                    sid = c.new
                    ok = bus.ping(sid) is not None or bus.ping(sid) is not None
                    if not ok:
                        raise DeviceError(
                            f"servo {c.old} ({name}) silent after the id change to {sid}"
                        )
                    done.append(c)
                    continue
                if c.register == "baud_rate":
                    bus.set_host_baud(plan.baud)
                    if bus.ping(sid) is None and bus.ping(sid) is None:
                        raise DeviceError(
                            f"servo {sid} ({name}) silent after the baud change to {plan.baud}; "
                            "run `polaris servo scan` to find it"
                        )
                elif not ok or err & 0x7F:
                    raise DeviceError(
                        f"servo {sid} ({name}) refused {c.register} = {c.new} (error 0x{err:02x})"
                    )
                else:
                    back = _read_retry(bus, sid, table.reg(c.register))
                    if back != c.new:
                        raise DeviceError(
                            f"servo {sid} ({name}): {c.register} reads {back} after writing {c.new}"
                        )
                done.append(c)
    return done


def capture_offsets(robot: RobotSpec, q_servo: dict[str, float]) -> dict[str, float]:
    """Offsets (rad) that make the present pose read as robot.toml's home pose.

    ``q_servo`` holds each joint's servo angle in rad from the servo's centre, read with
    torque off while the robot is held in its home pose: offset = servo - sign * home.
    """
    out = {}
    for i, j in enumerate(robot.joints):
        out[j.name] = q_servo[j.name] - j.sign * float(robot.home_q[i])
    return out


def read_present(
    robot: RobotSpec,
    port: str,
    baud: int,
    protocol: float,
    *,
    torque_off: bool = False,
    latency_ms: float | None = None,
) -> dict[str, dict[str, float]]:
    """Each joint's present position: ``q`` (joint angle, rad) and ``servo`` (rad from
    the servo's centre).  ``torque_off`` first switches torque off (RAM), confirmed."""
    out: dict[str, dict[str, float]] = {}
    with DynamixelBus(port, baud, protocol, latency_ms=latency_ms) as bus:
        for j in robot.joints:
            table = load_table(j.servo_model, protocol)
            if torque_off:
                _torque_off(bus, table, j.servo_id)
            reg = table.reg("present_position")
            tick = None
            for _ in range(3):
                tick, _ = bus.read(j.servo_id, reg)
                if tick is not None:
                    break
            if tick is None:
                raise DeviceError(
                    f"servo {j.servo_id} ({j.name}) does not answer on {port} at {baud} bit/s, "
                    f"protocol {protocol:g}; run `polaris servo scan`"
                )
            if tick & (1 << (8 * reg.size - 1)):
                tick -= 1 << (8 * reg.size)
            servo = (tick - table.centre_tick) * table.rad_per_tick
            out[j.name] = {"tick": float(tick), "servo": servo, "q": j.sign * (servo - j.offset)}
    return out
