"""Where calibrations live and which one a command uses: the home folder before the
robot folder, the surface's and the engine's own file first, other backends' skipped."""

from __future__ import annotations

import warnings
from dataclasses import replace
from pathlib import Path
from types import SimpleNamespace

import pytest

from polaris_cli.calibration_files import (
    default_calibration_path,
    find_calibration,
    load_default_calibration,
    resolve_calibration,
    surface_calibration_name,
)
from polaris_cli.errors import ConfigError
from polaris_cli.imu import DetectorThresholds, ImuCalibration


def test_default_path_respects_polaris_home(tmp_path, monkeypatch):
    monkeypatch.setenv("POLARIS_HOME", str(tmp_path / "home"))
    assert default_calibration_path("polaris") == tmp_path / "home" / "polaris" / \
        "imu_calibration.json"
    monkeypatch.delenv("POLARIS_HOME")
    assert default_calibration_path("x") == Path.home() / ".polaris" / "x" / \
        "imu_calibration.json"


def test_load_default_calibration_order(tmp_path, monkeypatch):
    monkeypatch.setenv("POLARIS_HOME", str(tmp_path / "home"))
    folder = tmp_path / "robot"
    folder.mkdir()
    spec = SimpleNamespace(name="bot", root=folder)
    # 4. nothing anywhere: defaults, with a warning
    with pytest.warns(UserWarning, match="calibrate-imu"):
        cal = load_default_calibration(spec)
    assert cal.thresholds.source == "default"
    # 3. the robot folder's shipped file
    shipped = ImuCalibration.identity(DetectorThresholds(onset=0.3, source="shipped"))
    shipped.save(folder / "imu_calibration.json")
    assert load_default_calibration(spec).thresholds.source == "shipped"
    # 2. the user's file wins over the shipped one
    mine = ImuCalibration.identity(DetectorThresholds(onset=0.4, source="home"))
    mine.save(default_calibration_path("bot"))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert load_default_calibration(spec).thresholds.source == "home"
    # 1. an explicit file wins over everything; a missing one is a ConfigError
    other = tmp_path / "other.json"
    ImuCalibration.identity(DetectorThresholds(source="explicit")).save(other)
    assert load_default_calibration(spec, other).thresholds.source == "explicit"
    assert find_calibration(spec, other) == other
    with pytest.raises(ConfigError, match="not found"):
        load_default_calibration(spec, tmp_path / "missing.json")


def test_calibrations_of_another_backend_are_skipped(tmp_path, monkeypatch):
    monkeypatch.setenv("POLARIS_HOME", str(tmp_path / "home"))
    folder = tmp_path / "robot"
    folder.mkdir()
    spec = SimpleNamespace(name="bot", root=folder)
    cal = ImuCalibration.identity(DetectorThresholds(source="pyb"))
    from dataclasses import replace

    replace(cal, device="pybullet:mpu6050").save(folder / "imu_calibration.json")
    assert load_default_calibration(spec, backend="pybullet").thresholds.source == "pyb"
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        assert load_default_calibration(spec, backend="fake").thresholds.source == "default"
    text = " ".join(str(w.message) for w in rec)
    assert "made on the pybullet backend" in text and "on the fake backend" in text
    # explicit files are always used
    assert load_default_calibration(spec, folder / "imu_calibration.json",
                                    backend="fake").thresholds.source == "pyb"


def test_shipped_polaris_calibration_loads(polaris_spec):
    path = Path(polaris_spec.root) / "imu_calibration.json"
    if not path.is_file():
        pytest.skip("robots/polaris/imu_calibration.json not generated yet")
    cal = ImuCalibration.load(path)
    assert cal.walk_template is not None and cal.thresholds.n_pushes > 0
    assert "calibrate-imu" in cal.source


def test_a_calibration_for_the_surface_comes_first(tmp_path, monkeypatch):
    """imu_calibration.<surface>.json beats the generic file in the same folder; the
    user's folder still beats the shipped one."""
    monkeypatch.setenv("POLARIS_HOME", str(tmp_path / "home"))
    folder = tmp_path / "robot"
    folder.mkdir()
    spec = SimpleNamespace(name="bot", root=folder)
    ImuCalibration.identity(DetectorThresholds(source="generic")).save(
        folder / "imu_calibration.json")
    ImuCalibration.identity(DetectorThresholds(source="turf")).save(
        folder / "imu_calibration.turf.json")
    assert load_default_calibration(spec, surface="turf").thresholds.source == "turf"
    assert load_default_calibration(spec, surface="concrete").thresholds.source == "generic"
    assert load_default_calibration(spec).thresholds.source == "generic"
    assert find_calibration(spec, surface="turf") == folder / "imu_calibration.turf.json"
    ImuCalibration.identity(DetectorThresholds(source="home")).save(
        default_calibration_path("bot"))
    assert load_default_calibration(spec, surface="turf").thresholds.source == "home"


def test_a_simulators_own_calibration_sits_beside_pybullets(tmp_path, monkeypatch):
    """imu_calibration.mujoco[.<surface>].json serve MuJoCo; pybullet's plain-named files
    stay pybullet's (a MuJoCo run skips them, made on another backend)."""
    monkeypatch.setenv("POLARIS_HOME", str(tmp_path / "home"))
    folder = tmp_path / "robot"
    folder.mkdir()
    spec = SimpleNamespace(name="bot", root=folder)
    for name, device in (("imu_calibration.json", "pybullet:x"),
                         ("imu_calibration.turf.json", "pybullet:x"),
                         ("imu_calibration.mujoco.json", "mujoco:x"),
                         ("imu_calibration.mujoco.turf.json", "mujoco:x")):
        replace(ImuCalibration.identity(DetectorThresholds(source=name)),
                device=device).save(folder / name)

    def used(backend: str, surface: str) -> str:
        return load_default_calibration(spec, backend=backend, surface=surface).thresholds.source

    assert used("mujoco", "turf") == "imu_calibration.mujoco.turf.json"
    assert used("mujoco", "concrete") == "imu_calibration.mujoco.json"
    assert used("pybullet", "turf") == "imu_calibration.turf.json"
    assert used("pybullet", "concrete") == "imu_calibration.json"
    assert surface_calibration_name("turf", "mujoco") == "imu_calibration.mujoco.turf.json"
    assert surface_calibration_name("turf", "serial") == "imu_calibration.turf.json"
    assert surface_calibration_name(None, "mujoco") == "imu_calibration.mujoco.json"


def test_polaris_ships_a_calibration_per_engine_and_surface(polaris_spec):
    """pybullet's and MuJoCo's walks differ: each engine finds its own file."""
    for backend, surface, name in (("pybullet", "concrete", "imu_calibration.json"),
                                   ("pybullet", "turf", "imu_calibration.turf.json"),
                                   ("mujoco", "concrete", "imu_calibration.mujoco.json"),
                                   ("mujoco", "turf", "imu_calibration.mujoco.turf.json")):
        with warnings.catch_warnings():
            warnings.simplefilter("error")  # no file made on another backend is passed over
            cal, path = resolve_calibration(polaris_spec, backend=backend, surface=surface)
        assert path is not None and path.name == name
        assert cal.device.startswith(f"{backend}:")
