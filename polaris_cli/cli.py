"""The ``polaris`` command: thin typer commands that parse, call the library, render.

Each command lives in ``polaris_cli/commands/<name>.py`` and exposes
``register(app)``; plugins then add theirs through the ``polaris_register_commands``
hook (``polaris tune-cmp`` is the cmp plugin's).  This module only wires them and turns
user errors into one line on stderr and exit status 2.
"""

from __future__ import annotations

import importlib
import sys

import typer

from polaris_cli import __version__
from polaris_cli.errors import PolarisError, RunInterrupted
from polaris_cli.plugins import register_commands

#: the core's command modules, in the order ``polaris --help`` lists them (plugins'
#: commands follow)
COMMAND_MODULES = [
    "push",
    "eval",
    "walk",
    "calibrate_imu",
    "train",
    "bounds",
    "robot",
    "servo",
    "serve_sim",
    "plugins",
]

app = typer.Typer(
    name="polaris",
    help="Push recovery and active balancing for inexpensive humanoid robots.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


def _version(value: bool) -> None:
    if value:
        typer.echo(f"polaris {__version__}")
        raise typer.Exit()


@app.callback()
def _main(
    version: bool = typer.Option(
        False, "--version", callback=_version, is_eager=True, help="Print the version."
    ),
) -> None:
    """Push recovery and active balancing for inexpensive humanoid robots."""


for _name in COMMAND_MODULES:
    importlib.import_module(f"polaris_cli.commands.{_name}").register(app)
register_commands(app)


def main() -> None:
    """Entry point: user errors become one line and exit 2, never a traceback."""
    try:
        # typer, not standalone, *returns* the code of an Exit and turns Ctrl-C into 130
        rc = app(standalone_mode=False)
        if isinstance(rc, int) and not isinstance(rc, bool) and rc:
            if rc == 130:
                print("polaris: interrupted (Ctrl-C)", file=sys.stderr)
            sys.exit(rc)
    except RunInterrupted as exc:
        print(f"polaris: {exc}", file=sys.stderr)
        sys.exit(exc.exit_code)
    except PolarisError as exc:
        print(f"polaris: error: {exc}", file=sys.stderr)
        sys.exit(exc.exit_code)
    except typer.Exit as exc:
        sys.exit(exc.exit_code)
    except typer.Abort:
        print("polaris: aborted", file=sys.stderr)
        sys.exit(130)
    except KeyboardInterrupt:
        print("polaris: interrupted", file=sys.stderr)
        sys.exit(130)
    except Exception as exc:  # usage errors (click's, vendored by typer) carry their code
        if callable(getattr(exc, "format_message", None)) and isinstance(
                getattr(exc, "exit_code", None), int):
            ctx = getattr(exc, "ctx", None)
            where = f" (see `{ctx.command_path} --help`)" if ctx is not None else ""
            print(f"polaris: error: {exc.format_message()}{where}", file=sys.stderr)
            sys.exit(exc.exit_code)
        raise


if __name__ == "__main__":
    main()
