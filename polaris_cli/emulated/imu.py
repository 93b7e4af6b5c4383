"""An emulated MPU-6050-on-an-Arduino on a second pty, speaking the reader's line protocol.

It streams a still, level robot (az = +1 g) with seeded noise at ``rate_hz``; tests can
make it fall silent (:meth:`EmulatedImu.silence`), corrupt lines, or tilt it; a
simulation feeds it the readings of a moving robot (:meth:`EmulatedImu.feed`).
"""

from __future__ import annotations

import contextlib
import os
import pty
import threading
import time
import tty

import numpy as np

from polaris_cli.backends.serial.imu import mpu_line


class EmulatedImu:
    """The Arduino end of the USB serial line; :attr:`path` is what the reader opens."""

    def __init__(self, rate_hz: float = 500.0, seed: int = 0, noise_counts: float = 30.0) -> None:
        self.rate_hz = rate_hz
        self.rng = np.random.default_rng(seed)
        self.noise = noise_counts
        self.acc_g = np.array([0.0, 0.0, 1.0])
        self.gyro_dps = np.zeros(3)
        self.lines = 0
        self._silent_until = 0.0
        self._corrupt = 0
        self._master: int | None = None
        self._slave: int | None = None
        self.path = ""
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._noise: list[list[float]] = []
        self._t0: float | None = None  # monotonic time of micros() = 0
        self._fed_mode = False  # a simulation feeds the readings (feed)
        self._last_emit = 0.0
        #: s: fed, and nothing came for this long (a late simulation tick, 10 ms apart when
        #: on time): repeat the last reading, under the host's 20 ms silence watchdog
        self.keepalive_s = 0.015

    def start(self) -> EmulatedImu:
        self._master, self._slave = pty.openpty()
        tty.setraw(self._master)
        tty.setraw(self._slave)
        self.path = os.ttyname(self._slave)
        self._thread = threading.Thread(target=self._run, name="emulated-imu", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=1.0)
        for fd in (self._master, self._slave):
            if fd is not None:
                with contextlib.suppress(OSError):
                    os.close(fd)
        self._master = self._slave = None

    def __enter__(self) -> EmulatedImu:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def silence(self, seconds: float) -> None:
        """Send nothing for ``seconds`` (a loose USB cable, a busy Arduino)."""
        self._silent_until = time.monotonic() + seconds

    def feed(self, acc_g: np.ndarray, gyro_dps: np.ndarray) -> None:
        """Send readings (rows of g and deg/s) now, one line each, time-stamped one
        period apart and ending now: a simulation's samples of one tick.  From the first
        feed on, the free-running stream stops (the simulation is the clock)."""
        acc, gyro = np.atleast_2d(acc_g), np.atleast_2d(gyro_dps)
        n = len(acc)
        now = time.monotonic()
        if self._t0 is None:
            self._t0 = now - 1.0  # stamps stay positive for the batch's earlier samples
        self._fed_mode = True
        period = 1.0 / self.rate_hz
        for k, (a, w) in enumerate(zip(acc, gyro, strict=True)):
            self.acc_g, self.gyro_dps = np.array(a, dtype=float), np.array(w, dtype=float)
            self._emit(max(now - (n - 1 - k) * period, self._last_emit + 1e-6))

    def _emit(self, now: float) -> None:
        """One line of the current reading (plus noise) stamped ``now``."""
        if now < self._silent_until:
            return
        if not self._noise:  # noise in blocks: one numpy call per 256 lines, not per line
            scale = np.array([1.0, 1.0, 1.0, 0.25, 0.25, 0.25]) * self.noise
            self._noise = (self.rng.normal(0.0, 1.0, (256, 6)) * scale).tolist()
        n = self._noise.pop()
        ideal = (*(self.acc_g * 16384.0), *(self.gyro_dps * 131.0))
        raw = tuple(max(-32768, min(32767, int(v + e))) for v, e in zip(ideal, n, strict=True))
        t_us = int((now - (self._t0 or now)) * 1e6) & 0xFFFF_FFFF
        line = mpu_line(t_us, raw)  # type: ignore[arg-type]
        if self._corrupt > 0:
            self._corrupt -= 1
            line = line[:5] + b"9" + line[6:]
        with contextlib.suppress(OSError, TypeError):
            os.write(self._master, line)  # type: ignore[arg-type]
        self.lines += 1
        self._last_emit = now

    def corrupt(self, lines: int) -> None:
        self._corrupt += lines

    def _run(self) -> None:
        period = 1.0 / self.rate_hz
        self._t0 = self._t0 or time.monotonic()
        nxt = self._t0
        while not self._stop.is_set():
            now = time.monotonic()
            if self._fed_mode:
                # the simulation is late (a loaded machine): the Arduino would keep
                # streaming, so repeat the last reading rather than fall silent
                if now - self._last_emit > self.keepalive_s:
                    self._emit(now)
                time.sleep(0.002)
                continue
            if now < nxt:
                time.sleep(min(nxt - now, 0.002))
                continue
            nxt += period
            if nxt < now - 0.05:
                nxt = now  # do not burst after a stall
            self._emit(now)
