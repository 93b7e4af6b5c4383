"""The built-in strategy plugins answer pushes with plans inside the robot's ranges."""

from pathlib import Path

import numpy as np
import pytest

from polaris_cli.errors import ConfigError
from polaris_cli.plugins import get_registry
from polaris_cli.robot import load_robot
from polaris_cli.types import PushEvent, State
from polaris_plugins.cmp import (
    HAND_TABLE,
    PUSH_STATES,
    TABLE,
    THESIS_TABLE,
    CmpStrategy,
    load_table,
)

ROBOT = load_robot("polaris")


def _in_range(p) -> bool:  # noqa: ANN001
    ROBOT.check_params(p)
    return True


def test_all_builtins_registered() -> None:
    assert {"open_loop", "random", "cmp"} <= set(get_registry().names("strategy"))


def test_open_loop_never_reacts() -> None:
    s = get_registry().get("strategy", "open_loop")()
    s.reset(ROBOT, 0)
    assert s.uses_imu is False
    assert s.react(PushEvent(1.0, State.parse("front-strong")), None) is None


def test_random_is_seeded_and_in_range() -> None:
    cls = get_registry().get("strategy", "random")
    a, b = cls(), cls()
    a.reset(ROBOT, 5)
    b.reset(ROBOT, 5)
    ev = PushEvent(1.0, State.parse("left-medium"))
    pa, pb = a.react(ev, None), b.react(ev, None)
    assert pa == pb and all(_in_range(p) for p in pa.steps)
    assert pa.first_foot == "left"  # the thesis's rule for left pushes
    assert a.react(PushEvent(1.0, State.parse("stable")), None) is None
    many = np.array([a.react(ev, None).steps[0].step_x for _ in range(400)])
    lo, hi = ROBOT.ranges["step_x"]
    assert many.min() < lo + 0.1 * (hi - lo) and many.max() > hi - 0.1 * (hi - lo)


@pytest.mark.parametrize("table", [TABLE, THESIS_TABLE, HAND_TABLE])
def test_cmp_table_covers_every_push_state_and_stays_in_range(table: Path) -> None:
    assert set(load_table(table)) == set(PUSH_STATES)
    s = CmpStrategy(table)
    s.reset(ROBOT)
    for name in PUSH_STATES:
        plan = s.react(PushEvent(1.0, State.parse(name)), None)
        assert plan is not None and all(_in_range(p) for p in plan.steps)


def test_the_hand_table_holds_the_thesis_example() -> None:
    # a light push on the right -> step-y up, step-pace changed, the rest unchanged
    s = CmpStrategy(HAND_TABLE)
    s.reset(ROBOT)
    p = s.react(PushEvent(1.0, State.parse("right-light")), None).steps[0]
    assert p.step_y > ROBOT.walk.step_y and p.step_pace != ROBOT.walk.step_pace
    assert p.step_x == ROBOT.walk.step_x


@pytest.mark.parametrize("table, left_hit, right_hit", [
    (THESIS_TABLE, "left", "right"),  # §3.4.3: the foot on the side that was hit
    (TABLE, "right", "left"),  # lateral: the foot the robot is pushed toward
])
def test_cmp_steps_first_with_the_foot_its_tables_rule_names(
        table: Path, left_hit: str, right_hit: str) -> None:
    s = CmpStrategy(table)
    s.reset(ROBOT)
    assert s.react(PushEvent(1.0, State.parse("left-medium")), None).first_foot == left_hit
    assert s.react(PushEvent(1.0, State.parse("right-medium")), None).first_foot == right_hit
    assert s.react(PushEvent(1.0, State.parse("front-medium")), None).first_foot == "right"
    # a table's plan lets a step whose weight shift has begun finish (StepPlan.interrupt)
    assert s.react(PushEvent(1.0, State.parse("front-medium")), None).interrupt is False


def test_cmp_table_without_a_rule_plays_the_thesis_rule_and_a_bad_rule_is_named(
        tmp_path: Path) -> None:
    t = tmp_path / "t.toml"
    t.write_text('[states.left-light]\nstep1 = { step_y_m = -0.02 }\n')
    s = CmpStrategy(t)
    s.reset(ROBOT)
    assert s.react(PushEvent(1.0, State.parse("left-light")), None).first_foot == "left"
    t.write_text('[meta]\nfirst_foot = "nearest"\n[states.left-light]\nstep1 = {}\n')
    with pytest.raises(ConfigError, match=r"meta.first_foot.*thesis, lateral"):
        CmpStrategy(t)


def test_cmp_bad_table_names_the_key(tmp_path: Path) -> None:
    bad = tmp_path / "t.toml"
    bad.write_text('[states.front-light]\nstep1 = { step_q_m = 0.1 }\n')
    with pytest.raises(ConfigError, match=r"states.front-light.step1.step_q_m"):
        load_table(bad)
    bad.write_text('[states.sideways]\nstep1 = {}\n')
    with pytest.raises(ConfigError, match="not a push state"):
        load_table(bad)
