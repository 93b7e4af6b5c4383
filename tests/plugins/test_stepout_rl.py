"""The Q-learning core (polaris_cli/qlearning.py) and the ``rl`` strategy plugin."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from polaris_cli.errors import PolicyError
from polaris_cli.plugins import get_registry
from polaris_cli.qlearning import (
    PUSH_STATES,
    Grid,
    ModelLearner,
    QConfig,
    QTable,
    load_policy,
    mirror_params,
    model_keys,
    plan_entry,
    q_learn_offline,
    write_policy,
)
from polaris_cli.stepout import param_bounds
from polaris_cli.types import Observation, PushEvent, State, WalkParams


@pytest.fixture()
def grid(polaris_spec) -> Grid:
    return Grid.for_robot(polaris_spec, 11, 1.0)


def test_grid_spans_the_ranges_and_snaps_the_walk(grid, polaris_spec) -> None:
    lo, hi = param_bounds(polaris_spec)
    np.testing.assert_allclose(grid.values([0] * 9), lo)
    np.testing.assert_allclose(grid.values([10] * 9), hi)
    assert np.abs(grid.values(grid.nominal) - polaris_spec.walk.to_array()).max() < \
        (hi - lo).max() / 10
    small = Grid.for_robot(polaris_spec, 11, 0.2)
    assert (small.box_hi - small.box_lo <= 3).all() and (small.box_lo <= small.nominal).all()


def test_exploitation_moves_one_parameter_one_level(grid) -> None:
    rng = np.random.default_rng(0)
    a = (0, 10, 5, 5, 5, 5, 5, 5, 5)
    for _ in range(200):
        b = grid.neighbour(a, rng)
        d = np.abs(np.subtract(b, a))
        assert d.sum() == 1 and min(b) >= 0 and max(b) <= 10


def test_q_update_is_eq_3_34_with_learning_rate() -> None:
    cfg = QConfig(alpha=0.05, gamma=0.5, reward=100)
    t = QTable()
    t.update(1, (1,) * 9, 100, cfg)  # terminal row
    assert t.q[1][0] == pytest.approx(5.0)
    t.update(0, (2,) * 9, -100, cfg)  # row 0 bootstraps from row 1's max
    assert t.q[0][1] == pytest.approx(0.05 * (-100 + 0.5 * 5.0))
    assert t.best(1) == 0 and t.best(0) == 1  # only tried columns count


def test_learner_explores_then_exploits_step1_then_step2(grid) -> None:
    cfg = QConfig(n_explore=5, replay=0.0, epsilon=0.0)
    m = ModelLearner("front-light", 0, (12, 6))
    seen = []
    while not m.done:
        props = m.propose(3, grid, cfg, seed=1)
        for p in props:
            seen.append(p)
            m.learn(p, success=bool(p.action[0] % 2), cfg=cfg, grid=grid)
        m.advance(grid, cfg)
    rows = [p.row for p in seen]
    assert rows == [0] * 12 + [1] * 6  # step 1 learned first, then step 2
    for p in seen[5:12]:  # exploitation: the incumbent with one parameter changed
        assert p.second == tuple(grid.nominal)
    assert all(p.first == m.first_fixed for p in seen[12:])


def test_proposals_are_a_function_of_the_iteration(grid) -> None:
    cfg = QConfig(n_explore=4)
    a, b = ModelLearner("back-light", 3, (8, 0)), ModelLearner("back-light", 3, (8, 0))
    pa = a.propose(4, grid, cfg, seed=9)
    pb = b.propose(2, grid, cfg, seed=9) + b.propose(4, grid, cfg, seed=9)[:0]
    assert [p.action for p in pa[:2]] == [p.action for p in pb]


def test_early_stop_after_k_successes_in_a_row(grid) -> None:
    cfg = QConfig(n_explore=2, replay=1.0, epsilon=0.0, early_stop=4)
    m = ModelLearner("right-light", 0, (100, 0))
    for _ in range(10):
        for p in m.propose(1, grid, cfg, seed=0):
            m.learn(p, True, cfg, grid)
        m.advance(grid, cfg)
        if m.done:
            break
    # 2 explorations (the first one succeeded: streak 1) + 3 replays of it: streak 4
    assert m.done and m.pushes == 5


def test_offline_q_learning_finds_the_rewarded_region(grid) -> None:
    cfg = QConfig(n_explore=50)
    t = q_learn_offline(lambda a: a[0] >= 8, grid, cfg, 600, seed=0, model_index=0, row=0)
    assert t.actions[t.best(0)][0] >= 8


def test_mirror_flips_the_lateral_step_only() -> None:
    p = WalkParams(step_x=0.01, step_y=0.02, hip_pitch=0.1)
    m = mirror_params(p)
    assert m.step_y == -0.02 and m.step_x == 0.01 and m.hip_pitch == 0.1
    assert len(model_keys(True)) == 9 and len(model_keys(False)) == 12


def _policy(tmp_path: Path, robot, strategy: str = "rl") -> Path:
    plans = {s: plan_entry((robot.walk, WalkParams(step_x=0.01)), "right", "test")
             for s in PUSH_STATES}
    return write_policy(tmp_path / f"{strategy}.json", strategy, robot.name, plans, {})


def _event(name: str, t: float = 0.1) -> PushEvent:
    return PushEvent(t, State.parse(name))


def _obs() -> Observation:
    from polaris_cli.types import ImuSample

    return Observation(0.0, np.zeros(1), np.zeros(1),
                       ImuSample(0.0, np.array([0, 0, 9.81]), np.zeros(3)))


def test_rl_strategy_plays_its_table(tmp_path: Path, polaris_spec) -> None:
    cls = get_registry().get("strategy", "rl")
    s = cls(str(_policy(tmp_path, polaris_spec)))
    s.reset(polaris_spec, 0)
    for name in PUSH_STATES:
        plan = s.react(_event(name), _obs())
        assert plan is not None and len(plan.steps) == 2 and plan.first_foot == "right"
    # an early or false detection (before the push) still gets a valid plan
    assert s.react(_event("front-light", t=-0.5), _obs()) is not None
    assert s.react(PushEvent(0.1, State("stable")), _obs()) is None
    assert s.react(PushEvent(0.1, State("fall")), _obs()) is None


def test_rl_without_policy_is_a_policy_error() -> None:
    cls = get_registry().get("strategy", "rl")
    with pytest.raises(PolicyError, match="polaris train --strategy rl"):
        cls()


@pytest.mark.parametrize("edit,key", [
    (lambda d: d.update(format="x"), "format"),
    (lambda d: d.update(version=99), "version"),
    (lambda d: d.update(strategy="drl"), "strategy"),
    (lambda d: d["plans"]["left-medium"].update(steps=[[0.0] * 8]), "plans.left-medium.steps"),
    (lambda d: d["plans"]["back-light"].update(first_foot="up"), "plans.back-light.first_foot"),
    (lambda d: d["plans"].pop("right-strong"), "plans.right-strong"),
])
def test_policy_validation_names_the_key(tmp_path: Path, polaris_spec, edit, key) -> None:
    path = _policy(tmp_path, polaris_spec)
    doc = json.loads(path.read_text())
    edit(doc)
    path.write_text(json.dumps(doc))
    with pytest.raises(PolicyError, match=key.replace(".", r"\.")):
        load_policy(path, "rl")


def test_truncated_policy_is_a_policy_error(tmp_path: Path, polaris_spec) -> None:
    path = _policy(tmp_path, polaris_spec)
    path.write_text(path.read_text()[:100])
    with pytest.raises(PolicyError, match="corrupt or truncated"):
        load_policy(path, "rl")
