"""polaris train: resume == uninterrupted, workers do not change results, policy files
are JSON (no pickle) and bad ones exit 2 with one line; fake backend, tiny budgets."""

from __future__ import annotations

import json
import subprocess
from dataclasses import replace
from pathlib import Path

import pytest

from polaris_cli.errors import PolicyError
from polaris_cli.executor import make_executor
from polaris_cli.qlearning import POLICY_FORMAT, load_policy
from polaris_cli.testing import run_cli
from polaris_cli.training import Trainer, TrainingInterrupted, presets


def _cfg(strategy: str = "rl", budget: int = 60, **kw):
    c = replace(presets()["fast"], strategy=strategy, backend="fake", budget=budget, seed=5,
                surfaces=("concrete",), batch=2, **kw)
    if strategy == "drl":
        c = replace(c, net={**c.net, "epochs": 20}, drl_iterations=300)
    return c


def _policy(path: Path) -> dict:
    doc = json.loads(path.read_text())
    doc.pop("training")  # wall time differs between runs
    return doc


@pytest.mark.parametrize("strategy", ["rl", "drl"])
def test_resume_equals_uninterrupted(tmp_path: Path, strategy: str) -> None:
    cfg = _cfg(strategy, budget=54 if strategy == "rl" else 70)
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


def test_workers_change_speed_not_results(tmp_path: Path) -> None:
    cfg = _cfg("rl", budget=36)
    Trainer(cfg, tmp_path / "w1").run(make_executor(1))
    Trainer(cfg, tmp_path / "w2").run(make_executor(2))
    assert _policy(tmp_path / "w1" / "rl.json") == _policy(tmp_path / "w2" / "rl.json")


def test_resume_refuses_other_settings(tmp_path: Path) -> None:
    cfg = _cfg("rl", budget=30)
    Trainer(cfg, tmp_path).run(make_executor(1))
    with pytest.raises(PolicyError, match="budget"):
        Trainer.resume(replace(cfg, budget=31), tmp_path)


def test_policy_files_are_json_not_pickle(tmp_path: Path) -> None:
    Trainer(_cfg("drl", budget=50), tmp_path).run(make_executor(1))
    for name in ("rl.json", "drl.json", "drl.ckpt.json"):
        raw = (tmp_path / name).read_bytes()
        assert not raw.startswith(b"\x80"), name  # pickle protocol 2+ header
        json.loads(raw)  # the whole file is one JSON document
    pol = load_policy(tmp_path / "drl.json", "drl")
    assert pol.doc["format"] == POLICY_FORMAT and len(pol.plans) == 12
    doc = json.loads((tmp_path / "drl.json").read_text())
    layers = next(e for e in doc["net"].values() if "weights" in e)["weights"]["layers"]
    assert len(layers) == 21 and len(layers[0]["w"][0]) == 9  # 20 hidden + output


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


def test_no_policy_says_how_to_get_one(tmp_path: Path) -> None:
    r = _cli("push", "--strategy", "drl", "--backend", "fake", home=tmp_path)
    assert r.returncode == 2
    assert "polaris train --strategy drl" in r.stderr and "Traceback" not in r.stderr
