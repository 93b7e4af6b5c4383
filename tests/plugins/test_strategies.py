"""The built-in strategy plugins answer pushes with plans inside the robot's ranges."""

from pathlib import Path

import numpy as np
import pytest

from polaris_cli.errors import ConfigError
from polaris_cli.plugins import get_registry
from polaris_cli.robot import load_robot
from polaris_cli.types import PushEvent, State
from polaris_plugins.cmp import PUSH_STATES, CmpStrategy, load_table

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


def test_cmp_table_covers_every_push_state_and_stays_in_range() -> None:
    table = load_table()
    assert set(table) == set(PUSH_STATES)
    s = CmpStrategy()
    s.reset(ROBOT)
    for name in PUSH_STATES:
        plan = s.react(PushEvent(1.0, State.parse(name)), None)
        assert plan is not None and all(_in_range(p) for p in plan.steps)
    # the thesis's example: a light push on the right -> step-y up, step-pace changed
    p = s.react(PushEvent(1.0, State.parse("right-light")), None).steps[0]
    assert p.step_y > ROBOT.walk.step_y and p.step_pace != ROBOT.walk.step_pace
    assert p.step_x == ROBOT.walk.step_x


def test_cmp_bad_table_names_the_key(tmp_path: Path) -> None:
    bad = tmp_path / "t.toml"
    bad.write_text('[states.front-light]\nstep1 = { step_q_m = 0.1 }\n')
    with pytest.raises(ConfigError, match=r"states.front-light.step1.step_q_m"):
        load_table(bad)
    bad.write_text('[states.sideways]\nstep1 = {}\n')
    with pytest.raises(ConfigError, match="not a push state"):
        load_table(bad)
