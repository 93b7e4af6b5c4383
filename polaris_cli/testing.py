"""Helpers for testing the toolchain and plugins through the real command line.

A plugin author's tests can use them too: ``run_cli`` runs ``polaris`` in a fresh
interpreter, so exit statuses and stderr lines are exactly what a user sees.
"""

from __future__ import annotations

import os
import subprocess
import sys
from collections.abc import Callable, Mapping
from pathlib import Path

import typer


def ctrl_c_as_in_a_terminal() -> None:
    """``preexec_fn`` for a child that a test interrupts: SIGINT back to its default.

    A process started in the background of a non-interactive shell inherits SIGINT
    ignored (POSIX), and Python then installs no KeyboardInterrupt handler, so a test
    run that way would see the Ctrl-C lost, not the command's handling of it."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_DFL)


def run_cli(*args: str, env: Mapping[str, str] | None = None, cwd: Path | None = None,
            timeout: float = 300) -> subprocess.CompletedProcess[str]:
    """``polaris ARGS`` in a subprocess; ``env`` entries are added to the environment."""
    full = {**os.environ, **(env or {})}
    return subprocess.run([sys.executable, "-m", "polaris_cli.cli", *args], env=full,
                          cwd=cwd, capture_output=True, text=True, timeout=timeout)


def single_command_app(register: Callable[[typer.Typer], None]) -> typer.Typer:
    """A typer app with one command module registered, for CliRunner tests.

    A second, empty command keeps the registered one a sub-command (typer would
    otherwise make a lone command the app itself).
    """
    app = typer.Typer()
    register(app)

    @app.command("noop")
    def _noop() -> None:
        pass

    return app
