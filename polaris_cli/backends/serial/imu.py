"""IMU readers for the real robot: PhidgetSpatial (Phidget22) and an MPU-6050 on an Arduino.

Both run a background thread (or the Phidget library's callback thread), keep the
newest :class:`~polaris_cli.types.ImuSample` (SI units, IMU frame, gravity included:
+9.81 m/s^2 on z when level) and the host's monotonic time it arrived, so the backend's
watchdog can tell a silent IMU (> 20 ms) from a quiet one.

Phidget22 is imported only when a PhidgetSpatial is opened; without the package or its
native ``libphidget22`` every other command works and asking for the Phidget gives one
:class:`~polaris_cli.errors.DeviceError` line.

MPU-6050 line protocol (the Arduino sketch prints one line per sample, 115200 bit/s or
faster)::

    $MPU,<t_us>,<ax>,<ay>,<az>,<gx>,<gy>,<gz>*<XX>\\r\\n

``t_us`` is the Arduino's ``micros()``, the six values are the raw int16 registers
(ACCEL_XOUT.. / GYRO_XOUT..), ``XX`` the hex XOR of the characters between ``$`` and
``*`` (NMEA style).  Full scale defaults to +-2 g and +-250 deg/s (the chip's reset
values: 16384 LSB/g, 131 LSB/(deg/s)).  Lines that fail the checksum are counted and
dropped: the thesis found this sensor "noisy and slow" (SPEC.md), and a corrupted line
must never become a push.

Sketch (Arduino Nano, Wire + I2C address 0x68)::

    void loop() {
      Wire.beginTransmission(0x68); Wire.write(0x3B); Wire.endTransmission(false);
      Wire.requestFrom(0x68, 14);  int16_t v[7];
      for (int i = 0; i < 7; i++) v[i] = Wire.read() << 8 | Wire.read();
      char b[80]; int n = snprintf(b, 80, "MPU,%lu,%d,%d,%d,%d,%d,%d", micros(),
                                   v[0], v[1], v[2], v[4], v[5], v[6]);
      uint8_t x = 0; for (int i = 0; i < n; i++) x ^= b[i];
      Serial.print('$'); Serial.print(b); Serial.print('*');
      if (x < 16) Serial.print('0'); Serial.println(x, HEX);
    }
"""

from __future__ import annotations

import contextlib
import math
import threading
import time
from abc import ABC, abstractmethod
from collections import deque

import numpy as np

from polaris_cli.errors import DeviceError, UnknownNameError
from polaris_cli.types import G0 as G  # datasheet g: standard gravity
from polaris_cli.types import ImuSample


class ImuReader(ABC):
    """A source of ImuSamples on a background thread."""

    name: str = "imu"

    #: samples kept for :meth:`drain` between two control ticks (2 s at 1 kHz)
    BACKLOG = 2048

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._latest: ImuSample | None = None
        self._arrived = 0.0
        self._pending: deque[tuple[ImuSample, float]] = deque(maxlen=self.BACKLOG)
        self.samples = 0
        self.rejected = 0

    @abstractmethod
    def open(self) -> ImuReader: ...

    @abstractmethod
    def close(self) -> None: ...

    def _publish(self, sample: ImuSample) -> None:
        with self._lock:
            self._latest = sample
            self._arrived = time.monotonic()
            self._pending.append((sample, self._arrived))
            self.samples += 1

    def drain(self) -> list[tuple[ImuSample, float]]:
        """Every sample since the last drain, oldest first, each with the host monotonic
        time it arrived: detectors want all of them, not only the newest."""
        with self._lock:
            out = list(self._pending)
            self._pending.clear()
        return out

    def latest(self) -> tuple[ImuSample, float] | None:
        """The newest sample and the host monotonic time it arrived, or None."""
        with self._lock:
            if self._latest is None:
                return None
            return self._latest, self._arrived

    def wait_first(self, timeout_s: float = 1.0) -> ImuSample:
        """Block until the first sample; a silent IMU is a DeviceError."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            got = self.latest()
            if got is not None:
                return got[0]
            time.sleep(0.001)
        raise DeviceError(f"{self.name}: no sample within {timeout_s:g} s; check the IMU cable")

    def __enter__(self) -> ImuReader:
        return self.open()

    def __exit__(self, *exc: object) -> None:
        self.close()


# --------------------------------------------------------------------------- Phidget


def load_phidget22():  # noqa: ANN201 - the Phidget22 Spatial class
    """Import Phidget22's Spatial lazily; one clear DeviceError when it cannot load."""
    try:
        from Phidget22.Devices.Spatial import Spatial
    except ImportError as exc:
        raise DeviceError(
            "the PhidgetSpatial IMU needs the Phidget22 package: "
            "pip install 'polaris-cli[phidget]' (and libphidget22 from phidgets.com "
            f"if your platform's wheel lacks it) [{exc}]"
        ) from None
    except OSError as exc:  # the native library is missing or the wrong architecture
        raise _native_missing(exc) from None
    try:  # the native library loads on first use: probe it before building a channel
        from Phidget22._phidget_support import PhidgetSupport
    except ImportError:  # another layout: the constructor below will tell
        return Spatial
    try:
        PhidgetSupport.getDll()
    except OSError as exc:
        raise _native_missing(exc) from None
    return Spatial


def _native_missing(exc: OSError) -> DeviceError:
    return DeviceError(
        f"Phidget22 is installed but its native library cannot load ({exc}); install "
        "libphidget22 and libusb-1.0 (https://www.phidgets.com/docs/OS_-_Linux)"
    )


class PhidgetSpatialReader(ImuReader):
    """PhidgetSpatial Precision 3/3/3 through Phidget22, at ``interval_ms`` (1 = 1 kHz)."""

    name = "PhidgetSpatial"

    def __init__(
        self, serial_number: int | None = None, interval_ms: int = 1, attach_timeout_ms: int = 2000
    ) -> None:
        super().__init__()
        self.serial_number = serial_number
        self.interval_ms = interval_ms
        self.attach_timeout_ms = attach_timeout_ms
        self._dev = None

    def _on_data(
        self, _ch: object, acc: list[float], gyro: list[float], _mag: object, timestamp_ms: float
    ) -> None:
        self._publish(phidget_sample(acc, gyro, timestamp_ms))

    def open(self) -> PhidgetSpatialReader:
        spatial_cls = load_phidget22()
        try:
            dev = spatial_cls()
        except OSError as exc:
            raise _native_missing(exc) from None
        try:
            if self.serial_number is not None:
                dev.setDeviceSerialNumber(self.serial_number)
            dev.setOnSpatialDataHandler(self._on_data)
            dev.openWaitForAttachment(self.attach_timeout_ms)
            with contextlib.suppress(Exception):  # older firmware has a larger minimum
                dev.setDataInterval(max(self.interval_ms, dev.getMinDataInterval()))
        except Exception as exc:  # PhidgetException
            with contextlib.suppress(Exception):
                dev.close()
            raise DeviceError(
                f"PhidgetSpatial did not attach within {self.attach_timeout_ms} ms ({exc}); "
                "check the USB cable and that no other program holds it"
            ) from None
        self._dev = dev
        return self

    def close(self) -> None:
        if self._dev is not None:
            with contextlib.suppress(Exception):
                self._dev.close()
            self._dev = None


def phidget_sample(acc_g: list[float], gyro_dps: list[float], timestamp_ms: float) -> ImuSample:
    """Phidget units (g, deg/s, ms) to an ImuSample (m/s^2, rad/s, s)."""
    return ImuSample(
        t=float(timestamp_ms) / 1000.0,
        acc=np.asarray(acc_g, dtype=float) * G,
        gyro=np.radians(np.asarray(gyro_dps, dtype=float)),
    )


# --------------------------------------------------------------------------- MPU-6050


def mpu_line(t_us: int, raw: tuple[int, int, int, int, int, int]) -> bytes:
    """One line of the Arduino protocol (used by the emulated IMU and tests)."""
    body = "MPU," + ",".join(str(int(v)) for v in (t_us, *raw))
    x = 0
    for ch in body.encode():
        x ^= ch
    return f"${body}*{x:02X}\r\n".encode()


def parse_mpu_line(
    line: bytes, acc_lsb_per_g: float = 16384.0, gyro_lsb_per_dps: float = 131.0
) -> ImuSample | None:
    """An ImuSample from one line, or None if it is malformed or fails its checksum."""
    try:
        text = line.strip().decode("ascii")
        if not text.startswith("$") or "*" not in text:
            return None
        body, check = text[1:].rsplit("*", 1)
        x = 0
        for ch in body.encode():
            x ^= ch
        if int(check, 16) != x:
            return None
        fields = body.split(",")
        if fields[0] != "MPU" or len(fields) != 8:
            return None
        t_us, ax, ay, az, gx, gy, gz = (int(f) for f in fields[1:])
    except (ValueError, UnicodeDecodeError):
        return None
    acc = np.array([ax, ay, az], dtype=float) / acc_lsb_per_g * G
    gyro = np.radians(np.array([gx, gy, gz], dtype=float) / gyro_lsb_per_dps)
    return ImuSample(t=t_us / 1e6, acc=acc, gyro=gyro)


class Mpu6050SerialReader(ImuReader):
    """An MPU-6050 streamed by an Arduino over USB serial (the thesis's first IMU)."""

    name = "MPU-6050"

    def __init__(
        self,
        port: str,
        baud: int = 115200,
        acc_full_scale_g: float = 2.0,
        gyro_full_scale_dps: float = 250.0,
    ) -> None:
        super().__init__()
        self.port = port
        self.baud = baud
        self.acc_lsb = 32768.0 / acc_full_scale_g
        self.gyro_lsb = 32768.0 / gyro_full_scale_dps
        self._ser = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._wrap_us = 0  # micros() wraps every 71.6 minutes
        self._last_us = -1

    def open(self) -> Mpu6050SerialReader:
        try:
            import serial
        except ImportError:  # pragma: no cover - a dependency
            raise DeviceError("the MPU-6050 reader needs pyserial: pip install pyserial") from None
        try:
            self._ser = serial.Serial(self.port, self.baud, timeout=0.05)
        except (serial.SerialException, OSError) as exc:
            raise DeviceError(
                f"cannot open the MPU-6050 port {self.port}: {exc}; check --imu-port"
            ) from None
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="mpu6050-reader", daemon=True)
        self._thread.start()
        return self

    def _run(self) -> None:
        buf = bytearray()
        while not self._stop.is_set():
            try:
                ser = self._ser
                chunk = ser.read(ser.in_waiting or 1) if ser is not None else b""
            except Exception:  # port gone: the watchdog notices the silence
                time.sleep(0.005)
                continue
            if not chunk:
                continue
            buf += chunk
            while True:
                nl = buf.find(b"\n")
                if nl < 0:
                    if len(buf) > 512:
                        buf.clear()
                    break
                line = bytes(buf[: nl + 1])
                del buf[: nl + 1]
                sample = parse_mpu_line(line, self.acc_lsb, self.gyro_lsb)
                if sample is None:
                    self.rejected += 1
                    continue
                self._publish(self._unwrap(sample))

    def _unwrap(self, s: ImuSample) -> ImuSample:
        us = int(round(s.t * 1e6))
        if self._last_us >= 0 and us + (1 << 31) < self._last_us:
            self._wrap_us += 1 << 32
        self._last_us = us
        return ImuSample(t=(us + self._wrap_us) / 1e6, acc=s.acc, gyro=s.gyro)

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=1.0)
        if self._ser is not None:
            with contextlib.suppress(Exception):
                self._ser.close()
        self._ser = None


def make_imu(kind: str, port: str | None = None) -> ImuReader | None:
    """``phidget`` | ``mpu6050`` (needs ``port``) | ``none``."""
    kind = kind.lower().replace("-", "")
    if kind in ("none", ""):
        return None
    if kind in ("phidget", "phidgetspatial", "phidget_spatial_precision"):
        return PhidgetSpatialReader()
    if kind in ("mpu6050", "mpu"):
        if not port:
            raise DeviceError("the MPU-6050 IMU needs its Arduino's port: --imu-port /dev/ttyUSB1")
        return Mpu6050SerialReader(port)

    raise UnknownNameError("IMU", kind, ["phidget", "mpu6050", "none"])


def nan_sample(t: float) -> ImuSample:
    """What a backend without an IMU reports: NaN, never a made-up gravity vector."""
    return ImuSample(t=t, acc=np.full(3, math.nan), gyro=np.full(3, math.nan))
