"""The simulated robot behind real packets: pybullet physics driven by an emulated bus.

``polaris serve-sim`` runs this.  A :class:`SimulatedRobot` owns a pybullet backend, an
:class:`~polaris_cli.emulated.dynamixel.EmulatedBus` with one servo per joint and an
:class:`~polaris_cli.emulated.imu.EmulatedImu`, and runs the physics in real time, one
control period per tick:

* each servo's Goal Position register becomes the joint's goal in the pybullet servo
  model (the torque-speed envelope of the simulator, not the emulator's slew); a servo
  with torque off is limp (its goal follows the joint, so only the motor's back-EMF
  damping is left);
* the joints' simulated positions, speeds and torques become each servo's Present
  Position, Present Speed and Present Load, so the host reads the simulated robot
  through the real wire protocol;
* the simulated IMU (the MPU-6050 noise model of the pybullet backend) is streamed on
  the IMU's pty in the Arduino's line protocol, every sample in order;
* pushes (the force model or the 2 kg pendulum body) are applied on request, and sim
  truth says when the robot fell.

Until a host first switches torque on, the robot stands as it was placed (held, the
way a person holds a real robot until its servos are on); ``reset`` puts it back there,
and with ``catch`` that happens whenever the host switches every servo off (a person
catches the robot and stands it up again).  ``hold`` holds the torso still at a roll
and pitch, as the stationary IMU calibration asks a person to.
"""

from __future__ import annotations

import contextlib
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from polaris_cli.backends.pybullet import PybulletBackend
from polaris_cli.backends.serial.control_table import ControlTable, load_table
from polaris_cli.control import tilt_of, truth_fallen
from polaris_cli.emulated.dynamixel import EmulatedBus, EmulatedServo, robot_bus
from polaris_cli.emulated.imu import EmulatedImu
from polaris_cli.errors import ParameterError
from polaris_cli.push import make_push, parse_direction
from polaris_cli.robot import RobotSpec
from polaris_cli.types import G0, JointTargets, Surface

#: s between a push request and the force pulse (the pendulum is released earlier, so
#: that it swings down and hits at this lead)
FORCE_LEAD_S = 0.02
PENDULUM_LEAD_S = 1.0
#: IMU samples per second on the pty (the Arduino sketch's rate)
IMU_RATE_HZ = 500.0


@dataclass(frozen=True)
class _Joint:
    index: int
    servo: EmulatedServo
    table: ControlTable
    sign: float
    offset: float

    def tick(self, q: float) -> float:
        return self.table.centre_tick + (self.sign * q + self.offset) / self.table.rad_per_tick

    def q(self, tick: float) -> float:
        return self.sign * ((tick - self.table.centre_tick) * self.table.rad_per_tick
                            - self.offset)


class SimulatedRobot:
    """pybullet physics behind an emulated Dynamixel bus and MPU-6050, in real time."""

    def __init__(self, robot: RobotSpec, surface: Surface, *, protocol: float = 1.0,
                 baud: int = 2_000_000, seed: int = 0,
                 emit: Callable[[dict[str, Any]], None] | None = None,
                 catch: bool = False) -> None:
        self.robot, self.surface, self.seed = robot, surface, seed
        self.emit = emit or (lambda _e: None)
        self.catch = catch
        self.backend = PybulletBackend(imu_model="mpu6050", imu_rate=IMU_RATE_HZ)
        self.bus: EmulatedBus = robot_bus(robot, protocol, baud=baud)
        self.imu = EmulatedImu(rate_hz=IMU_RATE_HZ, seed=seed, noise_counts=0.0)
        self._joints = [
            _Joint(i, s, load_table(j.servo_model, protocol), float(j.sign), float(j.offset))
            for i, (j, s) in enumerate(zip(robot.joints, self.bus.servos, strict=True))]
        self._lock = threading.Lock()
        self._requests: list[tuple[str, float, str]] = []
        self._reset_requested = False
        self._hold_requested: tuple[float, float] | None = None
        self.holding: tuple[float, float] | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.held = True
        self.fell_at: float | None = None
        self.max_tilt = 0.0
        self.ticks = 0
        self.late_ticks = 0

    # ------------------------------------------------------------------ life cycle
    def start(self) -> SimulatedRobot:
        self._reset(announce=False)
        self.bus.start()
        self.imu.start()
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="serve-sim", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        self.imu.stop()
        self.bus.stop()
        self.backend.close()

    def __enter__(self) -> SimulatedRobot:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def ports(self) -> dict[str, str]:
        """The client's flags: ``--port`` (the bus) and ``--imu-port``."""
        return {"port": self.bus.path, "imu_port": self.imu.path}

    # ------------------------------------------------------------------ requests
    def push(self, direction: str, distance_cm: float, model: str = "force") -> None:
        """Push the robot as soon as the physics gets to it (exit 2 on bad values)."""
        parse_direction(direction)
        if not (math.isfinite(distance_cm) and 0 < distance_cm < 140):
            raise ParameterError(f"push distance {distance_cm} cm: use a release distance "
                                 "in (0, 140) cm")
        if model not in ("force", "pendulum"):
            raise ParameterError(f"push model {model}: use force or pendulum")
        with self._lock:
            self._requests.append((direction, distance_cm / 100.0, model))

    def reset(self) -> None:
        """Stand the robot up again, held until a host switches torque on."""
        with self._lock:
            self._reset_requested = True

    def hold(self, roll_deg: float, pitch_deg: float) -> None:
        """Hold the torso still in the air at this roll and pitch (``reset`` ends it)."""
        if not (math.isfinite(roll_deg) and math.isfinite(pitch_deg)):
            raise ParameterError(f"hold {roll_deg} {pitch_deg}: give roll and pitch in deg")
        with self._lock:
            self._hold_requested = (roll_deg, pitch_deg)

    # ------------------------------------------------------------------ physics
    def _reset(self, announce: bool = True) -> None:
        be = self.backend
        if self.holding is not None:  # the torso static for a hold: give it its mass back
            be.p.changeDynamics(be.body, -1, mass=self._base_mass, physicsClientId=be.cid)
            self.holding = None
        before = {"t": getattr(be, "t", 0.0), "max_tilt_deg": math.degrees(self.max_tilt),
                  "fell": self.fell_at is not None}  # the episode that ends here
        be.reset(self.robot, self.surface, self.seed)
        self._stand = be.goal.copy()
        self.held, self.fell_at, self.max_tilt = True, None, 0.0
        self._limp = True
        self._publish()
        if announce:
            self.emit({"event": "standing", "episode": before})

    def _publish(self) -> None:
        """Joint state to the servos' present registers, IMU samples to the IMU pty."""
        be = self.backend
        load = np.clip(be.torque / be.stall, -1.0, 1.0)
        for j in self._joints:
            i = j.index
            pos = j.tick(float(be.q[i]))
            speed = j.sign * float(be.dq[i]) / j.table.rad_per_tick
            j.servo.drive(pos, speed, j.sign * float(load[i]))
        samples = be.imu_samples()
        if samples:
            acc = np.array([s.acc for s in samples]) / G0
            gyro = np.degrees(np.array([s.gyro for s in samples]))
            self.imu.feed(acc, gyro)

    def _goals(self) -> np.ndarray:
        be = self.backend
        if self.held:
            if not any(j.servo.torque_on for j in self._joints):
                return self._stand
            self.held = False
        q = be.q.copy()
        on = 0
        for j in self._joints:
            if j.servo.torque_on:
                q[j.index] = j.q(j.servo.goal())
                on += 1
        if (on == 0) != self._limp:
            self._limp = on == 0
            self.emit({"event": "torque_off" if self._limp else "torque_on", "t": be.t})
        return q

    def _apply_requests(self) -> None:
        be = self.backend
        with self._lock:
            requests, self._requests = self._requests, []
            reset, self._reset_requested = self._reset_requested, False
            held, self._hold_requested = self._hold_requested, None
        if reset:
            self._reset()
        if held is not None:
            self._hold(*held)
        for direction, dist, model in requests:
            lead = PENDULUM_LEAD_S if model == "pendulum" else FORCE_LEAD_S
            push = make_push(direction, dist, be.t + lead)
            if model == "pendulum":
                be.apply_pendulum(push, dist)
            else:
                be.apply_push(push)
            self.emit({"event": "push", "t": push.t_start, "dir": direction,
                       "dist_cm": 100 * dist, "model": model,
                       "impulse_ns": push.impulse, "angle_deg": push.angle_deg})

    def _hold(self, roll_deg: float, pitch_deg: float) -> None:
        """The torso made static (mass 0) at the pose, 1.5 m up: the IMU reads only the
        rotated gravity, its bias and noise (as the pybullet backend's hold_still)."""
        be = self.backend
        p, cid, body = be.p, be.cid, be.body
        if self.holding is None:
            self._base_mass = p.getDynamicsInfo(body, -1, physicsClientId=cid)[0]
            p.changeDynamics(body, -1, mass=0.0, physicsClientId=cid)
        quat = p.getQuaternionFromEuler([math.radians(roll_deg), math.radians(pitch_deg), 0.0])
        p.resetBasePositionAndOrientation(body, [0.0, 0.0, 1.5], quat, physicsClientId=cid)
        p.resetBaseVelocity(body, [0, 0, 0], [0, 0, 0], physicsClientId=cid)
        self.holding = (roll_deg, pitch_deg)
        self.held, self.fell_at = True, None
        self.emit({"event": "holding", "t": be.t, "roll_deg": roll_deg,
                   "pitch_deg": pitch_deg})

    def tick(self) -> None:
        """One control period of physics (also usable without the real-time thread)."""
        self._apply_requests()
        be = self.backend
        be.write(JointTargets(self.robot.clamp(self._goals())))
        be.step()
        self._publish()
        self.ticks += 1
        truth = be.truth()
        self.max_tilt = max(self.max_tilt, tilt_of(truth.base_quat))
        if (self.holding is None and self.fell_at is None
                and truth_fallen(truth, self.robot.fall_tilt)):
            self.fell_at = be.t
            self.emit({"event": "fell", "t": be.t,
                       "tilt_deg": math.degrees(tilt_of(truth.base_quat))})
        if self.catch and self._limp and not self.held:
            self._reset()  # every servo off: caught and stood up again

    def _run(self) -> None:
        dt = self.backend.dt
        nxt = time.perf_counter()
        while not self._stop.is_set():
            self.tick()
            nxt += dt
            ahead = nxt - time.perf_counter()
            if ahead > 0:
                time.sleep(ahead)
            elif ahead < -dt:  # fell behind by more than a tick: count it, do not burst
                self.late_ticks += 1
                nxt = time.perf_counter()


def serve(robot: RobotSpec, surface: Surface, *, protocol: float, baud: int, seed: int,
          pushes: list[tuple[float, str, float, str]], seconds: float | None,
          catch: bool, emit: Callable[[dict[str, Any]], None],
          commands: Any = None) -> dict[str, Any]:
    """Run until ``seconds`` (None: until the ``commands`` stream ends or says quit).

    ``pushes``: (wall seconds after start, side, release distance cm, model), applied
    in time order; ``commands``: lines ``push SIDE CM [force|pendulum]``, ``hold ROLL
    PITCH`` (deg), ``reset``, ``quit`` (e.g. stdin)."""
    sim = SimulatedRobot(robot, surface, protocol=protocol, baud=baud, seed=seed, emit=emit,
                         catch=catch)
    done = threading.Event()

    def read_commands() -> None:
        for line in commands:
            words = line.split()
            if not words:
                continue
            try:
                if words[0] == "push" and len(words) in (3, 4):
                    sim.push(words[1], float(words[2]), words[3] if len(words) == 4 else "force")
                elif words[0] == "hold" and len(words) == 3:
                    sim.hold(float(words[1]), float(words[2]))
                elif words[0] == "reset" and len(words) == 1:
                    sim.reset()
                elif words[0] == "quit":
                    break
                else:
                    emit({"event": "error", "line": line.strip(),
                          "fix": "write: push SIDE CM [force|pendulum] | hold ROLL PITCH "
                                 "| reset | quit"})
            except (ParameterError, ValueError) as exc:
                emit({"event": "error", "line": line.strip(), "fix": str(exc)})
        if seconds is None:
            done.set()

    with sim:
        emit({"event": "ready", **sim.ports(), "protocol": protocol, "baud": baud,
              "robot": robot.name, "surface": surface.name, "control_hz": robot.control_hz,
              "imu": "mpu6050"})
        if commands is not None:
            threading.Thread(target=read_commands, name="serve-sim-commands",
                             daemon=True).start()
        t0 = time.monotonic()
        todo = sorted(pushes)
        with contextlib.suppress(KeyboardInterrupt):
            while not done.is_set():
                now = time.monotonic() - t0
                while todo and todo[0][0] <= now:
                    _, side, dist, model = todo.pop(0)
                    sim.push(side, dist, model)
                if seconds is not None and now >= seconds:
                    break
                done.wait(0.01)
        return {"event": "stopped", "t": sim.backend.t, "ticks": sim.ticks,
                "late_ticks": sim.late_ticks, "fell_at": sim.fell_at,
                "max_tilt_deg": math.degrees(sim.max_tilt)}
