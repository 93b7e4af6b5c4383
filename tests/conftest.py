"""Shared fixtures: the Polaris spec and its Pinocchio model are built once per session."""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

import pytest

from polaris_cli.kinematics import Kinematics
from polaris_cli.robot import RobotSpec, load_robot

ROBOTS = Path(__file__).resolve().parents[1] / "robots"

# Tests never read or write the user's calibrations and policies (paths.polaris_home
# reads POLARIS_HOME).  This session-wide empty home covers collection and session- or
# module-scoped fixtures, which pytest sets up before the per-test one below.
_HOME = tempfile.TemporaryDirectory(prefix="polaris-test-home-")
os.environ["POLARIS_HOME"] = _HOME.name


@pytest.fixture(autouse=True)
def isolated_home(tmp_path_factory: pytest.TempPathFactory,
                  monkeypatch: pytest.MonkeyPatch) -> Path:
    """An empty POLARIS_HOME of its own for every test, so that no test reads the
    user's files or what an earlier test wrote (subprocesses inherit it).  A test that
    wants another home sets it itself (``monkeypatch.setenv``, ``run_cli(env=...)``):
    that runs after this fixture and wins."""
    home = tmp_path_factory.mktemp("polaris-home")
    monkeypatch.setenv("POLARIS_HOME", str(home))
    return home


@pytest.fixture(scope="session")
def polaris_dir() -> Path:
    """The committed robots/polaris folder (read it, never write to it)."""
    return ROBOTS / "polaris"


@pytest.fixture(scope="session")
def polaris_spec(polaris_dir: Path) -> RobotSpec:
    return load_robot(polaris_dir)


@pytest.fixture(scope="session")
def polaris_kin(polaris_spec: RobotSpec) -> Kinematics:
    return Kinematics(polaris_spec)


@pytest.fixture
def robot_copy(tmp_path: Path, polaris_dir: Path) -> Path:
    """A writable copy of robots/polaris (URDF and robot.toml) to break on purpose."""
    dst = tmp_path / "robot"
    dst.mkdir()
    for name in ("robot.toml", "polaris.urdf"):
        shutil.copy(polaris_dir / name, dst / name)
    return dst


#: test folders whose devices are emulated on pseudo-terminals and answer against the
#: wall clock (servo reply timeouts of a few ms): they run one at a time, after the
#: parallel suite (`python -m pytest -m realtime -n 0`), where a neighbour test cannot
#: starve the emulator (a 128 ms stall under pytest-xdist tripped a servo timeout)
REALTIME_DIRS = ("backends/serial", "emulated")


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    root = Path(__file__).parent
    dirs = [root / d for d in REALTIME_DIRS]
    for item in items:
        path = Path(str(item.fspath))
        if any(d in path.parents for d in dirs) and not (
                item.get_closest_marker("e2e") or item.get_closest_marker("slow")):
            item.add_marker(pytest.mark.realtime)
