"""The ``polaris`` entry point: exit statuses a shell and a user rely on."""

import os
import signal
import subprocess
import sys
import time


def test_ctrl_c_exits_130_with_one_line() -> None:
    """typer (not standalone) returns 130 on Ctrl-C; the entry point must pass it on."""
    proc = subprocess.Popen([sys.executable, "-m", "polaris_cli.cli", "walk", "--backend",
                             "fake", "--seconds", "100000"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)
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


def test_the_suite_does_not_see_the_users_home() -> None:
    from polaris_cli.paths import robot_dir

    home = robot_dir("polaris")
    assert "polaris-test-home-" in str(home)
