"""``polaris calibrate-imu``: JSON report, the file it writes and where, figures, errors."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import typer
from typer.testing import CliRunner

from polaris_cli.commands import calibrate_imu as cmd
from polaris_cli.errors import ConfigError, ParameterError
from polaris_cli.imu import ImuCalibration
from polaris_cli.testing import single_command_app

FAST = ["--backend", "fake", "--samples", "300", "--fp-seconds", "3", "--walk-seconds", "3"]


@pytest.fixture(scope="module")
def app() -> typer.Typer:
    return single_command_app(cmd.register)


def _run(app, *args, json_out=True):
    argv = ["calibrate-imu", *args] + (["--json"] if json_out else [])
    res = CliRunner().invoke(app, argv, catch_exceptions=False)
    assert res.exit_code == 0, res.output
    return json.loads(res.stdout) if json_out else res


def test_json_report_and_file(app, tmp_path):
    out = tmp_path / "cal.json"
    r = _run(app, *FAST, "--pushes", "1", "--out", str(out), "--seed", "4")
    for key in ("robot", "backend", "surface", "seed", "version", "stationary", "walk",
                "pushes", "false_positives", "thresholds", "wall_s", "push_records"):
        assert key in r
    assert r["seed"] == 4 and r["backend"] == "fake" and r["out"] == str(out)
    p = r["pushes"]
    assert p["n_total"] == 12 and p["n_test"] == 6
    for k in ("direction_accuracy", "strength_accuracy"):
        assert {"rate", "ci95_low", "ci95_high", "n"} <= set(p[k])
    assert {"median", "p95"} <= set(p["latency_ms"])
    assert r["false_positives"]["count"] == 0
    assert len(r["confusion"] if "confusion" in r else p["confusion"]["matrix"]) == 13
    cal = ImuCalibration.load(out)
    assert cal.walk_template is not None and cal.thresholds.n_pushes == 6
    assert cal.n_samples >= 300


def test_default_out_is_per_surface_and_backend_under_polaris_home(app, tmp_path,
                                                                   monkeypatch):
    monkeypatch.setenv("POLARIS_HOME", str(tmp_path / "ph"))
    r = _run(app, *FAST, "--pushes", "0", "--fp-seconds", "0", "--surface", "turf")
    # FAST is the fake backend: its file sits beside pybullet's, not in its place
    path = tmp_path / "ph" / "polaris" / "imu_calibration.fake.turf.json"
    assert r["out"] == str(path) and path.is_file()
    assert "pushes" not in r  # stationary and walk only
    assert "untrained defaults" in r["thresholds_note"]  # and it says so


def test_no_silent_replacement_and_no_pushes_keeps_fitted_cuts(app, tmp_path, monkeypatch):
    """A quick re-run (no pushes) must not undo a fitted calibration: it refuses to
    replace the file without --force, and with --force it keeps the fitted cuts and a
    backup of the old file."""
    monkeypatch.setenv("POLARIS_HOME", str(tmp_path / "ph"))
    fitted = _run(app, *FAST, "--pushes", "1")
    path = Path(fitted["out"])
    before = path.read_bytes()
    res = CliRunner().invoke(app, ["calibrate-imu", *FAST, "--pushes", "0"])
    assert isinstance(res.exception, ParameterError) and "pass --force" in str(res.exception)
    assert path.read_bytes() == before
    r = _run(app, *FAST, "--pushes", "0", "--force")
    assert r["replaced"]["backup"] == str(path) + ".bak"
    assert Path(r["replaced"]["backup"]).read_bytes() == before
    old, new = ImuCalibration.load(path.with_name(path.name + ".bak")), ImuCalibration.load(path)
    assert new.thresholds.strength_cuts == old.thresholds.strength_cuts
    assert new.thresholds.n_pushes == old.thresholds.n_pushes == 6
    assert "kept from" in r["thresholds_note"]


def test_human_output_and_figures(app, tmp_path):
    res = _run(app, *FAST, "--pushes", "1", "--out", str(tmp_path / "c.json"), "--plot",
               str(tmp_path / "figs"), json_out=False)
    text = res.output
    assert "gravity reads" in text and "direction:" in text and "false positives" in text
    figs = sorted(p.name for p in (tmp_path / "figs").iterdir())
    assert "pushes_polar.png" in figs and len(figs) == 13  # Fig. 3.27 and 3.28-3.39


def test_thresholds_from_another_file(app, tmp_path):
    first = tmp_path / "a.json"
    _run(app, *FAST, "--pushes", "1", "--out", str(first))
    r = _run(app, *FAST, "--pushes", "1", "--out", str(tmp_path / "b.json"), "--thresholds",
             str(first), "--surface", "turf")
    assert r["surface"] == "turf" and r["pushes"]["n_test"] == 12
    assert "given file" in r["pushes"]["split"]
    assert r["thresholds"] == ImuCalibration.load(first).thresholds.to_dict()


@pytest.mark.parametrize("args,err", [
    (["--workers", "0"], ParameterError),
    (["--pushes", "-1"], ParameterError),
    (["--samples", "3"], ParameterError),
    (["--onset-margin", "0.5"], ParameterError),
    (["--thresholds", "/nonexistent/cal.json"], ConfigError),
    (["--push-model", "ball"], ParameterError),
    (["--push-model", "pendulum"], ParameterError),  # the fake backend has no pendulum body
])
def test_user_errors(app, args, err, tmp_path):
    with pytest.raises(err):
        CliRunner().invoke(app, ["calibrate-imu", *FAST, "--out", str(tmp_path / "x.json"),
                                 *args], catch_exceptions=False)


def test_registered_in_the_polaris_command():
    from polaris_cli.cli import app as main_app

    res = CliRunner().invoke(main_app, ["calibrate-imu", "--help"])
    assert res.exit_code == 0 and "--pushes" in res.output and "--plot" in res.output
    assert Path(cmd.__file__).name == "calibrate_imu.py"
