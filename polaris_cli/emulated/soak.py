"""The acceptance runs on the emulated robot: a timed control loop and a fault soak.

Shared by ``benchmarks/serial_loop.py`` and the ``slow`` tests, so the figures a person
prints and the figures the tests assert are the same code.

Fault kinds (each injected ``n`` times, seeded): ``drop``, ``corrupt`` and ``late``
replies; ``error_bits`` (overload / overheat / voltage on one servo); ``servo_vanish``
(one servo silent for 1-8 ticks: short gaps are ridden out, long ones stop the robot);
``port_vanish`` (the adapter disappears for 5-60 ms and comes back at a new path);
``imu_silence`` (the IMU stops for 5-40 ms).  Each injection ends in one of:

* ``survived``: the loop kept running;
* ``torque_off``: a watchdog raised SafetyStop and every emulated servo reads torque off;
* ``failed``: anything else (another exception, or a stop that left torque on).

Targets deliberately sweep past the joint limits, so the emulator's count of goal
positions outside robot.toml's limits (``out_of_limit_goals``) means something.
"""

from __future__ import annotations

import contextlib
import sys
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from polaris_cli.backends.serial.backend import SafetyConfig, SerialBackend
from polaris_cli.backends.serial.imu import Mpu6050SerialReader
from polaris_cli.emulated.dynamixel import ERR_OVERHEAT, ERR_OVERLOAD, ERR_VOLTAGE, robot_bus
from polaris_cli.emulated.imu import EmulatedImu
from polaris_cli.errors import SafetyStop
from polaris_cli.types import JointTargets

KINDS = (
    "drop",
    "corrupt",
    "late",
    "error_bits",
    "servo_vanish",
    "port_vanish",
    "imu_silence",
)


@contextlib.contextmanager
def fair_threads(interval_s: float = 0.0005) -> Iterator[None]:
    """A shorter GIL switch interval for the run: the emulators, the IMU reader and the
    loop share one interpreter here (real devices do not), and the default 5 ms lets one
    thread keep the others waiting past the 20 ms IMU watchdog on a busy CPU.  A real
    control process with an IMU thread benefits from the same setting."""
    old = sys.getswitchinterval()
    sys.setswitchinterval(interval_s)
    try:
        yield
    finally:
        sys.setswitchinterval(old)


def sweep_targets(robot: Any, k: int, overshoot: float = 1.3) -> np.ndarray:
    """A slow sine through each joint's range that overshoots both limits by 30 %."""
    lo, hi = robot.lower, robot.upper
    mid, half = (lo + hi) / 2.0, (hi - lo) / 2.0
    phase = np.arange(len(lo)) * 0.4
    return mid + overshoot * half * np.sin(2 * np.pi * 0.5 * k * 0.01 + phase)


def control_loop(
    robot: Any,
    protocol: float = 1.0,
    seconds: float = 10.0,
    seed: int = 0,
    rates: dict[str, float] | None = None,
    vanish_at_s: float | None = None,
    vanish_id: int | None = None,
) -> dict[str, Any]:
    """Run the loop at the robot's rate against the emulated bus and IMU; timing figures.

    ``rates`` spoils that share of all status replies at random (e.g. ``{"drop": 0.02}``,
    see :meth:`EmulatedBus.set_fault_rates`); ``vanish_at_s`` silences one servo
    (``vanish_id``, default the robot's last) that far into the run for good.  A safety
    stop ends the run early: its message and time (and, after a vanish, how long the stop
    took) are in the figures."""
    with (
        fair_threads(),
        robot_bus(robot, protocol) as bus,
        EmulatedImu(rate_hz=1000.0, seed=seed) as emu,
    ):
        be = SerialBackend(
            bus.pattern, protocol=protocol, imu=Mpu6050SerialReader(emu.path), home_on_reset=False
        )
        be.reset(robot)
        if rates:
            bus.set_fault_rates(seed=seed, **rates)
        sid = vanish_id if vanish_id is not None else robot.joints[-1].servo_id
        read_ms: list[float] = []
        ticks = int(round(seconds * robot.control_hz))
        vanish_tick = None if vanish_at_s is None else int(round(vanish_at_s * robot.control_hz))
        stop: str | None = None
        t_vanish = t_stop = None
        t0 = time.perf_counter()
        try:
            for k in range(ticks):
                if k == vanish_tick:
                    bus.vanish_servo(sid)
                    t_vanish = time.perf_counter()
                a = time.perf_counter()
                be.read()
                be.write(JointTargets(sweep_targets(robot, k)))
                read_ms.append((time.perf_counter() - a) * 1e3)
                be.step()
        except SafetyStop as exc:
            stop, t_stop = str(exc), time.perf_counter()
        finally:
            be.close()
        wall = time.perf_counter() - t0
        out = dict(be.stats.summary())
        out.update(
            protocol=protocol,
            seconds=round(wall, 3),
            rate_hz=robot.control_hz,
            io_median_ms=float(np.median(read_ms)) if read_ms else 0.0,
            io_p99_ms=float(np.percentile(read_ms, 99)) if read_ms else 0.0,
            stale_reads=be.stale_reads,
            out_of_limit_goals=bus.goals_out_of_limits,
            goal_writes=sum(s.goal_writes for s in bus.servos),
            torque_on_after_close=sum(s.torque_on for s in bus.servos),
            fault_rates=dict(rates or {}),
            faults_applied=dict(bus.stats.applied),
            safety_stop=stop,
            stopped_at_s=None if t_stop is None else round(t_stop - t0, 3),
            stop_after_vanish_ms=(
                None if t_stop is None or t_vanish is None else round((t_stop - t_vanish) * 1e3, 1)
            ),
        )
        return out


@dataclass
class KindResult:
    injected: int = 0
    survived: int = 0
    torque_off: int = 0
    failed: int = 0
    messages: list[str] = field(default_factory=list)


def fault_soak(
    robot: Any,
    protocol: float = 1.0,
    injections: int = 100,
    kinds: tuple[str, ...] = KINDS,
    seed: int = 0,
    settle_ticks: int = 12,
) -> dict[str, Any]:
    """Inject each fault kind ``injections`` times; classify what each one led to."""
    rng = np.random.default_rng(seed)
    results: dict[str, KindResult] = {}
    total_oob = 0
    t0 = time.perf_counter()
    for kind in kinds:
        res = KindResult()
        with (
            fair_threads(),
            robot_bus(robot, protocol, late_delay_s=0.015) as bus,
            EmulatedImu(rate_hz=1000.0, seed=seed) as emu,
        ):
            safety = SafetyConfig(reconnect_timeout_s=1.0)

            def connect() -> SerialBackend:
                b = SerialBackend(bus.pattern, protocol=protocol, safety=safety,  # noqa: B023
                                  imu=Mpu6050SerialReader(emu.path),  # noqa: B023
                                  home_on_reset=False)
                b.reset(robot)
                return b

            be = connect()
            k = 0
            ids = [j.servo_id for j in robot.joints]
            while res.injected < injections:
                sid = int(rng.choice(ids))
                undo = _inject(kind, bus, emu, sid, rng)
                res.injected += 1
                outcome = "survived"
                try:
                    for _ in range(settle_ticks):
                        be.read()
                        be.write(JointTargets(sweep_targets(robot, k)))
                        be.step()
                        k += 1
                        if undo is not None and undo[0] <= 0:
                            undo[1]()
                            undo = None
                        elif undo is not None:
                            undo[0] -= 1
                except SafetyStop as exc:
                    outcome = "torque_off"
                    res.messages.append(str(exc))
                except Exception as exc:  # noqa: BLE001 - a soak counts every failure
                    outcome = "failed"
                    res.messages.append(f"{type(exc).__name__}: {exc}")
                if outcome != "survived":
                    # the session ends: the fault clears (a servo reconnected), close()
                    # torques off again, and only then is every servo checked
                    _heal(bus, emu)
                    be.close()
                    if outcome == "torque_off" and any(s.torque_on for s in bus.servos):
                        outcome = "failed"
                setattr(res, outcome, getattr(res, outcome) + 1)
                if outcome != "survived":
                    be = connect()
            be.close()
            total_oob += bus.goals_out_of_limits
            res.messages = sorted(set(res.messages))[:5]
        results[kind] = res
    return {
        "protocol": protocol,
        "injections_per_kind": injections,
        "seconds": round(time.perf_counter() - t0, 2),
        "kinds": {k: v.__dict__ for k, v in results.items()},
        "out_of_limit_goals": total_oob,
    }


def _inject(kind: str, bus: Any, emu: EmulatedImu, sid: int, rng: np.random.Generator):  # noqa: ANN202
    """Start one fault; returns [ticks until undo, undo()] or None."""
    if kind in ("drop", "corrupt", "late"):
        bus.inject(kind, 1, servo_id=sid)
        return None
    if kind == "error_bits":
        bits = int(rng.choice([ERR_OVERLOAD, ERR_OVERHEAT, ERR_VOLTAGE]))
        bus.set_error_bits(sid, bits)
        return [4, lambda: bus.set_error_bits(sid, 0)]
    if kind == "servo_vanish":
        ticks = int(rng.integers(1, 9))
        bus.vanish_servo(sid)
        return [ticks, lambda: bus.vanish_servo(sid, gone=False)]
    if kind == "port_vanish":
        bus.vanish_port()
        gap = float(rng.uniform(0.005, 0.06))
        timer = threading.Timer(gap, bus.reappear_port)  # back while the backend looks
        timer.daemon = True
        timer.start()
        return None
    if kind == "imu_silence":
        emu.silence(float(rng.uniform(0.005, 0.040)))
        return None
    raise ValueError(kind)


def _heal(bus: Any, emu: EmulatedImu) -> None:
    bus.clear_faults()
    for s in bus.servos:
        s.hw_error = 0
        s.present = True
    emu.silence(0.0)
    if bus._link is None:  # noqa: SLF001 - the emulator's own state
        bus.reappear_port()
