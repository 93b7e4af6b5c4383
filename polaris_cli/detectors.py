"""Push detectors: IMU samples in, the 14 states and one :class:`PushEvent` per push out.

The thesis's two detectors (§3.4.2 and §3.4.3.1; :mod:`polaris_cli.imu` says what we
changed and why): :class:`AccelDetector`, the final accelerometer-only one, and
:class:`VelocityDetector`, the first one, on the torso's velocity.  Both read their
thresholds, filter settings and walk template from an
:class:`~polaris_cli.imu.ImuCalibration` (``polaris calibrate-imu`` writes it).  The
trial, the live trial and the Gym environment run them; they use plain floats per
sample because they run at 1 kHz on a weak CPU.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections import deque
from collections.abc import Iterable
from typing import Any

from polaris_cli.errors import ParameterError
from polaris_cli.imu import STRENGTHS, DetectorThresholds, ImuCalibration
from polaris_cli.types import (
    FALL,
    STABLE,
    Direction,
    ImuSample,
    PushEvent,
    State,
    Strength,
)


def angle_of(vx: float, vy: float) -> float:
    """Thesis side-hit angle (deg, [0, 360)) of a horizontal push vector, torso frame."""
    a = math.degrees(math.atan2(vy, vx)) % 360.0
    return 0.0 if a >= 360.0 else a


class PushDetector(ABC):
    """Turns IMU samples into the 14 states and one :class:`PushEvent` per push.

    Shared machinery: biases removed with the calibration; a gravity estimate tracks the
    torso's tilt (gyro propagation plus a slow pull toward the accelerometer, frozen
    while a push is under way so the push does not leak into it); the specific force
    minus that estimate is the torso's own acceleration.  When a subclass's feature
    crosses its onset, the detector watches a short ``window``, classifies the push
    from the peak and the mean direction, emits one event, and stays in that state for
    ``refractory`` s and until the feature is quiet again.  Tilt beyond
    ``fall_tilt_deg`` is the fall state, which wins over any push state.
    """

    name: str = "base"

    def __init__(
        self,
        calibration: ImuCalibration | None = None,
        thresholds: DetectorThresholds | None = None,
        window: float | None = None,
        refractory: float = 0.5,
        gravity_tau: float = 0.5,
        use_gyro: bool = True,
        max_freeze: float = 0.5,
        warmup: float = 0.05,
        use_template: bool = True,
        adapt: float | None = None,
    ) -> None:
        self.calibration = calibration or ImuCalibration.identity()
        self.thresholds = thresholds or self.calibration.thresholds
        if window is None:
            window = self.thresholds.window_s
        if adapt is None:
            adapt = self.thresholds.template_adapt
        if not (math.isfinite(adapt) and 0.0 <= adapt <= 1.0):
            raise ParameterError(f"detector adapt = {adapt}; it must lie in [0, 1]")
        self.template = self.calibration.walk_template if use_template else None
        self.adapt = float(adapt)
        tm = self.template
        shift_s = self.thresholds.template_shift_s
        self.shift = 0 if tm is None else max(0, int(round(shift_s * tm.rate)))
        #: the footfall-jitter search looks at the template at least every 2 ms, what a
        #: 500 Hz stream (the simulators', serve-sim's) has: between samples (linearly)
        #: when they are further apart (a 100 Hz BNO055 would otherwise get 3 candidates
        #: where a 500 Hz IMU gets 11)
        self._sub = 1 if tm is None else max(1, math.ceil(500.0 / tm.rate - 1e-9))
        for nm, v in (
            ("window", window),
            ("refractory", refractory),
            ("gravity_tau", gravity_tau),
            ("max_freeze", max_freeze),
        ):
            if not (math.isfinite(v) and v >= 0):
                raise ParameterError(f"detector {nm} = {v} s; it must be >= 0")
        if gravity_tau <= 0:
            raise ParameterError(f"detector gravity_tau = {gravity_tau} s; it must be > 0")
        self.window, self.refractory = float(window), float(refractory)
        self.gravity_tau, self.use_gyro, self.max_freeze = gravity_tau, use_gyro, max_freeze
        self.warmup = float(warmup)
        b = self.calibration.acc_bias
        gb = self.calibration.gyro_bias
        self._ab = (float(b[0]), float(b[1]), float(b[2]))
        self._gb = (float(gb[0]), float(gb[1]), float(gb[2]))
        self._cos_fall = math.cos(math.radians(self.thresholds.fall_tilt_deg))
        self.reset()

    # -- public -----------------------------------------------------------------
    def reset(self) -> None:
        """Forget everything: the next sample initialises the gravity estimate."""
        self._t: float | None = None
        self._g = (0.0, 0.0, 0.0)  # gravity-reaction (up) estimate, IMU frame
        self._state: State = STABLE
        self._falling = False
        self._hold_until = -math.inf
        self._armed = True
        self._in_window = False
        self._onset_t = 0.0
        self._peak = 0.0
        self._peak_level = 0
        self._sx = self._sy = 0.0
        self._freeze_since: float | None = None
        self._pending: list[PushEvent] = []
        self._quiet = True
        self.last_onset_t: float | None = None  # when the latest classified push began
        self._n_seen = 1
        self._t0 = 0.0
        self.tilt_deg = 0.0
        self.last_features: tuple[float, float, float] = (0.0, 0.0, 0.0)
        self._walk_t0: float | None = None
        self._rate_checked = False
        tm = self.template
        if tm is not None:
            self._tm_rate = tm.rate
            self._tm_start = [(float(a), float(b)) for a, b in tm.startup]
            self._tm_steady = [[float(a), float(b)] for a, b in tm.steady]
            self._tm_pending: deque[tuple[list[float], float, float] | None] = deque()
        self._reset_features()

    def rearm(self) -> None:
        """Ready for a push from the next sample on, whatever came before.

        For a caller that ignored the events so far (the live trial before it tells the
        operator to push): a false positive in the walk's start-up otherwise holds the
        detector for ``refractory`` s, and a push landing in that hold is missed and its
        rebound read as the opposite side (measured on serve-sim: a right-light event at
        the first steps, the front push 0.4 s later unseen, "back-medium" 0.25 s after
        it).  The gravity estimate, the features and the walk template's clock are kept."""
        self._armed = True
        self._in_window = False
        self._hold_until = -math.inf
        self._state = STABLE
        self._pending.clear()

    def start_walk(self, t: float) -> None:
        """The walk starts at ``t``: the walk template's clock runs from here.

        Without a call the detector takes its first sample's time (trial.py resets the
        detector together with the walk)."""
        self._walk_t0 = float(t)

    @property
    def state(self) -> State:
        """The state after the latest sample: fall > push (while held) > stable."""
        if self._falling:
            return FALL
        if self._t is not None and self._t < self._hold_until:
            return self._state
        return STABLE

    def update(self, sample: ImuSample) -> PushEvent | None:
        """Feed one sample; return an event when the state leaves stable (or falls)."""
        t = float(sample.t)
        try:  # tolist: three floats in one call
            (ax, ay, az), (wx, wy, wz) = sample.acc.tolist(), sample.gyro.tolist()
        except AttributeError:  # plain sequences
            (ax, ay, az), (wx, wy, wz) = ([float(v) for v in sample.acc],
                                          [float(v) for v in sample.gyro])
        (ab0, ab1, ab2), (gb0, gb1, gb2) = self._ab, self._gb
        ax, ay, az = ax - ab0, ay - ab1, az - ab2
        wx, wy, wz = wx - gb0, wy - gb1, wz - gb2
        if self.template is not None:
            ax, ay = self._subtract_walk(t, ax, ay)
        if self._t is None:
            self._t = self._t0 = t
            self._g = (ax, ay, az)
            return None
        dt = t - self._t
        if dt <= 0:
            return None  # repeated or out-of-order sample
        self._t = t
        self._track_gravity(ax, ay, az, wx, wy, wz, dt, t)
        gx, gy, gz = self._g
        dyn_x, dyn_y = ax - gx, ay - gy
        mag, level, vx, vy, quiet = self._features(dyn_x, dyn_y, wx, wy, dt)
        self.last_features = (mag, vx, vy)
        self._quiet = quiet

        # push onset / window / classification
        if self._in_window:
            self._sx += vx
            self._sy += vy
            if mag > self._peak:
                self._peak = mag
            self._peak_level = max(self._peak_level, level)
            if t - self._onset_t >= self.window - 1e-9:
                self._in_window = False
                self._pending.append(self._classify(t))
        elif level > 0 and self._armed and t >= self._hold_until and t - self._t0 >= self.warmup:
            self._in_window = True
            self._armed = False
            self._onset_t = t
            self._peak, self._peak_level = mag, level
            self._sx, self._sy = vx, vy
            if self.window <= 0:
                self._in_window = False
                self._pending.append(self._classify(t))
        if not self._armed and not self._in_window and quiet and t >= self._hold_until:
            self._armed = True

        # fall from tilt
        norm = math.sqrt(gx * gx + gy * gy + gz * gz) or 1.0
        cos_tilt = gz / norm
        self.tilt_deg = math.degrees(math.acos(max(-1.0, min(1.0, cos_tilt))))
        falling = cos_tilt < self._cos_fall
        if falling and not self._falling:
            self._falling = True
            fall_angle = angle_of(-gx, -gy)  # the side the torso tips away from
            self._pending.insert(0, PushEvent(t, FALL, self.tilt_deg, fall_angle))
        elif not falling:
            self._falling = False
        return self._pending.pop(0) if self._pending else None

    def run(self, samples: Iterable[ImuSample]) -> list[PushEvent]:
        """Feed many samples; return every event (handy for tests and calibration)."""
        out = []
        for s in samples:
            ev = self.update(s)
            if ev is not None:
                out.append(ev)
        return out

    # -- internals ---------------------------------------------------------------
    def _subtract_walk(self, t: float, ax: float, ay: float) -> tuple[float, float]:
        """The reading minus what the walk is expected to read now; adapts the steady
        stride toward what it reads while nothing is happening.

        The template is matched against the reading less the horizontal offset the
        gravity estimate already holds (what this unit's bias differs from the one
        calibrated, up to ±1.6 m/s^2 between two BNO055s): removing that offset is the
        gravity estimate's job.  Matched against the raw reading, the footfall search
        picked the template sample that cancels the offset instead of the walk's own
        (0.52 m/s^2 features in the kid's startup, 0.02 now), and the adapted steady
        stride took the whole offset over in its first stride, so the residual stepped
        by it and the gravity estimate decayed the step as a feature (1.07 m/s^2 from
        a 1.2 m/s^2 offset, 2.8x the kid's walk's own 0.38) that set its onset."""
        if self._walk_t0 is None:
            self._walk_t0 = t
        elif self._t is not None and not self._rate_checked and t > self._t:
            self._rate_checked = True
            rate = 1.0 / (t - self._t)
            if abs(rate / self._tm_rate - 1.0) > 0.05:
                import warnings

                warnings.warn(
                    f"IMU samples arrive at {rate:.0f} Hz but the walk template was recorded "
                    f"at {self._tm_rate:.0f} Hz; calibrate with the backend options the "
                    "trials use (`polaris calibrate-imu --imu-rate/--physics-hz`)",
                    stacklevel=3,
                )
        i = int(round((t - self._walk_t0) * self._tm_rate))
        if i < 0:
            return ax, ay
        # the walk's part of the reading: less the offset the gravity estimate holds
        # (none yet before the first sample has set it)
        if self._t is None:
            wx, wy = ax, ay
        else:
            wx, wy = ax - self._g[0], ay - self._g[1]
        n0 = len(self._tm_start)
        if i < n0:
            ex, ey = self._tm_start[i]
            if self.shift > 0:
                ex, ey = self._nearest(wx, wy, ex, ey, i)
            return ax - ex, ay - ey
        row = self._tm_steady[(i - n0) % len(self._tm_steady)]
        ex, ey = row
        if self.shift > 0:
            ex, ey = self._nearest(wx, wy, ex, ey, i)
        idle = (
            self.adapt > 0.0
            and self._quiet
            and not self._in_window
            and not self._falling
            and (self._t is None or self._t >= self._hold_until)
        )
        # the update of a row waits until the rows the shift search reads (within
        # ``shift`` samples) are past it, so this stride never sees its own readings
        pend = self._tm_pending
        pend.append((row, wx, wy) if idle else None)
        while len(pend) > self.shift:
            u = pend.popleft()
            if u is not None:
                r, x, y = u
                k = self.adapt
                r[0] += k * (x - r[0])
                r[1] += k * (y - r[1])
        return ax - ex, ay - ey

    def _nearest(self, ax: float, ay: float, ex: float, ey: float, i: int) -> tuple[float, float]:
        """The template value within ``shift`` samples of ``i`` closest to the reading:
        a footfall a few ms early or late is not a push."""
        best = (ax - ex) ** 2 + (ay - ey) ** 2
        start, st = self._tm_start, self._tm_steady
        n0, ns = len(start), len(st)
        sub = self._sub
        prev = None
        for j in range(max(0, i - self.shift), i + self.shift + 1):
            r = start[j] if j < n0 else st[(j - n0) % ns]
            if sub > 1 and prev is not None:  # between two samples, at 1 ms steps
                for k in range(1, sub):
                    f = k / sub
                    cx = prev[0] + f * (r[0] - prev[0])
                    cy = prev[1] + f * (r[1] - prev[1])
                    d = (ax - cx) ** 2 + (ay - cy) ** 2
                    if d < best:
                        best, ex, ey = d, cx, cy
            prev = r
            if j != i:
                rx, ry = r
                d = (ax - rx) ** 2 + (ay - ry) ** 2
                if d < best:
                    best, ex, ey = d, rx, ry
        return ex, ey

    def _track_gravity(
        self,
        ax: float,
        ay: float,
        az: float,
        wx: float,
        wy: float,
        wz: float,
        dt: float,
        t: float,
    ) -> None:
        gx, gy, gz = self._g
        if self.use_gyro and self.template is None:
            # (with a walk template the walk's own tilt is in the template: turning the
            # estimate with the gyro too would count it twice)
            # the up vector is fixed in the world: in the IMU frame dg/dt = -w x g
            cx, cy, cz = wy * gz - wz * gy, wz * gx - wx * gz, wx * gy - wy * gx
            gx, gy, gz = gx - cx * dt, gy - cy * dt, gz - cz * dt
        busy = self._in_window or not self._quiet
        if busy:
            if self._freeze_since is None:
                self._freeze_since = t
            frozen = t - self._freeze_since < self.max_freeze
        else:
            self._freeze_since = None
            frozen = False
        if not frozen:
            # a running mean for the first samples, so one noisy first reading does not
            # leave a slowly decaying offset that looks like a push
            self._n_seen += 1
            k = max(dt / (self.gravity_tau + dt), 1.0 / self._n_seen)
            gx, gy, gz = gx + k * (ax - gx), gy + k * (ay - gy), gz + k * (az - gz)
        self._g = (gx, gy, gz)

    def _classify(self, t: float) -> PushEvent:
        angle = angle_of(self._sx, self._sy)
        direction = self.thresholds.classify_direction(angle)
        strength = self._strength(direction)
        state = State("push", direction, strength)
        self._state = state
        self._hold_until = t + self.refractory
        self.last_onset_t = self._onset_t
        return PushEvent(t, state, self._peak, angle)

    @abstractmethod
    def _reset_features(self) -> None: ...

    @abstractmethod
    def _features(
        self, dyn_x: float, dyn_y: float, wx: float, wy: float, dt: float
    ) -> tuple[float, int, float, float, bool]:
        """(magnitude, level 0-3, push vector x, y, quiet) for one sample."""

    @abstractmethod
    def _strength(self, direction: Direction) -> Strength: ...


class AccelDetector(PushDetector):
    """Thesis §3.4.3.1: horizontal acceleration magnitude and direction, accelerometer only.

    The torso's own horizontal acceleration is low-pass filtered (first order,
    ``lowpass_tau``) to reject sensor and footfall noise.  A push starts when its
    magnitude ``sqrt(ax² + ay²)`` (eq. 3.25) passes ``thresholds.onset``; the side is
    the nearest calibrated centre to ``atan2(ay, ax)`` of the mean vector over the
    window (eq. 3.26, in this project's frame), the strength is the window's peak
    against that side's cut points.  Quiet again below ``release`` × onset.  With a
    walk template in the calibration the expected walking reading is removed first
    (module docstring); ``lowpass_tau`` defaults to the thresholds' ``lowpass_tau_s``
    and ``window`` to their ``window_s``.
    """

    name = "accel"

    def __init__(
        self,
        calibration: ImuCalibration | None = None,
        thresholds: DetectorThresholds | None = None,
        lowpass_tau: float | None = None,
        release: float = 0.7,
        **kw: Any,
    ) -> None:
        if lowpass_tau is None:
            th = thresholds or (calibration.thresholds if calibration else DetectorThresholds())
            lowpass_tau = th.lowpass_tau_s
        if not (math.isfinite(lowpass_tau) and lowpass_tau >= 0):
            raise ParameterError(f"lowpass_tau = {lowpass_tau} s; it must be >= 0")
        self.lowpass_tau, self.release = float(lowpass_tau), float(release)
        super().__init__(calibration, thresholds, **kw)

    def _reset_features(self) -> None:
        self._fx = self._fy = 0.0

    def _features(
        self, dyn_x: float, dyn_y: float, wx: float, wy: float, dt: float
    ) -> tuple[float, int, float, float, bool]:
        k = dt / (self.lowpass_tau + dt)
        self._fx += k * (dyn_x - self._fx)
        self._fy += k * (dyn_y - self._fy)
        mag = math.hypot(self._fx, self._fy)
        onset = self.thresholds.onset
        return mag, int(mag > onset), self._fx, self._fy, mag < self.release * onset

    def _strength(self, direction: Direction) -> Strength:
        return self.thresholds.classify_strength(direction, self._peak)


class VelocityDetector(PushDetector):
    """Thesis §3.4.2: linear-velocity thresholds and 50 °/s angular-velocity bins.

    Linear velocity is the leaky integral (time constant ``leak_tau``) of the torso's
    horizontal acceleration, so sensor bias and slow drift do not accumulate.  Its
    magnitude against ``velocity_cuts`` (0.9 / 1.2 / 1.4 m/s) gives a level 1-3; the
    horizontal rate in ``angular_bin_deg_s`` bins (bin 1 light, 2 medium, 3+ strong)
    gives another; the push's level is the larger.  Stable below ``velocity_stable``
    (0.2 m/s) and in bin 0.  Direction: velocity vector, or for a rate-only detection
    the way the torso tips (a forward pitch, +ωy, is a hit on the back).
    """

    name = "velocity"

    def __init__(
        self,
        calibration: ImuCalibration | None = None,
        thresholds: DetectorThresholds | None = None,
        leak_tau: float = 1.0,
        **kw: Any,
    ) -> None:
        if not (math.isfinite(leak_tau) and leak_tau > 0):
            raise ParameterError(f"leak_tau = {leak_tau} s; it must be > 0")
        self.leak_tau = float(leak_tau)
        super().__init__(calibration, thresholds, **kw)

    def _reset_features(self) -> None:
        self._vx = self._vy = 0.0
        self.velocity = (0.0, 0.0)

    def _features(
        self, dyn_x: float, dyn_y: float, wx: float, wy: float, dt: float
    ) -> tuple[float, int, float, float, bool]:
        th = self.thresholds
        decay = math.exp(-dt / self.leak_tau)
        self._vx = self._vx * decay + dyn_x * dt
        self._vy = self._vy * decay + dyn_y * dt
        self.velocity = (self._vx, self._vy)
        speed = math.hypot(self._vx, self._vy)
        lin_level = sum(speed >= c for c in th.velocity_cuts)
        rate = math.degrees(math.hypot(wx, wy))
        ang_level = min(int(rate // th.angular_bin_deg_s), 3)
        level = max(lin_level, ang_level)
        if lin_level >= ang_level and speed > 0:
            vx, vy = self._vx, self._vy
        else:  # tip direction: +wy tips the top toward +x, -wx toward +y
            vx, vy = wy, -wx
        quiet = speed < th.velocity_stable and ang_level == 0
        return speed, level, vx, vy, quiet

    def _strength(self, direction: Direction) -> Strength:
        return STRENGTHS[max(1, min(self._peak_level, 3)) - 1]


DETECTORS: dict[str, type[PushDetector]] = {
    AccelDetector.name: AccelDetector,
    VelocityDetector.name: VelocityDetector,
}


#: when a detector reports a push (``Strategy.trigger``): "classified" after its window
#: (side and strength from the window's mean and peak), "onset" at the sample that
#: crosses the onset threshold (no window: the same crossings, so the same false
#: positives, the class read from that one sample)
TRIGGERS = ("classified", "onset")


def make_detector(name: str, calibration: ImuCalibration | None = None,
                  trigger: str = "classified", **kw: Any) -> PushDetector:
    """A detector by name ("accel", "velocity") that reports at ``trigger``."""
    try:
        cls = DETECTORS[name]
    except KeyError:
        from polaris_cli.errors import UnknownNameError

        raise UnknownNameError("push detector", name, DETECTORS) from None
    if trigger not in TRIGGERS:
        from polaris_cli.errors import UnknownNameError

        raise UnknownNameError("detector trigger", trigger, TRIGGERS)
    if trigger == "onset":
        kw["window"] = 0.0
    return cls(calibration, **kw)


