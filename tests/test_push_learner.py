"""The residual DRL learner (polaris_cli/push_learner.py): budget a limit, resume equal
to an uninterrupted run, policy files JSON data that load back and are checked, and the
choice rule; fake backend, tiny budgets."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from polaris_cli.errors import PolicyError
from polaris_cli.executor import make_executor
from polaris_cli.push_learner import (
    ACTIONS,
    DEFAULT,
    FEATURE_NAMES,
    ResidualConfig,
    ResidualModel,
    ResidualTrainer,
    features,
    load_model,
    push_spec,
    write_model,
)
from polaris_cli.testing import run_cli
from polaris_cli.training import TrainingInterrupted

CFG = ResidualConfig(backend="fake", surfaces=("concrete",), budget=12, round_pushes=2,
                     seed=3, net={**ResidualConfig().net, "epochs": 10})


def _policy(path: Path) -> dict:
    doc = json.loads(path.read_text())
    doc["training"].pop("wall_s")
    return doc


def test_budget_is_a_limit(tmp_path: Path) -> None:
    tr = ResidualTrainer(replace(CFG, budget=9), tmp_path)
    res = tr.run(make_executor(1))
    assert res["trials"] == 8 and res["pushes"] == 4  # 2 trials a push: 9 runs 8
    assert len(tr.state["rows"]) <= 8


def test_resume_equals_uninterrupted(tmp_path: Path) -> None:
    ResidualTrainer(CFG, tmp_path / "a").run(make_executor(1))
    b = ResidualTrainer(CFG, tmp_path / "b")
    with pytest.raises(TrainingInterrupted, match="--resume"):
        b.run(make_executor(1), stop_after_rounds=2)
    assert not (tmp_path / "b" / "drl.json").exists()
    c = ResidualTrainer.resume(CFG, tmp_path / "b")
    assert c.state["trials"] == 8
    c.run(make_executor(1))
    assert _policy(tmp_path / "a" / "drl.json") == _policy(tmp_path / "b" / "drl.json")


def test_resume_with_other_settings_is_refused(tmp_path: Path) -> None:
    from polaris_cli.errors import ParameterError

    b = ResidualTrainer(CFG, tmp_path)
    with pytest.raises(TrainingInterrupted):
        b.run(make_executor(1), stop_after_rounds=1)
    with pytest.raises(ParameterError, match="other settings"):
        ResidualTrainer.resume(replace(CFG, seed=4), tmp_path)


def test_training_pushes_vary_as_a_persons_do() -> None:
    cfg = replace(CFG, backend="pybullet", surfaces=("concrete", "turf"))
    specs = [push_spec(cfg, i) for i in range(200)]
    angles = np.array([float(s.direction) for s in specs])
    assert angles.min() < 20 and angles.max() > 340  # any side, not four
    assert len({s.push_phase for s in specs}) == 200
    models = [dict(s.options).get("push_model", "force") for s in specs]
    assert 60 < models.count("pendulum") < 140
    assert 30 < sum(dict(s.options).get("world") == "random" for s in specs) < 90
    assert {s.surface for s in specs} == {"concrete", "turf"}
    assert push_spec(cfg, 7) == specs[7]  # from (seed, index): a resume draws the same
    fake = [push_spec(CFG, i) for i in range(50)]  # no pendulum body on the fake backend
    assert all("push_model" not in dict(s.options) for s in fake)


def _model(bias_for: int | None, margin: float = 0.05) -> ResidualModel:
    """A one-layer net: logit 2 for every action, +3 on action ``bias_for``."""
    n_in = len(FEATURE_NAMES) + 1 + len(ACTIONS)
    w = np.zeros((1, n_in))
    b = [2.0]
    if bias_for is not None:  # the action one-hot is the last len(ACTIONS) inputs
        w[0, n_in - len(ACTIONS) + bias_for] = 3.0
    return ResidualModel({"activation": "tanh", "output": "sigmoid",
                          "layers": [{"w": w.tolist(), "b": b}]}, ("concrete",), ACTIONS,
                         margin, "polaris")


def test_choice_keeps_dcm_step_unless_another_is_clearly_better() -> None:
    x = np.zeros(len(FEATURE_NAMES))
    assert _model(None, margin=0.0).choose(x, "concrete") == DEFAULT  # a tie: the analytic plan
    best = _model(ACTIONS.index((0.85, 1.5))).choose(x, "concrete")
    assert ACTIONS[best] == (0.85, 1.5)
    assert _model(ACTIONS.index((0.85, 1.5)), margin=0.99).choose(x, "concrete") == DEFAULT


def test_policy_file_is_json_data_and_defects_are_named(tmp_path: Path) -> None:
    path = write_model(tmp_path / "drl.json", _model(None), {"note": "test"})
    doc = json.loads(path.read_text())  # plain JSON: no pickle anywhere
    assert doc["format"] == "polaris-drl-residual" and doc["base"] == "dcm_step"
    m = load_model(path)
    assert m.actions == ACTIONS and m.surfaces == ("concrete",)
    doc["net"]["layers"][0]["w"][0] = [0.0]
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(doc))
    with pytest.raises(PolicyError, match="inputs"):
        load_model(bad)
    bad.write_text("{")
    with pytest.raises(PolicyError, match="not JSON"):
        load_model(bad)


def test_a_policy_plays_dcm_step_as_it_was_trained(tmp_path: Path) -> None:
    """The base strategy's own knobs travel in the file: a policy trained before the
    ankle strategy (no ``base_knobs``) plays dcm_step without it; a new one with it."""
    from polaris_plugins.dcm_step import DcmStep
    from polaris_plugins.stepout_drl.residual import ResidualDcm

    knobs = {"ankle": 0.15, "ankle_margin": 0.03, "overstep": 0.85}
    new = load_model(write_model(tmp_path / "new.json", replace(
        _model(ACTIONS.index((0.85, 1.0))), base_knobs=knobs), {}))
    # a file from before the faster step out (session 17) plays without it
    assert new.base_knobs == {**knobs, "outer_swing": 1.0}
    assert ResidualDcm(new).ankle == 0.15 and ResidualDcm(new).outer_swing == 1.0
    doc = json.loads((tmp_path / "new.json").read_text())
    del doc["base_knobs"]
    (tmp_path / "old.json").write_text(json.dumps(doc))
    old = load_model(tmp_path / "old.json")
    assert old.base_knobs == {"ankle": 0.0, "overstep": 1.0, "outer_swing": 1.0}
    assert ResidualDcm(old).ankle == 0.0 and ResidualDcm(old).overstep == 1.0
    base = ResidualDcm()  # no model: dcm_step's own knobs
    assert (base.ankle, base.overstep, base.outer_swing) == (
        DcmStep().ankle, DcmStep().overstep, DcmStep().outer_swing)
    # an action scales the base's knob: 0.85 of a base that already steps 0.85 short
    from polaris_cli.robot import load_robot

    s = ResidualDcm(new)
    s.reset(load_robot("polaris"))
    s._set(ACTIONS[ACTIONS.index((0.85, 1.0))])
    assert s.overstep == pytest.approx(0.85 * 0.85)
    s._set(ACTIONS[DEFAULT])
    assert s.overstep == 0.85
    doc["base_knobs"] = {"stiffness": 1.0}
    (tmp_path / "bad.json").write_text(json.dumps(doc))
    with pytest.raises(PolicyError, match="base knobs"):
        load_model(tmp_path / "bad.json")


def test_drl_plays_a_residual_file_as_dcm_step_with_its_choice(tmp_path: Path) -> None:
    from polaris_cli.trial import make_strategy
    from polaris_plugins.stepout_drl.residual import ResidualDcm

    path = write_model(tmp_path / "drl.json", _model(ACTIONS.index((0.85, 1.5))), {})
    s = make_strategy("drl", str(path))
    assert isinstance(s, ResidualDcm)
    from polaris_cli.robot import load_robot

    s.set_surface("concrete")
    s.reset(load_robot("polaris"))
    est = SimpleNamespace(dcm=np.zeros(2), com_vel=np.zeros(3), roll=0.0, pitch=0.0,
                          stance="right", double_support=True, step_left=0.1)
    assert features(SimpleNamespace(angle_deg=90.0, magnitude=2.0), est, 0.3).shape == (12,)
    s.seen = features(SimpleNamespace(angle_deg=90.0, magnitude=2.0), est, 0.3)
    assert s.model is not None
    assert s.model.actions[s.model.choose(s.seen, "concrete")] == (0.85, 1.5)


def test_a_pushed_trial_plays_the_models_correction(tmp_path: Path) -> None:
    from polaris_cli.experiment import TrialSpec
    from polaris_cli.trial import run_trial

    path = write_model(tmp_path / "drl.json", _model(ACTIONS.index((0.85, 1.5))), {})
    res = run_trial(TrialSpec(strategy="drl", backend="fake", policy=str(path),
                              direction="front", distance_m=0.5, seed=1))
    plans = [e for _, e in res.timeline if e.startswith("plan:")]
    assert plans and "[drl: overstep 0.85, swing 1.5]" in plans[0]


def test_train_cli_residual_flags(tmp_path: Path) -> None:
    r = run_cli("train", "--strategy", "rl", "--preset", "residual", "--backend", "fake",
                "--out", str(tmp_path))
    assert r.returncode == 2 and "drl only" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    r = run_cli("train", "--strategy", "drl", "--levels", "3", "--backend", "fake",
                "--out", str(tmp_path))
    assert r.returncode == 2 and "--levels" in r.stderr and "--preset fast" in r.stderr
    r = run_cli("train", "--strategy", "drl", "--budget", "1", "--backend", "fake",
                "--out", str(tmp_path / "one"))
    assert r.returncode == 2 and "at least 2" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and not (tmp_path / "one").exists()
    r = run_cli("train", "--strategy", "drl", "--backend", "fake", "--budget", "6",
                "--surface", "concrete", "--workers", "1", "--out", str(tmp_path), "--json")
    assert r.returncode == 0, r.stderr
    doc = json.loads(r.stdout)
    assert doc["trials"] == 6 and Path(doc["files"]["policy"]).is_file()
    r = run_cli("push", "--strategy", "drl", "--backend", "fake", "--policy",
                doc["files"]["policy"], "--json")
    assert r.returncode == 0, r.stderr


def test_a_robot_given_by_folder_is_recorded_by_name(tmp_path: Path) -> None:
    """`train --robot tests/robots/kid` then `eval --robot tests/robots/kid`: the policy
    names the robot as the strategy checks it (it once kept the path and was refused)."""
    from polaris_cli.robot import load_robot

    kid = Path(__file__).resolve().parent / "robots" / "kid"
    tr = ResidualTrainer(replace(CFG, robot=str(kid), budget=4), tmp_path)
    tr.run(make_executor(1))
    model = tr.model(tr.state["rows"])
    assert model.robot == load_robot(str(kid)).name == "kid"
