"""The ``polaris`` entry point: exit statuses a shell and a user rely on."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from polaris_cli.testing import ctrl_c_as_in_a_terminal


def test_ctrl_c_exits_130_with_one_line() -> None:
    """typer (not standalone) returns 130 on Ctrl-C; the entry point must pass it on."""
    proc = subprocess.Popen([sys.executable, "-m", "polaris_cli.cli", "walk", "--backend",
                             "fake", "--seconds", "100000"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True,
                            preexec_fn=ctrl_c_as_in_a_terminal)
    time.sleep(4.0)  # past the imports, walking
    os.killpg(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert lines[-1] == "polaris: interrupted (Ctrl-C)" and "Traceback" not in err


def test_no_pybullet_banner_on_stderr() -> None:
    """pybullet's C module prints its build time on import; users should not see it."""
    from polaris_cli.testing import run_cli

    out = run_cli("push", "--strategy", "open_loop", "--impulse", "0.5", "--json")
    assert out.returncode == 0, out.stderr
    assert "pybullet build time" not in out.stderr + out.stdout


def test_the_suite_does_not_see_the_users_home(isolated_home: Path) -> None:
    """Every test has its own empty POLARIS_HOME (conftest), and a subprocess inherits it."""
    from polaris_cli.paths import polaris_home, robot_dir

    assert polaris_home() == isolated_home != Path.home() / ".polaris"
    assert robot_dir("polaris") == isolated_home / "polaris"
    assert not any(isolated_home.iterdir())
    child = subprocess.run([sys.executable, "-c", "from polaris_cli.paths import polaris_home; "
                            "print(polaris_home())"], capture_output=True, text=True, check=True)
    assert child.stdout.strip() == str(isolated_home)


def test_a_test_that_sets_its_own_home_gets_it(monkeypatch: pytest.MonkeyPatch,
                                              tmp_path: Path) -> None:
    from polaris_cli.paths import polaris_home

    monkeypatch.setenv("POLARIS_HOME", str(tmp_path / "mine"))
    assert polaris_home() == tmp_path / "mine"
