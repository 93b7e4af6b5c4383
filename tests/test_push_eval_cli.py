"""`polaris push` and `polaris eval` as a user runs them (fake backend: fast)."""

import gzip
import json
import subprocess
from pathlib import Path

import pytest

from polaris_cli.testing import ctrl_c_as_in_a_terminal, run_cli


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
    (["push", "--seed", "-1"], "'--seed': Input should be greater than or equal to 0"),
    (["eval", "--seed", "-1"], "'--seed'"),
    (["walk", "--seed", "-1"], "'--seed'"),
    (["calibrate-imu", "--seed", "-1"], "'--seed'"),
    (["push", "--dir", "400"], "give an angle in (-360, 360)"),
    (["push", "--impulse", "1e9"], "--impulse 1e+09 N·s: give 0 to 20.7 N·s"),
    (["push", "--dv", "4"], "--dv 4 m/s: give 0 to 20.7 N·s"),
    (["eval", "--sweep", "--impulses", "1:5:0"], "N = 0 levels; give N >= 1"),
    (["eval", "--sweep", "--dvs", "0.1,9"], "--dvs 9 m/s"),
    (["push", "--no-such-flag"], "No such option: --no-such-flag"),
    (["push", "--trigger", "soon"], "unknown --trigger 'soon' (choose one of: auto, classified"),
    (["eval", "--trigger", "soon"], "unknown --trigger 'soon'"),
    (["push", "--push-model", "ball"], "--push-model ball: use force or pendulum"),
    (["eval", "--push-model", "ball"], "--push-model ball: use force or pendulum"),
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
                   "concrete", "--pushes", "1", "--any-angle", "--phase", "random",
                   "--latency-ms", "15", "--randomize-world", "--workers", "1", "--out",
                   str(tmp_path), "--json")
    assert out.returncode == 0, out.stderr
    prov = json.loads(out.stdout)["provenance"]
    assert prov["any_angle"] and prov["phase"] == "random"
    assert prov["options"] == {"detector": "accel", "latency_ms": 15.0, "world": "random"}
    rows = (tmp_path / "eval.csv").read_text().splitlines()
    header = rows[0].split(",")
    friction = [float(r.split(",")[header.index("world_friction")]) for r in rows[1:]]
    assert all(0.5 <= f <= 1.25 for f in friction) and len(set(friction)) > 1
    angles = [float(r.split(",")[header.index("angle_deg")]) for r in rows[1:]]
    assert len(set(angles)) == len(angles)  # drawn on the circle, not the four sides


def test_imu_unit_trial_is_recorded_and_a_bad_one_refused(tmp_path: Path) -> None:
    out = _polaris("eval", "--backend", "fake", "--strategy", "open_loop", "--surface",
                   "concrete", "--pushes", "1", "--imu-unit", "trial", "--workers", "1",
                   "--out", str(tmp_path / "a"), "--json")
    assert out.returncode == 0, out.stderr
    assert json.loads(out.stdout)["provenance"]["options"]["imu_unit"] == "trial"
    bad = _polaris("eval", "--backend", "fake", "--strategy", "open_loop", "--pushes", "1",
                   "--imu-unit", "mine", "--out", str(tmp_path / "b"))
    assert bad.returncode == 2
    assert bad.stderr.strip().splitlines()[-1].endswith("give one of robot, trial")
    assert not (tmp_path / "b").exists()
    real = _polaris("eval", "--backend", "serial", "--port", "/dev/null", "--imu-unit",
                    "trial", "--strategy", "open_loop", "--pushes", "1", "--out",
                    str(tmp_path / "c"))
    assert real.returncode == 2 and "the robot's own IMU is read" in real.stderr
    assert not (tmp_path / "c").exists()


def _eval(out: Path, *extra: str) -> subprocess.CompletedProcess[str]:
    return _polaris("eval", "--backend", "fake", "--strategy", "open_loop,cmp", "--surface",
                    "concrete", "--pushes", "2", "--seed", "9", "--out", str(out), "--json",
                    *extra)


def _records(path: Path) -> list[dict]:
    return [json.loads(line) for line in path.read_text().splitlines()]


def test_records_carry_every_push_and_recompute_the_tables(tmp_path: Path) -> None:
    from polaris_cli.experiment import load_records, tabulate

    out = _eval(tmp_path, "--workers", "2")
    assert out.returncode == 0, out.stderr
    doc = json.loads(out.stdout)
    recs = _records(tmp_path / "eval.jsonl")
    assert len(recs) == 48 and [r["index"] for r in recs] == list(range(48))
    phases = {r["spec"]["push_phase"] for r in recs if r["spec"]["strategy"] == "cmp"}
    assert len(phases) == 24  # every push at its own phase, by default
    assert all(abs(r["spec"]["release_offset_m"]) <= 0.01 for r in recs)
    assert all(abs(r["spec"]["push_height_m"]) <= 0.02 for r in recs)
    one = recs[0]
    for key in ("detected", "detect_latency", "plan", "success", "fell_at", "impulse_ns",
                "dv_m_s", "cp_offset_m", "replay"):
        assert key in one
    assert one["dv_m_s"] == pytest.approx(one["impulse_ns"] / doc["provenance"]["robot_mass_kg"])
    loaded = load_records(tmp_path / "eval.jsonl")
    assert [t.to_dict() for t in tabulate(loaded.values())] == doc["tables"]
    # results/ ships records gzipped; they load (and replay) as they are
    gz = tmp_path / "eval.jsonl.gz"
    gz.write_bytes(gzip.compress((tmp_path / "eval.jsonl").read_bytes()))
    assert load_records(gz) == loaded
    # the same pushes for both strategies: paired
    (pair,) = doc["paired"]
    assert pair["n_pairs"] == 24
    assert pair["both"] + pair["a_only"] + pair["b_only"] + pair["neither"] == 24


def test_phase_fixed_is_the_thesis_moment(tmp_path: Path) -> None:
    out = _eval(tmp_path, "--workers", "1", "--phase", "fixed")
    assert out.returncode == 0, out.stderr
    recs = _records(tmp_path / "eval.jsonl")
    assert {r["spec"]["push_phase"] for r in recs} == {None}
    assert {r["spec"]["push_height_m"] for r in recs} == {0.0}
    bad = _eval(tmp_path, "--phase", "sometimes")
    assert bad.returncode == 2 and "unknown push phase mode 'sometimes'" in bad.stderr


def test_a_record_replays_to_the_same_outcome(tmp_path: Path) -> None:
    out = _eval(tmp_path, "--workers", "2")
    assert out.returncode == 0, out.stderr
    recs = _records(tmp_path / "eval.jsonl")
    picks = [next(r for r in recs if r["success"]), next(r for r in recs if not r["success"])]
    for rec in picks:
        ref = rec["replay"].removeprefix("polaris push --replay ")
        rerun = _polaris("push", "--replay", ref, "--json")
        assert rerun.returncode == 0, rerun.stderr
        doc = json.loads(rerun.stdout)
        assert doc["replay"]["same_outcome"]
        assert doc["success"] == rec["success"] and doc["fell_after_s"] == rec["fell_at"]
        assert doc["detect_latency_s"] == rec["detect_latency"]


@pytest.mark.parametrize(("ref", "needle"), [
    ("nofile.jsonl:3", "nofile.jsonl: cannot read it"),
    ("eval.jsonl", "write FILE.jsonl:INDEX"),
    ("eval.jsonl:999", "has no record 999"),
])
def test_bad_replay_exits_2(tmp_path: Path, ref: str, needle: str) -> None:
    (tmp_path / "eval.jsonl").write_text("")
    out = run_cli("push", "--replay", ref, cwd=tmp_path)
    assert out.returncode == 2 and needle in out.stderr, out.stderr
    (tmp_path / "eval.jsonl").write_text("{not json\n")
    broken = run_cli("push", "--replay", "eval.jsonl:0", cwd=tmp_path)
    assert broken.returncode == 2 and "[line 1]: not a trial record" in broken.stderr
    (tmp_path / "eval.jsonl").write_bytes(b"\xff\xfe\x00")
    binary = run_cli("push", "--replay", "eval.jsonl:0", cwd=tmp_path)
    assert binary.returncode == 2 and "not text records" in binary.stderr, binary.stderr


def test_ctrl_c_keeps_a_valid_partial_result_and_resume_completes_it(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
        capsys: pytest.CaptureFixture[str]) -> None:
    """Ctrl-C arrives as KeyboardInterrupt inside the 20th trial (in-process, one worker);
    the partial files are valid, and --resume ends with what one uninterrupted run gives."""
    import polaris_cli.commands.eval as trial  # eval's run_trial, where it is looked up
    from polaris_cli.cli import main

    whole = _eval(tmp_path / "whole", "--workers", "2")
    assert whole.returncode == 0, whole.stderr
    real = trial.run_trial
    calls = {"n": 0}

    def interrupted(spec, *a, **k):  # noqa: ANN001, ANN002, ANN003, ANN202
        calls["n"] += 1
        if calls["n"] == 20:
            raise KeyboardInterrupt
        return real(spec, *a, **k)

    args = ["polaris", "eval", "--backend", "fake", "--strategy", "open_loop,cmp", "--surface",
            "concrete", "--pushes", "2", "--seed", "9", "--out", str(tmp_path / "cut"),
            "--workers", "1", "--json"]
    monkeypatch.setattr(trial, "run_trial", interrupted)
    monkeypatch.setattr("sys.argv", args)
    with pytest.raises(SystemExit) as stop:
        main()
    assert stop.value.code == 130
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.startswith("polaris:")]
    assert lines == [lines[0]] and "interrupted after 19 of 48 pushes" in lines[0]
    part = json.loads((tmp_path / "cut" / "eval.json").read_text())
    assert part["provenance"]["partial"] and part["provenance"]["n_trials"] == 19
    assert len(_records(tmp_path / "cut" / "eval.jsonl")) == 19
    monkeypatch.setattr(trial, "run_trial", real)
    done = _eval(tmp_path / "cut", "--workers", "2", "--resume")
    assert done.returncode == 0, done.stderr
    doc, ref = json.loads(done.stdout), json.loads(whole.stdout)
    assert doc["provenance"]["resumed"] == 19 and not doc["provenance"]["partial"]
    assert doc["tables"] == ref["tables"] and doc["paired"] == ref["paired"]
    strip = [{k: v for k, v in r.items() if k != "replay"}
             for r in _records(tmp_path / "cut" / "eval.jsonl")]
    assert strip == [{k: v for k, v in r.items() if k != "replay"}
                     for r in _records(tmp_path / "whole" / "eval.jsonl")]


def test_resume_refuses_another_evaluation(tmp_path: Path) -> None:
    assert _eval(tmp_path, "--workers", "1").returncode == 0
    other = _polaris("eval", "--backend", "fake", "--strategy", "open_loop,cmp", "--surface",
                     "concrete", "--pushes", "2", "--seed", "10", "--out", str(tmp_path),
                     "--resume")
    assert other.returncode == 2 and "holds a different evaluation" in other.stderr
    none = _eval(tmp_path / "empty", "--resume")
    assert none.returncode == 2 and "no " in none.stderr and "to resume from" in none.stderr


def test_sigint_to_a_pooled_eval_exits_130_with_one_line(tmp_path: Path) -> None:
    """A real SIGINT to the whole process group, as a terminal sends it, mid-eval."""
    import os
    import signal
    import sys
    import time

    children = Path("/proc/self/task")
    if not children.exists():
        pytest.skip("needs Linux /proc to see the worker processes")
    proc = subprocess.Popen(
        [sys.executable, "-m", "polaris_cli.cli", "eval", "--backend", "fake", "--strategy",
         "open_loop,cmp", "--surface", "concrete", "--pushes", "20", "--workers", "2",
         "--out", str(tmp_path), "--json"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
        text=True, start_new_session=True, preexec_fn=ctrl_c_as_in_a_terminal)
    kids = Path(f"/proc/{proc.pid}/task/{proc.pid}/children")
    t0 = time.monotonic()
    while time.monotonic() - t0 < 60 and not (kids.exists() and kids.read_text().split()):
        time.sleep(0.1)
    time.sleep(1.5)  # workers started: let some pushes finish
    os.killpg(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "Traceback" not in err
    lines = [ln for ln in err.splitlines() if ln.startswith("polaris:")]
    assert len(lines) == 1 and lines[0].startswith("polaris: interrupted after"), err
    part = json.loads((tmp_path / "eval.json").read_text())
    assert part["provenance"]["partial"]
    # how many finished depends on the machine's load; the records agree with the summary
    assert part["provenance"]["n_trials"] < part["provenance"]["n_planned"] == 480
    assert len(_records(tmp_path / "eval.jsonl")) == part["provenance"]["n_trials"]


def test_push_sizes_as_velocity_change(tmp_path: Path) -> None:
    from polaris_cli.bounds import robot_bounds
    from polaris_cli.robot import load_robot

    b = robot_bounds(load_robot("polaris"))
    out = _polaris("push", "--backend", "fake", "--dv", "0.3", "--json")
    assert out.returncode == 0, out.stderr
    assert json.loads(out.stdout)["push"]["impulse_ns"] == pytest.approx(0.3 * b.mass)
    both = _polaris("push", "--backend", "fake", "--dv", "0.3", "--impulse", "2")
    assert both.returncode == 2 and "give one" in both.stderr
    sw = _polaris("eval", "--backend", "fake", "--strategy", "open_loop", "--surface",
                  "concrete", "--sweep", "--dvs", "0.1,0.4", "--pushes", "1", "--workers", "1",
                  "--out", str(tmp_path), "--json")
    assert sw.returncode == 0, sw.stderr
    (curves,) = json.loads(sw.stdout)["sweeps"]
    sizes = curves["curves"][0]["sizes"]
    assert [s["dv_m_s"] for s in sizes] == pytest.approx([0.1, 0.4])
    assert sizes[0]["cp_offset_m"] == pytest.approx(0.1 / b.omega)
    grid = _eval(tmp_path / "grid", "--workers", "1")
    sizes = json.loads(grid.stdout)["push_sizes"]
    assert set(sizes) == {"30cm", "40cm", "50cm"}
    assert sizes["40cm"]["impulse_ns"] == pytest.approx(2.14, abs=0.01)  # Table 3.5: 21 N
    assert sizes["40cm"]["dv_m_s"] == pytest.approx(2.14 / b.mass, abs=0.002)
    no_sweep = _polaris("eval", "--backend", "fake", "--dvs", "0.1", "--pushes", "1")
    assert no_sweep.returncode == 2 and "add --sweep" in no_sweep.stderr


def test_a_pybullet_record_replays_to_the_same_outcome(tmp_path: Path) -> None:
    """The embedded backend, a reacting strategy, an operator's push: record, re-run."""
    from polaris_cli.experiment import TrialSpec as Spec
    from polaris_cli.experiment import operator_release, write_results
    from polaris_cli.trial import run_trial

    ph, off, h = operator_release(12, True)
    spec = Spec("dcm_step", direction="right", distance_m=0.5, seed=12, push_phase=ph,
                release_offset_m=off, push_height_m=h, options=(("detector", "accel"),))
    res = run_trial(spec)
    write_results(tmp_path, "eval", [res], {})
    rerun = _polaris("push", "--replay", f"{tmp_path / 'eval.jsonl'}:0", "--json")
    assert rerun.returncode == 0, rerun.stderr
    doc = json.loads(rerun.stdout)
    assert doc["replay"]["same_outcome"] and doc["success"] == res.success
    assert doc["detect_latency_s"] == res.detect_latency and doc["plan"] == list(res.plan)
    assert doc["calibration"] == res.calibration is not None
