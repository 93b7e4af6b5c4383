"""The exception tree.

Every error a *user* can cause derives from :class:`PolarisError`; the CLI turns it into
one line on stderr and exit status 2.  Anything else is a bug and keeps its traceback.
Messages name the thing that is wrong and how to fix it, and list valid choices where
there are some (``choices``), as pink does.
"""

from __future__ import annotations

from collections.abc import Iterable


class PolarisError(Exception):
    """A problem the user can fix (bad file, bad value, missing device)."""

    exit_code = 2

    def __reduce__(self) -> tuple:
        """Pickle as message + attributes, not through ``__init__``: a subclass whose
        constructor takes other arguments (ConfigError's path, key, problem, fix) would
        otherwise fail to unpickle when a worker process raises it, and the parent would
        see a broken process pool instead of the one-line error."""
        return _rebuild, (type(self), self.args, dict(self.__dict__))


def _rebuild(cls: type[PolarisError], args: tuple, state: dict) -> PolarisError:
    """The other half of :meth:`PolarisError.__reduce__`."""
    err = cls.__new__(cls)
    err.args = args
    err.__dict__.update(state)
    return err


def _with_choices(message: str, choices: Iterable[str] | None) -> str:
    if choices is None:
        return message
    names = sorted(choices)
    return f"{message} (choose one of: {', '.join(names) if names else 'none available'})"


class ConfigError(PolarisError):
    """A data file (robot.toml, surface, calibration, policy) is malformed."""

    def __init__(self, path: object, key: str | None, problem: str, fix: str) -> None:
        where = f"{path}" + (f" [{key}]" if key else "")
        super().__init__(f"{where}: {problem}; {fix}")
        self.path, self.key = path, key


class RobotSpecError(ConfigError):
    """robot.toml or its URDF cannot be used."""


class RunInterrupted(PolarisError):
    """Ctrl-C stopped a long run (eval, train) after it saved what finished; exit 130
    like a shell, and the message says how to continue."""

    exit_code = 130


class ParameterError(PolarisError):
    """A value given on the command line or in code is outside what is allowed."""


class UnknownNameError(PolarisError):
    """A name (strategy, backend, robot, surface, ...) that nothing registered."""

    def __init__(self, kind: str, name: str, choices: Iterable[str]) -> None:
        super().__init__(_with_choices(f"unknown {kind} '{name}'", choices))
        self.kind, self.name = kind, name


class PluginError(PolarisError):
    """A plugin registered something twice or broke the registry's rules."""


class KinematicsError(PolarisError):
    """A target the robot cannot reach; raised instead of returning NaN angles."""


class DeviceError(PolarisError):
    """A port, servo or IMU is missing, silent or unsafe."""


class SafetyStop(DeviceError):
    """A watchdog fired; torque has been switched off."""


class PolicyError(ConfigError):
    """A policy or checkpoint file is corrupt, truncated or of the wrong kind."""
