"""polaris train: resume == uninterrupted, workers do not change results, policy files
are JSON (no pickle) and bad ones exit 2 with one line; fake backend, tiny budgets."""

from __future__ import annotations

import json
import subprocess
from dataclasses import replace
from pathlib import Path

import pytest

from polaris_cli.errors import ConfigError, KinematicsError, ParameterError, PolicyError
from polaris_cli.executor import make_executor
from polaris_cli.qlearning import POLICY_FORMAT, load_policy
from polaris_cli.testing import run_cli
from polaris_cli.training import Trainer, TrainingInterrupted, presets


def _cfg(strategy: str = "rl", budget: int = 60, **kw):
    c = replace(presets()["fast"], strategy=strategy, backend="fake", budget=budget, seed=5,
                **{"surfaces": ("concrete",), "batch": 2, **kw})
    if strategy == "drl":
        c = replace(c, net={**c.net, "epochs": 20}, drl_iterations=300)
    return c


def _policy(path: Path) -> dict:
    doc = json.loads(path.read_text())
    doc.pop("training")  # wall time differs between runs
    return doc


@pytest.mark.parametrize("strategy", ["rl", "drl"])
def test_resume_equals_uninterrupted(tmp_path: Path, strategy: str) -> None:
    cfg = _cfg(strategy, budget=54 if strategy == "rl" else 80)
    a = Trainer(cfg, tmp_path / "a")
    a.run(make_executor(1))
    b = Trainer(cfg, tmp_path / "b")
    with pytest.raises(TrainingInterrupted, match="--resume"):
        b.run(make_executor(1), stop_after_rounds=2)
    assert (tmp_path / "b" / f"{strategy}.ckpt.json").exists()
    assert not (tmp_path / "b" / f"{strategy}.json").exists() or strategy == "rl"
    c = Trainer.resume(cfg, tmp_path / "b")
    assert c.state["round"] == 2
    c.run(make_executor(1))
    assert _policy(tmp_path / "a" / f"{strategy}.json") == \
        _policy(tmp_path / "b" / f"{strategy}.json")
    assert _policy(tmp_path / "a" / "rl.json") == _policy(tmp_path / "b" / "rl.json")


def test_per_surface_resume_equals_uninterrupted(tmp_path: Path) -> None:
    cfg = _cfg("rl", budget=72, surfaces=("concrete", "turf"))  # 24 models, two rounds
    a = Trainer(cfg, tmp_path / "a")
    a.run(make_executor(1))
    b = Trainer(cfg, tmp_path / "b")
    with pytest.raises(TrainingInterrupted):
        b.run(make_executor(1), stop_after_rounds=1)
    Trainer.resume(cfg, tmp_path / "b").run(make_executor(1))
    assert _policy(tmp_path / "a" / "rl.json") == _policy(tmp_path / "b" / "rl.json")


def test_per_surface_models_train_on_their_own_ground(tmp_path: Path) -> None:
    cfg = _cfg("rl", budget=48, surfaces=("concrete", "turf"))  # 24 models, 2 pushes each
    t = Trainer(cfg, tmp_path)
    assert len(t.keys) == 24 and t.keys[0] == "concrete/front-light"
    for key in ("concrete/back-strong", "turf/back-strong", "turf/left-light"):
        for it in range(6):  # the surface draw would pick either; the model's wins
            spec = t.item(key, 0, it, t.grid.nominal, t.grid.nominal)[0]
            assert spec.surface == key.split("/")[0]
            assert spec.direction == key.split("/")[1].split("-")[0]
    res = t.run(make_executor(1))
    assert res["provenance"]["config"]["surfaces"] == ["concrete", "turf"]
    assert res["provenance"]["config"]["per_surface"] and res["provenance"]["polaris"]
    pol = load_policy(tmp_path / "rl.json", "rl")
    assert set(pol.by_surface) == {"concrete", "turf"}
    assert all(len(v) == 12 for v in pol.by_surface.values())
    assert pol.plans_for("carpet") is pol.plans  # another ground: the general table
    assert pol.plans_for("turf") is pol.by_surface["turf"]
    doc = json.loads((tmp_path / "rl.json").read_text())
    assert doc["plans"] == doc["surfaces"]["concrete"]  # general = the first surface's
    one = Trainer(replace(cfg, per_surface=False), tmp_path / "one")
    assert len(one.keys) == 12 and "/" not in one.keys[0]


def test_workers_change_speed_not_results(tmp_path: Path) -> None:
    cfg = _cfg("rl", budget=36)
    Trainer(cfg, tmp_path / "w1").run(make_executor(1))
    with make_executor(2) as ex:
        Trainer(cfg, tmp_path / "w2").run(ex)
    assert _policy(tmp_path / "w1" / "rl.json") == _policy(tmp_path / "w2" / "rl.json")


def test_resume_refuses_other_settings(tmp_path: Path) -> None:
    cfg = _cfg("rl", budget=30)
    Trainer(cfg, tmp_path).run(make_executor(1))
    with pytest.raises(PolicyError, match="budget"):
        Trainer.resume(replace(cfg, budget=31), tmp_path)


def test_policy_files_are_json_not_pickle(tmp_path: Path) -> None:
    # 120 pushes: enough that some models see both outcomes (80 left every model one
    # class on this seed once the CMP warm start changed)
    Trainer(_cfg("drl", budget=120), tmp_path).run(make_executor(1))
    for name in ("rl.json", "drl.json", "drl.ckpt.json"):
        raw = (tmp_path / name).read_bytes()
        assert not raw.startswith(b"\x80"), name  # pickle protocol 2+ header
        json.loads(raw)  # the whole file is one JSON document
    pol = load_policy(tmp_path / "drl.json", "drl")
    assert pol.doc["format"] == POLICY_FORMAT and len(pol.plans) == 12
    doc = json.loads((tmp_path / "drl.json").read_text())
    nets = list(doc["net"].values())
    assert any("weights" in e for e in nets)
    for e in nets:
        if "weights" in e:
            layers = e["weights"]["layers"]
            assert len(layers) == 21 and len(layers[0]["w"][0]) == 9  # 20 hidden + output
        else:  # a constant only where every training label was one class
            assert e["train_pos"] in (0, e["n_train"]) and e["constant"] in (0.0, 1.0)


def _cli(*args: str, home: Path) -> subprocess.CompletedProcess:
    return run_cli(*args, env={"POLARIS_HOME": str(home)})


@pytest.fixture(scope="module")
def trained(tmp_path_factory) -> Path:
    home = tmp_path_factory.mktemp("home")
    r = _cli("train", "--strategy", "rl", "--backend", "fake", "--budget", "30",
             "--workers", "1", "--surface", "concrete", "--json", home=home)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert Path(out["files"]["rl"]) == home / "polaris" / "policies" / "rl.json"
    return home


def test_push_and_eval_use_the_last_trained_policy(trained: Path) -> None:
    r = _cli("push", "--strategy", "rl", "--backend", "fake", "--dir", "left", "--json",
             home=trained)
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["plan"], "the learned plan was applied"


def test_the_declared_surface_picks_its_table(tmp_path: Path) -> None:
    from polaris_cli.robot import load_robot
    from polaris_cli.types import Direction, PushEvent, State, Strength
    from polaris_plugins.stepout_rl.learned import LearnedStep

    path = _two_surface_policy(tmp_path)
    doc = json.loads(path.read_text())
    robot = load_robot("polaris")
    ev = PushEvent(0.7, State("push", Direction.FRONT, Strength.LIGHT), 1.0, 0.0)
    firsts = {}
    for surface in ("concrete", "turf", "carpet"):
        s = LearnedStep(str(path))
        s.set_surface(surface)
        s.reset(robot)
        firsts[surface] = s.react(ev, None).steps[0].step_x  # type: ignore[arg-type]
        assert s.info()["table"] == (surface if surface != "carpet" else "general")
    want = {g: doc["surfaces"][g]["front-light"]["steps"][0][0] for g in ("concrete", "turf")}
    assert firsts["concrete"] == pytest.approx(want["concrete"])
    assert firsts["turf"] == pytest.approx(want["turf"]) != firsts["concrete"]
    assert firsts["carpet"] == pytest.approx(doc["plans"]["front-light"]["steps"][0][0])


def _two_surface_policy(tmp_path: Path) -> Path:
    """A policy whose turf table differs from its concrete (= general) one."""
    from polaris_cli.qlearning import PUSH_STATES, plan_entry, write_policy
    from polaris_cli.robot import load_robot

    robot = load_robot("polaris")
    nominal = robot.walk
    turf = replace(nominal, step_x=nominal.step_x + 0.02)
    plans = {s: plan_entry((nominal, nominal), "right", "test") for s in PUSH_STATES}
    other = {s: plan_entry((turf, nominal), "right", "test") for s in PUSH_STATES}
    return write_policy(tmp_path / "two.json", "rl", robot.name, plans, {},
                        surfaces={"concrete": plans, "turf": other})


def test_a_damaged_surface_table_exits_2_naming_it(tmp_path: Path) -> None:
    path = _two_surface_policy(tmp_path)
    doc = json.loads(path.read_text())
    doc["surfaces"]["turf"]["back-medium"]["first_foot"] = "both"
    path.write_text(json.dumps(doc))
    r = _cli("push", "--strategy", "rl", "--backend", "fake", "--policy", str(path),
             home=tmp_path)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "surfaces.turf.back-medium.first_foot" in lines[0]


@pytest.mark.parametrize("damage", ["truncate", "garbage", "wrong_key"])
def test_bad_policy_exits_2_with_one_line(trained: Path, tmp_path: Path, damage: str) -> None:
    good = (trained / "polaris" / "policies" / "rl.json").read_text()
    bad = tmp_path / "bad.json"
    if damage == "truncate":
        bad.write_text(good[: len(good) // 2])
    elif damage == "garbage":
        bad.write_bytes(b"\x80\x04\x95 not a policy")
    else:
        doc = json.loads(good)
        del doc["plans"]["front-strong"]
        bad.write_text(json.dumps(doc))
    r = _cli("push", "--strategy", "rl", "--backend", "fake", "--policy", str(bad),
             home=trained)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and str(bad) in lines[0] and "polaris train" in lines[0]
    if damage == "wrong_key":
        assert "plans.front-strong" in lines[0]


def test_an_unknown_first_foot_rule_exits_2_and_writes_nothing(tmp_path: Path) -> None:
    r = _cli("train", "--strategy", "rl", "--backend", "fake", "--budget", "4",
             "--first-foot", "nearest", "--out", str(tmp_path / "out"), home=tmp_path)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "--first-foot nearest" in lines[0] and "lateral" in lines[0]
    assert not (tmp_path / "out").exists()


def test_a_surface_named_twice_exits_2_and_writes_nothing(tmp_path: Path) -> None:
    r = _cli("train", "--strategy", "rl", "--backend", "fake", "--budget", "4",
             "--surface", "concrete,concrete", "--out", str(tmp_path / "out"), home=tmp_path)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "name each surface once" in lines[0]
    assert not (tmp_path / "out").exists()


def test_no_policy_says_how_to_get_one(tmp_path: Path) -> None:
    r = _cli("push", "--strategy", "drl", "--backend", "fake", home=tmp_path)
    assert r.returncode == 2
    assert "polaris train --strategy drl" in r.stderr and "Traceback" not in r.stderr


def test_a_finished_run_is_not_replaced_without_force(trained: Path) -> None:
    live = trained / "polaris" / "policies" / "rl.json"
    before = live.read_bytes()
    again = ["train", "--strategy", "rl", "--backend", "fake", "--budget", "30", "--workers",
             "1", "--surface", "concrete", "--json"]
    r = _cli(*again, home=trained)
    assert r.returncode == 2 and "--force to start over" in r.stderr and "rl.json" in r.stderr
    assert live.read_bytes() == before
    r = _cli(*again, "--force", home=trained)
    assert r.returncode == 0, r.stderr
    assert live.with_name("rl.json.bak").read_bytes() == before


def test_a_policy_step_outside_the_robot_range_is_an_error_not_clamped(
        trained: Path, tmp_path: Path) -> None:
    doc = json.loads((trained / "polaris" / "policies" / "rl.json").read_text())
    for table in [doc["plans"], *doc.get("surfaces", {}).values()]:
        table["front-light"]["steps"][0][0] = 1e9  # step_x, m
    bad = tmp_path / "far.json"
    bad.write_text(json.dumps(doc))
    r = _cli("push", "--strategy", "rl", "--backend", "fake", "--policy", str(bad),
             home=trained)
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "front-light.step1" in lines[0] and "step_x" in lines[0]


def test_the_budget_is_a_limit(tmp_path: Path) -> None:
    small = _cli("train", "--strategy", "drl", "--preset", "fast", "--backend", "fake",
                 "--budget", "60",
                 "--out", str(tmp_path / "a"), home=tmp_path)
    assert small.returncode == 2 and "need at least 144 pushes" in small.stderr
    assert not (tmp_path / "a").exists()
    r = _cli("train", "--strategy", "drl", "--preset", "fast", "--backend", "fake",
             "--budget", "75",
             "--surface", "concrete", "--workers", "1", "--out", str(tmp_path / "b"),
             "--net-epochs", "20", "--drl-iterations", "300",  # the budget is the point
             "--json", home=tmp_path)  # 12 models: 24 RL pushes + 48 re-tests at least
    assert r.returncode == 0, r.stderr
    assert 72 <= json.loads(r.stdout)["pushes"] <= 75


def test_ctrl_c_in_the_first_round_leaves_a_checkpoint_to_resume(tmp_path: Path) -> None:
    cfg = _cfg("rl", budget=54)
    b = Trainer(cfg, tmp_path)
    with pytest.raises(TrainingInterrupted, match=r"round 0 \(0 pushes\)") as stop:
        b.run(make_executor(1), stop_after_rounds=0)
    assert stop.value.exit_code == 130
    c = Trainer.resume(cfg, tmp_path)
    assert c.state["round"] == 0
    c.run(make_executor(1))
    a = Trainer(cfg, tmp_path / "a")
    a.run(make_executor(1))
    assert _policy(tmp_path / "rl.json") == _policy(tmp_path / "a" / "rl.json")


def test_a_configuration_error_is_not_counted_as_a_fall() -> None:
    from polaris_cli.errors import UnknownNameError
    from polaris_cli.experiment import TrialSpec
    from polaris_cli.training import train_trial

    spec = TrialSpec("open_loop", surface="ice", backend="fake")
    steps = [[0.0, 0.0, 0.03, 0.0, 0.06, 0.4, 0.3, 0.0, 0.0]] * 2
    with pytest.raises(UnknownNameError, match="surface 'ice'"):
        train_trial((spec, steps, "left", 1.0, 0.05))


def test_training_pushes_come_as_eval_releases_them_by_default(tmp_path: Path) -> None:
    fast = Trainer(replace(presets()["fast"], strategy="rl", backend="fake"), tmp_path / "f")
    key = fast.keys[0]
    specs = [fast.item(key, 0, i, fast.grid.nominal, fast.grid.nominal)[0] for i in range(8)]
    assert len({s.push_phase for s in specs}) == 8 and all(s.push_phase is not None
                                                          for s in specs)
    thesis = Trainer(replace(presets()["thesis"], strategy="rl", backend="fake"), tmp_path / "t")
    spec = thesis.item(thesis.keys[0], 0, 0, thesis.grid.nominal, thesis.grid.nominal)[0]
    assert spec.push_phase is None and spec.push_height_m == 0.0


@pytest.mark.parametrize("exc, counted_as_fall", [
    (KinematicsError("left leg target out of reach"), True),
    (ConfigError("surfaces/x.toml", "friction", "is negative", "make it > 0"), False),
    (ParameterError("--latency-ms -5 must be >= 0"), False),
])
def test_only_an_unreachable_step_is_a_failed_push(monkeypatch: pytest.MonkeyPatch,
                                                   exc: Exception,
                                                   counted_as_fall: bool) -> None:
    """A trial that raises: KinematicsError (legs asked past their reach mid-fall) is a
    failed push; a configuration error reaches the user instead of a 0% rate."""
    import polaris_cli.training
    from polaris_cli.experiment import TrialSpec
    from polaris_cli.training import train_trial

    def broken(*_a: object, **_k: object) -> None:
        raise exc

    monkeypatch.setattr(polaris_cli.training, "run_trial", broken)
    item = (TrialSpec("open_loop", backend="fake"), [[0.0] * 9] * 2, "left", 1.0, 0.05)
    if counted_as_fall:
        assert train_trial(item) is False
    else:
        with pytest.raises(type(exc)):
            train_trial(item)


def test_the_first_foot_rule_of_the_preset_reaches_the_policy(trained: Path) -> None:
    """fast (the default) learns and writes plans that step first with the foot the
    robot is pushed toward on side hits; the thesis preset keeps §3.4.3's rule."""
    doc = json.loads((trained / "polaris" / "policies" / "rl.json").read_text())
    plans = doc["plans"]
    assert plans["left-medium"]["first_foot"] == "right"
    assert plans["right-medium"]["first_foot"] == "left"
    assert plans["front-medium"]["first_foot"] == "right"
    # played as trained: without dropping a step whose weight shift has begun
    pol = load_policy(trained / "polaris" / "policies" / "rl.json", "rl")
    assert pol.plans["left-medium"].first_foot == "right"
    assert pol.plans["left-medium"].interrupt is False
    assert presets()["thesis"].first_foot == "thesis"
    cfg = replace(presets()["thesis"], backend="fake", surfaces=("concrete",))
    t = Trainer(cfg, trained / "thesis-unused")
    item = t.item(next(k for k in t.keys if "left" in k), 0, 0, (0,) * 9, (0,) * 9)
    assert item[2] == "left"
