"""``polaris walk``: JSON report, units, errors, video; the CI walk through the command."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import typer
from typer.testing import CliRunner

from polaris_cli.commands import walk as walk_cmd
from polaris_cli.errors import ParameterError, PolarisError, UnknownNameError
from polaris_cli.testing import single_command_app


@pytest.fixture(scope="module")
def app() -> typer.Typer:
    return single_command_app(walk_cmd.register)


def _json(app, *args):
    res = CliRunner().invoke(app, ["walk", *args, "--json"], catch_exceptions=False)
    assert res.exit_code == 0, res.output
    return json.loads(res.stdout)


def test_fake_backend_json(app):
    out = _json(app, "--backend", "fake", "--seconds", "1", "--step-x", "2")
    assert out["backend"] == "fake" and out["surface"] == "concrete"
    assert out["params"]["step_x"] == pytest.approx(0.02)  # cm on the command line
    for key in ("distance_m", "fell", "torso_tilt_rms_deg", "foot_slip_m", "version"):
        assert key in out


def test_pybullet_walk_reports_progress_and_no_fall(app):
    out = _json(app, "--seconds", "5", "--step-x", "3", "--step-pace", "325", "--seed", "3")
    assert out["backend"] == "pybullet" and out["seed"] == 3
    assert out["params"]["step_pace"] == pytest.approx(0.325)  # ms on the command line
    assert out["fell"] is False
    assert out["forward_m"] > 0.15
    assert 0 <= out["torso_tilt_rms_deg"] < 10
    assert out["foot_slip_m"] >= 0


def test_units_of_angles(app):
    out = _json(app, "--backend", "fake", "--seconds", "0.1", "--hip-pitch", "5",
                "--ankle-pitch", "-3")
    assert out["params"]["hip_pitch"] == pytest.approx(0.0872665, rel=1e-5)
    assert out["params"]["ankle_pitch"] == pytest.approx(-0.0523599, rel=1e-5)


@pytest.mark.parametrize("args,err", [
    (["--step-x", "7"], ParameterError),  # Table 3.4: step-x within +-5 cm
    (["--surface", "lava"], UnknownNameError),
    (["--backend", "warp"], UnknownNameError),
    (["--seconds", "0"], ParameterError),
    (["--backend", "fake", "--video", "x.gif"], ParameterError),
    (["--video", "x.avi"], ParameterError),
])
def test_user_errors_are_polaris_errors(app, args, err):
    with pytest.raises(err):
        CliRunner().invoke(app, ["walk", *args], catch_exceptions=False)
    assert issubclass(err, PolarisError)


def test_video_gif_without_a_display(app, tmp_path: Path):
    f = tmp_path / "walk.gif"
    out = _json(app, "--seconds", "0.4", "--video", str(f))
    assert out["video"] == str(f)
    import imageio.v2 as imageio

    frames = imageio.mimread(f)
    assert len(frames) >= 10  # 25 fps
    assert frames[0].shape[2] >= 3 and frames[0].mean() > 10  # not a black frame


def test_custom_surface_file(app, tmp_path: Path):
    f = tmp_path / "ice.toml"
    f.write_text("[surface]\nname='ice'\nlateral_friction=0.05\n")
    out = _json(app, "--surface", str(f), "--seconds", "1")
    assert out["surface"] == "ice"


def test_simulator_options_go_to_the_backends_that_take_them() -> None:
    with pytest.raises(ParameterError, match="--physics-hz: backend 'fake' has no such option"):
        walk_cmd.run_walk(backend="fake", seconds=0.1, physics_hz=1000.0)
    with pytest.raises(ParameterError, match="--gui: backend 'fake'"):
        walk_cmd.run_walk(backend="fake", seconds=0.1, gui=True)
    pytest.importorskip("mujoco", reason="the mujoco extra is not installed")
    out = walk_cmd.run_walk(backend="mujoco", seconds=0.5, physics_hz=1000.0)
    assert out["backend"] == "mujoco" and not out["fell"]
