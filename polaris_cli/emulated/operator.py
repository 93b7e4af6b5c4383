"""A scripted person for the simulated robot: runs a serial command against
``polaris serve-sim`` and does what its ``operator:`` lines ask.

Serial commands talk to the person at the robot in lines that start with
``operator:`` (output.Operator).  :func:`follow` reads them and acts on the simulated
robot through serve-sim's stdin, as a person would on the real one:

* "Hold the robot still, ... (roll R deg, pitch P deg), then press Enter" -> ``hold R P``
  then Enter;
* "stand the robot up ..." -> ``reset`` then Enter;
* "push the robot on its SIDE, released at CM cm" -> ``push SIDE CM``;
* any other question -> Enter (keep the robot's own verdict).

This is how the tests drive push, eval and calibrate-imu end to end through real
packets, and how to demo them without a robot::

    python -m polaris_cli.emulated.operator --protocol 2 -- \\
        polaris push --backend serial --imu mpu6050 --dir front --dist 40

(``--port`` and ``--imu-port`` are appended from serve-sim's ports.)
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import IO, Any

HOLD = re.compile(r"roll (-?[\d.]+) deg, pitch (-?[\d.]+) deg")
PUSH = re.compile(r"push the robot on its (\w+), released at ([\d.]+) cm")


def _polaris() -> list[str]:
    """The polaris command of this interpreter (works inside a venv without PATH)."""
    return [sys.executable, "-c", "from polaris_cli.cli import main; main()"]


@dataclass
class SimSession:
    """``polaris serve-sim`` in a subprocess; :attr:`ready` is its first JSON line."""

    args: Sequence[str] = ()
    ready: dict[str, Any] = field(default_factory=dict)
    events: list[dict[str, Any]] = field(default_factory=list)
    proc: subprocess.Popen | None = None

    def start(self, timeout_s: float = 30.0) -> SimSession:
        self.proc = subprocess.Popen(
            [*_polaris(), "serve-sim", "--catch", *self.args], stdin=subprocess.PIPE,
            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, bufsize=1)
        got = threading.Event()

        def read(out: IO[str]) -> None:
            for line in out:
                try:
                    ev = json.loads(line)
                except ValueError:
                    continue
                self.events.append(ev)
                if ev.get("event") == "ready":
                    self.ready = ev
                    got.set()

        assert self.proc.stdout is not None
        threading.Thread(target=read, args=(self.proc.stdout,), daemon=True).start()
        if not got.wait(timeout_s):
            self.close()
            raise RuntimeError("serve-sim did not print its ports in time")
        return self

    def flags(self) -> list[str]:
        """The serial flags that reach this simulated robot."""
        r = self.ready
        return ["--port", r["port"], "--imu-port", r["imu_port"],
                "--protocol", f"{r['protocol']:g}", "--baud", str(r["baud"])]

    def send(self, line: str) -> None:
        assert self.proc is not None and self.proc.stdin is not None
        self.proc.stdin.write(line + "\n")
        self.proc.stdin.flush()

    def close(self) -> None:
        if self.proc is None:
            return
        try:
            self.send("quit")
            self.proc.wait(timeout=10)
        except (OSError, ValueError, subprocess.TimeoutExpired):
            self.proc.kill()
            self.proc.wait()
        self.proc = None

    def __enter__(self) -> SimSession:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()


@dataclass
class Followed:
    """What a followed command did: exit code, stdout, stderr, the operator lines."""

    rc: int
    stdout: str
    stderr: str
    said: list[str]


def follow(command: Sequence[str], sim: SimSession, timeout_s: float = 300.0,
           settle_s: float = 0.3) -> Followed:
    """Run ``command`` (a polaris command line, without "polaris") and act on its
    operator lines; ``settle_s``: how long a hold or a stand-up takes the "person"."""
    # a virtual machine pauses whole processes for 30-70 ms now and then (measured:
    # serve-sim's IMU stamps gap 34 ms, the host's tick 67 ms late, both at once); the
    # real robot's 20 ms IMU watchdog would stop the emulated one for it
    env = {"POLARIS_IMU_SILENCE_MS": "100", **os.environ, "COLUMNS": "200"}
    proc = subprocess.Popen([*_polaris(), *command], stdin=subprocess.PIPE,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            bufsize=1, env=env)
    assert proc.stdin is not None and proc.stderr is not None and proc.stdout is not None
    out: list[str] = []
    threading.Thread(target=lambda: out.append(proc.stdout.read()),  # type: ignore[union-attr]
                     daemon=True).start()
    err: list[str] = []
    said: list[str] = []
    timer = threading.Timer(timeout_s, proc.kill)
    timer.start()
    try:
        for line in proc.stderr:
            err.append(line)
            if not line.startswith("operator:"):
                continue
            text = line[len("operator:"):].strip()
            said.append(text)
            hold, push = HOLD.search(text), PUSH.search(text)
            if hold:
                sim.send(f"hold {hold.group(1)} {hold.group(2)}")
                time.sleep(settle_s)
            elif "stand the robot up" in text:
                sim.send("reset")
                time.sleep(settle_s)
            elif push:
                sim.send(f"push {push.group(1)} {push.group(2)}")
                continue  # an instruction, not a question
            elif not text.endswith(("Enter", "Enter:", "]", "?")) and "press Enter" not in text:
                continue
            try:
                proc.stdin.write("\n")
                proc.stdin.flush()
            except OSError:
                pass
        rc = proc.wait()
    finally:
        timer.cancel()
    time.sleep(0.05)
    return Followed(rc, "".join(out), "".join(err), said)


def main() -> None:
    ap = argparse.ArgumentParser(description="Run a serial polaris command against "
                                             "serve-sim, doing what it asks the operator.")
    ap.add_argument("--protocol", default="1")
    ap.add_argument("--surface", default="concrete")
    ap.add_argument("command", nargs=argparse.REMAINDER,
                    help="-- polaris push --backend serial ...")
    a = ap.parse_args()
    cmd = [c for c in a.command if c != "--"]
    if cmd and cmd[0] == "polaris":
        cmd = cmd[1:]
    with SimSession(["--protocol", a.protocol, "--surface", a.surface]) as sim:
        res = follow([*cmd, *sim.flags()], sim)
    sys.stdout.write(res.stdout)
    sys.stderr.write(res.stderr)
    sys.exit(res.rc)


if __name__ == "__main__":
    main()
