"""``polaris robot reach``: commanded steps land where told; [reach] written loads back."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from polaris_cli.reach import StepJob, reach_toml, replace_reach, run_step
from polaris_cli.robot import load_robot_folder
from polaris_cli.testing import run_cli

ROBOT_DIR = Path(__file__).resolve().parents[1] / "robots" / "polaris"


@pytest.mark.parametrize(("direction", "phase"), [("forward", 0.25), ("left", 0.0)])
def test_a_commanded_step_lands_where_it_was_told(direction: str, phase: float) -> None:
    r = run_step(StepJob("polaris", direction, 0.10, 0.325, phase))
    assert r["landed"] and r["error_m"] < 0.02, r
    axis = 0 if direction == "forward" else 1
    assert r["achieved_m"][axis] == pytest.approx(r["commanded_m"][axis], abs=0.02)


def test_replace_reach_keeps_the_rest_of_the_file() -> None:
    text = (ROBOT_DIR / "robot.toml").read_text()
    block = reach_toml({"step_x_m": [-0.1, 0.125], "step_y_m": [-0.075, 0.075],
                        "step_pace_s": [0.15, 0.5], "swing_speed_m_s": 0.8}, "a test")
    new = replace_reach(text, block)
    assert new.count("[reach]") == 1 and 'source = "a test"' in new
    assert new.count("\n[walk]\n") == 1  # the next table and its comments stay
    old_rest = text[text.index("# The walk the robot does"):]
    assert old_rest in new


def test_reach_written_by_the_command_loads_back(tmp_path: Path) -> None:
    folder = tmp_path / "polaris"
    shutil.copytree(ROBOT_DIR, folder)
    out = run_cli("robot", "reach", "--robot", str(folder), "--lengths", "5,10",
                  "--paces", "325", "--phases", "1", "--write", "--json")
    assert out.returncode == 0, out.stderr
    doc = json.loads(out.stdout)
    spec = load_robot_folder(folder)
    lo, hi = doc["reach"]["step_x_m"]
    assert spec.reach["step_x"] == pytest.approx((lo, hi))
    assert (folder / "robot.toml.bak").read_text() == (ROBOT_DIR / "robot.toml").read_text()
    assert doc["n_steps"] == 4 * 2 + 1


def test_bad_grids_are_refused_with_one_line() -> None:
    out = run_cli("robot", "reach", "--lengths", "5,abc")
    assert out.returncode == 2 and "--lengths '5,abc'" in out.stderr
