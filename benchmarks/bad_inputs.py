"""The bad-input table of issue 20, run as a new user would: one row per input.

    python benchmarks/bad_inputs.py [--json]

Each row runs ``polaris`` in a fresh interpreter with an empty ``POLARIS_HOME`` (a temp
folder) and checks what a user must get: exit status 2 (130 for Ctrl-C), exactly one
``polaris:`` line naming the problem, no traceback, and nothing written or replaced.
Rows the project has not fixed yet are listed too and print FAIL: the table is the
to-do list, not a scoreboard.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


@dataclass
class Row:
    what: str
    args: list[str]
    code: int = 2
    needle: str = ""
    setup: Callable[[Path], None] | None = None
    check: Callable[[Path, subprocess.CompletedProcess[str]], str] | None = None  # "" = ok
    sigint_after: float | None = None


def _run(args: list[str], home: Path, sigint_after: float | None) -> subprocess.CompletedProcess:
    env = {**os.environ, "POLARIS_HOME": str(home / "home")}
    cmd = [sys.executable, "-m", "polaris_cli.cli", *args]
    if sigint_after is None:
        return subprocess.run(cmd, env=env, cwd=home, capture_output=True, text=True,
                              timeout=600)
    proc = subprocess.Popen(cmd, env=env, cwd=home, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)
    time.sleep(sigint_after)
    os.killpg(proc.pid, signal.SIGINT)
    out, err = proc.communicate(timeout=120)
    return subprocess.CompletedProcess(cmd, proc.returncode, out, err)


def _robot_copy(home: Path, old: str, new: str) -> None:
    dst = home / "robot"
    dst.mkdir()
    for name in ("robot.toml", "polaris.urdf"):
        shutil.copy(ROOT / "robots" / "polaris" / name, dst / name)
    urdf = dst / "polaris.urdf"
    urdf.write_text(urdf.read_text().replace(old, new, 1))


def _a_file(home: Path) -> None:
    (home / "afile").write_text("keep me")


def _kept(home: Path, _res: subprocess.CompletedProcess[str]) -> str:
    return "" if (home / "afile").read_text() == "keep me" else "afile was changed"


def _fitted_calibration(home: Path) -> None:
    folder = home / "home" / "polaris"
    folder.mkdir(parents=True)
    shutil.copy(ROOT / "robots" / "polaris" / "imu_calibration.json",
                folder / "imu_calibration.concrete.json")


def _calibration_kept(home: Path, _res: subprocess.CompletedProcess[str]) -> str:
    now = (home / "home" / "polaris" / "imu_calibration.concrete.json").read_bytes()
    was = (ROOT / "robots" / "polaris" / "imu_calibration.json").read_bytes()
    return "" if now == was else "the fitted calibration was replaced"


def _budget_kept(_home: Path, res: subprocess.CompletedProcess[str]) -> str:
    pushes = json.loads(res.stdout)["pushes"]
    return "" if pushes <= 60 else f"--budget 60 ran {pushes} pushes"


def _capped(_home: Path, res: subprocess.CompletedProcess[str]) -> str:
    return "" if "cores; using" in res.stderr else "no warning about the worker count"


FAKE = ["--backend", "fake"]
ROWS = [
    Row("calibrate-imu over a fitted calibration", ["calibrate-imu", "--pushes", "0"],
        needle="pass --force", setup=_fitted_calibration, check=_calibration_kept),
    *[Row(f"{c} --seed -1", [c, "--seed", "-1"], needle="'--seed'")
      for c in ("push", "eval", "walk", "calibrate-imu")],
    Row("eval --out FILE", ["eval", *FAKE, "--out", "afile"], needle="is a file",
        setup=_a_file, check=_kept),
    Row("train --out FILE", ["train", *FAKE, "--out", "afile"], needle="is a file",
        setup=_a_file, check=_kept),
    Row("calibrate-imu --out FILE/x", ["calibrate-imu", "--out", "afile/x.json"],
        needle="is a file", setup=_a_file, check=_kept),
    Row("tune-cmp --out FOLDER", ["tune-cmp", "--out", "."], needle="is a folder"),
    Row("push --video FILE/x.gif", ["push", *FAKE, "--video", "afile/x.gif"],
        needle="is a file", setup=_a_file, check=_kept),
    Row("eval --out read-only", ["eval", *FAKE, "--out", "/sys/polaris"],
        needle="cannot write"),
    Row("URDF negative effort", ["robot", "show", "--robot", "robot"], needle="negative",
        setup=lambda h: _robot_copy(h, 'effort="3.1"', 'effort="-3.1"')),
    Row("URDF link without mass", ["robot", "show", "--robot", "robot"],
        needle="has no <mass>",
        setup=lambda h: _robot_copy(h, '<mass value="0.7"/>', "")),
    Row("URDF negative mass", ["robot", "show", "--robot", "robot"], needle="negative",
        setup=lambda h: _robot_copy(h, '<mass value="0.7"/>', '<mass value="-0.7"/>')),
    Row("push --dir 400", ["push", *FAKE, "--dir", "400"], needle="(-360, 360)"),
    Row("push --impulse 1e9", ["push", *FAKE, "--impulse", "1e9"], needle="give 0 to"),
    Row("eval --impulses 1:5:0", ["eval", "--sweep", "--impulses", "1:5:0"],
        needle="N = 0 levels"),
    Row("unknown option", ["push", "--nope"], needle="No such option"),
    Row("eval --executor dask", ["eval", *FAKE, "--executor", "dask"],
        needle="unknown executor 'dask'"),
    Row("train --address without ray", ["train", *FAKE, "--address", "10.0.0.1:6379"],
        needle="only with --executor ray"),
    Row("tune-cmp --executor ray --address closed port",
        ["tune-cmp", *FAKE, "--executor", "ray", "--address", "127.0.0.1:1"],
        needle="nothing answers there"),
    Row("eval --workers 1000 (capped, runs)",
        ["eval", *FAKE, "--strategy", "open_loop", "--surface", "concrete", "--pushes", "1",
         "--workers", "1000", "--out", "ev"], code=0, check=_capped),
    Row("Ctrl-C during eval", ["eval", *FAKE, "--strategy", "open_loop", "--pushes", "50",
                               "--workers", "1", "--out", "ev"], code=130,
        needle="interrupted", sigint_after=6.0),
    Row("Ctrl-C during calibrate-imu", ["calibrate-imu", "--out", "cal.json"], code=130,
        needle="interrupted (Ctrl-C)", sigint_after=8.0,
        check=lambda h, _r: "cal.json was written" if (h / "cal.json").exists() else ""),
    Row("no pybullet banner", ["push", "--strategy", "open_loop", "--impulse", "0.5"], code=0,
        check=lambda _h, r: "banner printed" if "pybullet build time" in r.stderr else ""),
    Row("train drl --budget 60 (too small for 24 models)",
        ["train", *FAKE, "--strategy", "drl", "--preset", "fast", "--budget", "60"],
        needle="need at least 144"),
    Row("train --budget 60 is a limit",
        ["train", *FAKE, "--strategy", "rl", "--surface", "concrete", "--budget", "60",
         "--workers", "1", "--json"], code=0, check=_budget_kept),
]


def judge(row: Row) -> dict[str, object]:
    with tempfile.TemporaryDirectory() as tmp:
        home = Path(tmp)
        if row.setup:
            row.setup(home)
        res = _run(row.args, home, row.sigint_after)
        lines = [ln for ln in res.stderr.splitlines() if ln.startswith("polaris:")]
        problems = []
        if res.returncode != row.code:
            problems.append(f"exit {res.returncode}, want {row.code}")
        if "Traceback" in res.stderr:
            problems.append("traceback")
        if row.code != 0 and len(lines) != 1:
            problems.append(f"{len(lines)} polaris: lines")
        if row.needle and not any(row.needle in ln for ln in lines):
            problems.append(f"no line says '{row.needle}'")
        if row.check and not problems:
            why = row.check(home, res)
            if why:
                problems.append(why)
    return {"input": row.what, "exit": res.returncode, "line": lines[0] if lines else "",
            "ok": not problems, "problems": problems}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    rows = [judge(r) for r in ROWS]
    if args.json:
        print(json.dumps(rows, indent=2))
        return
    for r in rows:
        mark = "ok  " if r["ok"] else "FAIL"
        why = "" if r["ok"] else f"  <- {'; '.join(r['problems'])}"  # type: ignore[arg-type]
        print(f"{mark} {r['input']:<40} exit {r['exit']:>3}  {str(r['line'])[:90]}{why}")
    print(f"{sum(bool(r['ok']) for r in rows)} of {len(rows)} rows pass")


if __name__ == "__main__":
    main()
