"""Where the toolchain keeps what it learns about a robot: calibrations and policies.

``$POLARIS_HOME`` (default ``~/.polaris``) holds one folder per robot name:
``<home>/<robot>/imu_calibration.json`` and ``<home>/<robot>/policies/<strategy>.json``.
Commands read an explicit ``--calibration`` / ``--policy`` first, then these.
"""

from __future__ import annotations

import os
from pathlib import Path


def polaris_home() -> Path:
    """``$POLARIS_HOME`` or ``~/.polaris``."""
    env = os.environ.get("POLARIS_HOME")
    return Path(env).expanduser() if env else Path.home() / ".polaris"


def robot_dir(robot_name: str) -> Path:
    """The folder of what has been learned about one robot."""
    return polaris_home() / robot_name


def policy_path(robot_name: str, strategy: str) -> Path:
    """Where ``polaris train --strategy <strategy>`` puts its policy by default."""
    return robot_dir(robot_name) / "policies" / f"{strategy}.json"


def cache_dir() -> Path:
    """``<home>/.cache``: files the toolchain derives from others and rebuilds when they
    are missing (URDF copies with resolved mesh paths, :mod:`polaris_cli.urdf`); safe
    to delete at any time.  Hidden, so that no robot's folder can be called the same."""
    return polaris_home() / ".cache"
