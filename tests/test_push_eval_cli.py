"""`polaris push` and `polaris eval` as a user runs them (fake backend: fast)."""

import json
import subprocess
from pathlib import Path

import pytest

from polaris_cli.testing import run_cli


def _polaris(*args: str) -> subprocess.CompletedProcess[str]:
    return run_cli(*args)


@pytest.mark.parametrize(("args", "needle"), [
    (["push", "--dist", "-5"], "--dist -5"),
    (["push", "--strategy", "nope"], "unknown strategy 'nope'"),
    (["push", "--surface", "ice"], "unknown surface 'ice'"),
    (["push", "--dir", "up"], "up"),
    (["push", "--phase", "1.5"], "--phase"),
    (["eval", "--strategy", "cmp,nope", "--pushes", "1"], "unknown strategy 'nope'"),
    (["eval", "--surface", "concrete,ice", "--pushes", "1"], "unknown surface 'ice'"),
    (["eval", "--pushes", "0", "--strategy", "cmp"], "--pushes 0"),
    (["push", "--gait", "closed"], "unknown gait mode 'closed' (choose one of: feedback"),
    (["eval", "--gait", "closed", "--pushes", "1"], "unknown gait mode 'closed'"),
])
def test_bad_values_exit_2_with_one_line(args: list[str], needle: str) -> None:
    out = _polaris(*args)
    assert out.returncode == 2, out.stderr
    lines = [ln for ln in out.stderr.splitlines() if ln.startswith("polaris: error")]
    assert len(lines) == 1 and needle in lines[0]
    assert "Traceback" not in out.stderr


def test_push_json_on_fake_backend() -> None:
    out = _polaris("push", "--dir", "back", "--dist", "30", "--backend", "fake", "--json")
    assert out.returncode == 0, out.stderr
    doc = json.loads(out.stdout)
    assert doc["push"]["force_n"] == pytest.approx(16.0, abs=0.1)
    assert doc["backend"] == "fake" and doc["model"].startswith("reduced-order")
    assert doc["timeline"][0]["t"] <= doc["timeline"][-1]["t"]


def test_eval_writes_tables_csv_and_figures(tmp_path: Path) -> None:
    out = _polaris("eval", "--backend", "fake", "--strategy", "open_loop,cmp", "--surface",
                   "concrete", "--pushes", "2", "--workers", "2", "--seed", "5", "--out",
                   str(tmp_path), "--json")
    assert out.returncode == 0, out.stderr
    doc = json.loads(out.stdout)
    prov = doc["provenance"]
    assert prov["seed"] == 5 and prov["backend"] == "fake" and prov["robot"] == "polaris"
    assert prov["n_trials"] == 2 * 12 * 2
    tables = {t["strategy"]: t for t in doc["tables"]}
    cells = tables["cmp"]["cells"]
    assert set(cells) == {"front", "back", "left", "right"}
    assert all(set(row) == {"30cm", "40cm", "50cm"} for row in cells.values())
    assert all(c["n"] == 2 for row in cells.values() for c in row.values())
    overall = tables["cmp"]["overall"]
    assert overall["ci95_low"] <= overall["rate"] <= overall["ci95_high"]
    assert (tmp_path / "eval.csv").read_text().count("\n") == 49
    assert (tmp_path / "comparison.png").stat().st_size > 0
    assert (tmp_path / "bars_cmp_concrete.png").exists()


def test_eval_results_do_not_depend_on_workers(tmp_path: Path) -> None:
    docs = []
    for w in ("1", "2"):
        out = _polaris("eval", "--backend", "fake", "--strategy", "cmp", "--surface", "turf",
                       "--pushes", "1", "--workers", w, "--out", str(tmp_path / w), "--json")
        assert out.returncode == 0, out.stderr
        docs.append(json.loads(out.stdout)["tables"])
    assert docs[0] == docs[1]


def test_eval_sweep_on_fake(tmp_path: Path) -> None:
    out = _polaris("eval", "--backend", "fake", "--strategy", "open_loop", "--surface",
                   "concrete", "--sweep", "--impulses", "0.5:12:6", "--pushes", "2",
                   "--workers", "2", "--out", str(tmp_path), "--json")
    assert out.returncode == 0, out.stderr
    doc = json.loads(out.stdout)
    (sweep,) = doc["sweeps"]
    assert {c["direction"] for c in sweep["curves"]} == {"front", "back", "left", "right"}
    assert "J1" in doc["bounds"]["front"]
    assert (tmp_path / "sweep_concrete_front.png").exists()


def test_harder_protocol_flags_are_recorded(tmp_path: Path) -> None:
    out = _polaris("eval", "--backend", "fake", "--strategy", "open_loop", "--surface",
                   "concrete", "--pushes", "1", "--any-angle", "--random-phase",
                   "--latency-ms", "15", "--randomize-world", "--workers", "1", "--out",
                   str(tmp_path), "--json")
    assert out.returncode == 0, out.stderr
    prov = json.loads(out.stdout)["provenance"]
    assert prov["any_angle"] and prov["random_phase"]
    assert prov["options"] == {"detector": "accel", "latency_ms": 15.0, "world": "random"}
    rows = (tmp_path / "eval.csv").read_text().splitlines()
    header = rows[0].split(",")
    friction = [float(r.split(",")[header.index("world_friction")]) for r in rows[1:]]
    assert all(0.5 <= f <= 1.25 for f in friction) and len(set(friction)) > 1
    angles = [float(r.split(",")[header.index("angle_deg")]) for r in rows[1:]]
    assert len(set(angles)) == len(angles)  # drawn on the circle, not the four sides
