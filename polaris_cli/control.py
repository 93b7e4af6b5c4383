"""The control loop: backend.read → [detector → strategy] → gait → IK → clamp → write → step.

One loop serves simulation and hardware (DESIGN.md, "Data flow of one control tick")::

    obs = backend.read()
    for hook in hooks:                              # the seam: detector + strategy
        plan = hook(obs.without_truth(), imu_burst)
        if plan: gait.set_plan(plan)
    q = gait.tick(dt)                               # walking engine + leg IK
    backend.write(JointTargets(robot.clamp(q)))
    backend.step()

The seam is :class:`TickHook`: later issues plug the push detector and the recovery
strategy in there.  A hook sees the observation *without* sim truth (strategies never
read it) and every IMU sample since the last tick (``imu_burst``: several per tick
where the backend samples faster than the control rate, else just ``obs.imu``), and
may return a :class:`StepPlan` for the gait, which takes it at the next step
boundary.  Judges that need truth (``WalkJudge`` here, trial.py later) get the full
observation through ``judges``.

:class:`ControlLoop` also times itself: ``timing.control`` is the wall time spent in our
code (hooks, gait, IK, clamp), ``timing.backend`` the time in the backend's read,
write and step (physics), so ``benchmarks/sim_speed.py`` can report the share; judges
and ``on_tick`` (video) are in neither.
"""

from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from polaris_cli.backends.base import ImuBursts, LosesTime, SoleTracking
from polaris_cli.types import ImuSample, JointTargets, Observation, SimTruth, StepPlan

if TYPE_CHECKING:
    from polaris_cli.backends.base import Backend
    from polaris_cli.gait import SingleStepEngine
    from polaris_cli.robot import RobotSpec


class TickHook(Protocol):
    """Called once per tick before the gait: detector + strategy live here."""

    def __call__(self, obs: Observation,
                 imu_burst: tuple[ImuSample, ...]) -> StepPlan | None: ...


class Judge(Protocol):
    """Reads every full observation (with truth) after the tick; never steers."""

    def update(self, obs: Observation, backend: Backend) -> None: ...


def tilt_of(quat: np.ndarray) -> float:
    """Angle (rad) between a body's z axis and the vertical, from a quaternion xyzw."""
    x, y = float(quat[0]), float(quat[1])
    c = 1.0 - 2.0 * (x * x + y * y)  # R[2, 2]
    return math.acos(max(-1.0, min(1.0, c)))


def truth_fallen(truth: SimTruth, fall_tilt: float) -> bool:
    """Sim-truth fall: a body other than the feet touches the ground, or the torso
    tilts beyond ``fall_tilt`` (rad).  For judges only."""
    return bool(truth.other_contact) or tilt_of(truth.base_quat) > fall_tilt


@dataclass
class Timing:
    """Wall-clock seconds spent in our control code and in the backend."""

    control: float = 0.0
    backend: float = 0.0
    ticks: int = 0
    last_control: float = 0.0  # s, the last tick's share (for per-tick statistics)

    @property
    def control_share(self) -> float:
        total = self.control + self.backend
        return self.control / total if total > 0 else 0.0


@dataclass
class WalkJudge:
    """Distance, fall, torso tilt RMS and foot slip of a walk, from sim truth.

    Foot slip: horizontal travel of a sole frame between two ticks in which that foot
    touches the ground, summed over both feet (m).  Backends without sole positions
    (``sole_positions()``) report no slip.
    """

    fall_tilt: float
    start: np.ndarray | None = None
    last: np.ndarray | None = None
    heading: float = 0.0
    fell: bool = False
    fell_at: float | None = None
    tilt_sq: float = 0.0
    n: int = 0
    slip: float = 0.0
    _soles: np.ndarray | None = None
    _contacts: tuple[bool, bool] = (False, False)
    max_tilt: float = 0.0
    _tracks: bool | None = None  # the backend knows its soles (checked once: a Protocol
    # isinstance every tick cost 14 µs)

    def update(self, obs: Observation, backend: Any) -> None:
        tr = obs.truth
        if tr is None:
            return
        pos = np.asarray(tr.base_pos, dtype=float)
        if self.start is None:
            self.start = pos.copy()
            x, y, z, w = (float(v) for v in tr.base_quat)
            self.heading = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
        self.last = pos.copy()
        tilt = tilt_of(tr.base_quat)
        self.max_tilt = max(self.max_tilt, tilt)
        self.tilt_sq += tilt * tilt
        self.n += 1
        if not self.fell and truth_fallen(tr, self.fall_tilt):
            self.fell, self.fell_at = True, obs.t
        if self._tracks is None:
            self._tracks = isinstance(backend, SoleTracking)
        if self._tracks:
            soles = backend.sole_positions()
            if self._soles is not None:
                for i in range(2):
                    if tr.foot_contacts[i] and self._contacts[i]:
                        d = soles[i, :2] - self._soles[i, :2]
                        self.slip += math.hypot(float(d[0]), float(d[1]))
            self._soles, self._contacts = soles, tr.foot_contacts

    def summary(self) -> dict[str, Any]:
        if self.start is None or self.last is None:
            return {"fell": self.fell}
        d = self.last - self.start
        c, s = math.cos(self.heading), math.sin(self.heading)
        return {
            "distance_m": float(math.hypot(d[0], d[1])),
            "forward_m": float(c * d[0] + s * d[1]),
            "left_m": float(-s * d[0] + c * d[1]),
            "fell": self.fell,
            "fell_at_s": self.fell_at,
            "torso_tilt_rms_deg": math.degrees(math.sqrt(self.tilt_sq / max(self.n, 1))),
            "torso_tilt_max_deg": math.degrees(self.max_tilt),
            "foot_slip_m": self.slip,
        }


@dataclass
class ControlLoop:
    """Runs the tick above until a time limit (or a fall, if ``stop_on_fall``)."""

    backend: Backend
    robot: RobotSpec
    gait: SingleStepEngine
    hooks: Sequence[TickHook] = ()
    judges: Sequence[Any] = ()
    on_tick: Callable[[Observation], None] | None = None  # video, logs (after step)
    timing: Timing = field(default_factory=Timing)
    obs: Observation | None = None
    #: estimation.StateEstimator: updated every tick from the observation without truth;
    #: hooks see its estimate as ``obs.estimate`` and the gait reads it (``gait.sense``)
    estimator: Any = None
    #: s: sensor latency; IMU samples reach the estimator and the hooks this late
    imu_latency: float = 0.0
    _imu_queue: deque[ImuSample] = field(default_factory=deque)
    _imu_last: ImuSample | None = None
    _bursts: bool = field(init=False, default=False)

    def __post_init__(self) -> None:
        self._bursts = isinstance(self.backend, ImuBursts)  # checked once, not per tick
        self._lags = isinstance(self.backend, LosesTime)

    def tick(self) -> Observation:
        """One control tick; returns the observation it started from."""
        clock = time.perf_counter
        be = self.backend
        t0 = clock()
        obs = be.read()
        t1 = clock()
        burst = (be.imu_burst() if self._bursts else (obs.imu,)) or (obs.imu,)
        if self.imu_latency > 0:
            burst, imu = self._delayed(obs, burst)
            obs = replace(obs, imu=imu)
        est = None
        blind = obs.without_truth()
        if self.estimator is not None:
            est = self.estimator.update(blind, burst, self.gait.stance_foot,
                                        self.gait.phase())
            self.gait.sense(est)
        if self.hooks:
            seen = blind if est is None else blind.with_estimate(est)
            for hook in self.hooks:
                plan = hook(seen, burst)
                if plan is not None:
                    self.gait.set_plan(plan)
        # a real-time backend that gave up slots: the gait catches up with its clock
        dt = be.dt + be.take_lag() if self._lags else be.dt  # type: ignore[attr-defined]
        q = self.robot.clamp(self.gait.tick(dt))
        t2 = clock()
        be.write(JointTargets(q))
        be.step()
        t3 = clock()
        self.timing.backend += (t1 - t0) + (t3 - t2)
        self.timing.control += t2 - t1
        self.timing.last_control = t2 - t1
        self.timing.ticks += 1
        for j in self.judges:
            j.update(obs, be)
        if self.on_tick is not None:
            self.on_tick(obs)
        self.obs = obs
        return obs

    def _delayed(self, obs: Observation, burst: tuple[ImuSample, ...]
                 ) -> tuple[tuple[ImuSample, ...], ImuSample]:
        """The samples that have reached the controller by ``obs.t`` with ``imu_latency``,
        and the newest of them (the first reading until one has)."""
        q = self._imu_queue
        q.extend(burst)
        ready = []
        while q and q[0].t <= obs.t - self.imu_latency + 1e-9:
            ready.append(q.popleft())
        if self._imu_last is None:
            self._imu_last = burst[0]
        if ready:
            self._imu_last = ready[-1]
        return tuple(ready) or (self._imu_last,), self._imu_last

    def run(self, seconds: float, stop_on_fall: bool = False,
            fallen: Callable[[], bool] | None = None) -> int:
        """Tick for ``seconds`` of backend time; returns the number of ticks run.

        ``stop_on_fall`` stops early once ``fallen()`` says so (e.g. a WalkJudge)."""
        n = max(0, round(seconds / self.backend.dt))
        for i in range(n):
            self.tick()
            if stop_on_fall and fallen is not None and fallen():
                return i + 1
        return n
