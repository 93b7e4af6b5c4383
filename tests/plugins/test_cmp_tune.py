"""``polaris tune-cmp`` (plugins/cmp/tune.py): knobs, search, the file it writes."""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path

import pytest

from polaris_cli.cmp_table import table_first_foot
from polaris_cli.executor import SerialExecutor
from polaris_cli.robot import RobotSpec
from polaris_cli.testing import run_cli
from polaris_cli.types import Direction, State, Strength
from polaris_plugins.cmp import HAND_TABLE, PUSH_STATES, apply_deltas, load_table
from polaris_plugins.cmp.tune import (
    KNOBS,
    TuneConfig,
    entry_to_knobs,
    knob_values,
    knobs_to_entry,
    push_states,
    table_toml,
    tune,
)


def _state(d: str, s: str = "medium") -> State:
    return State("push", Direction[d.upper()], Strength[s.upper()])


def test_knobs_move_the_step_the_way_the_push_moves_the_robot(polaris_spec: RobotSpec) -> None:
    k = {"step": 0.03, "pace": -0.1, "lean": math.radians(10), "step2": 0.5}
    s1, s2 = knobs_to_entry(polaris_spec, _state("front"), k)  # hit on the front: goes back
    assert s1["step_x"] == pytest.approx(-0.03) and s2["step_x"] == pytest.approx(-0.015)
    assert s1["hip_pitch"] > 0  # leans forward, into the push
    s1, _ = knobs_to_entry(polaris_spec, _state("back"), k)
    assert s1["step_x"] == pytest.approx(0.03)
    s1, _ = knobs_to_entry(polaris_spec, _state("right"), {**k, "lean": 0.01})
    assert s1["step_y"] == pytest.approx(0.03) and s1["y_offset"] == pytest.approx(0.01)
    s1, _ = knobs_to_entry(polaris_spec, _state("left"), {**k, "lean": 0.01})
    assert s1["step_y"] == pytest.approx(-0.03)
    assert "step_x" not in s1  # zero changes are left out


def test_every_knob_value_is_inside_the_robot_ranges(polaris_spec: RobotSpec) -> None:
    for st in push_states():
        vals = knob_values(polaris_spec, st)
        assert set(vals) == set(KNOBS)
        for knob in KNOBS:
            assert len(vals[knob]) >= 2 and vals[knob][0] == 0.0
            for v in vals[knob]:
                k = {n: vals[n][-1] for n in KNOBS} | {knob: v}
                for deltas in knobs_to_entry(polaris_spec, st, k):
                    p = apply_deltas(polaris_spec, deltas)
                    # apply_deltas clips; the grid itself must not need it
                    base = polaris_spec.walk
                    for name, dv in deltas.items():
                        assert getattr(p, name) == pytest.approx(getattr(base, name) + dv)


def test_the_hand_table_snaps_onto_the_grid(polaris_spec: RobotSpec) -> None:
    hand = load_table(HAND_TABLE)
    k = entry_to_knobs(polaris_spec, _state("front", "light"), hand["front-light"])
    assert k == {"step": pytest.approx(0.02), "pace": pytest.approx(-0.05), "lean": 0.0,
                 "step2": 0.0}


def test_search_keeps_ties_writes_a_table_that_loads_and_the_command_repeats_it(
        tmp_path: Path) -> None:
    from polaris_cli import __version__

    cfg = TuneConfig(backend="fake", pushes=1, passes=1, seed=3)
    hand = load_table(HAND_TABLE)
    a = tune(cfg, SerialExecutor(), hand)
    assert a.pushes == cfg.total_pushes(load_robot_spec())
    zero = dict.fromkeys(KNOBS, 0.0)
    for k in a.score:  # a change is kept only when it recovers strictly more
        # ... than the start, and walking on replaces a start that does worse than it
        floor = max(a.start_score[k], a.walk_on_score[k])
        assert a.score[k] >= floor
        start = entry_to_knobs(load_robot_spec(), State.parse(k), hand[k])
        if a.score[k] == floor:
            assert a.knobs[k] == (zero if a.walk_on_score[k] > a.start_score[k] else start)
    text = table_toml(cfg, a, __version__)
    path = tmp_path / "t.toml"
    path.write_text(text)
    table = load_table(path)
    assert set(table) == set(PUSH_STATES)
    assert table_first_foot(path) == "lateral"  # the rule the search played, in [meta]
    spec = load_robot_spec()
    for k, kn in a.knobs.items():
        want = knobs_to_entry(spec, State.parse(k), kn)
        for got, exp in zip(table[k], want, strict=False):
            assert got == pytest.approx(exp)
    # the same search by the command, in another process: the same file, byte for byte
    # (no clock in it), written where cmp looks, and cmp plays it
    env = {"POLARIS_HOME": str(tmp_path / "home")}
    r = run_cli("tune-cmp", "--backend", "fake", "--pushes", "1", "--passes", "1",
                "--seed", "3", "--workers", "1", "--json", env=env)
    assert r.returncode == 0, r.stderr
    doc = json.loads(r.stdout)
    written = Path(doc["table"])
    assert written == tmp_path / "home" / "polaris" / "policies" / "cmp.toml"
    assert written.read_text() == text
    assert doc["score"] == sum(a.score.values()) and doc["of"] == 12
    r = run_cli("push", "--backend", "fake", "--strategy", "cmp", "--json", env=env)
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["policy"] == str(written)


def load_robot_spec() -> RobotSpec:
    from polaris_cli.robot import load_robot

    return load_robot("polaris")


@pytest.mark.parametrize("args, needle", [
    (("--pushes", "0"), "--pushes 0"),
    (("--passes", "0"), "--passes 0"),
    (("--surface", "lava"), "lava"),
    (("--start", "nope.toml"), "--start nope.toml"),
    (("--first-foot", "nearest"), "--first-foot nearest"),
])
def test_bad_values_exit_2_with_one_line(tmp_path: Path, args: tuple[str, ...],
                                         needle: str) -> None:
    r = run_cli("tune-cmp", "--backend", "fake", "--out", str(tmp_path / "t.toml"), *args)
    assert r.returncode == 2
    assert needle in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "t.toml").exists()


def test_config_is_checked() -> None:
    with pytest.raises(Exception, match="surface"):
        replace(TuneConfig(), surfaces=()).check()


def test_the_first_foot_rule_reaches_the_plans_and_the_file(tmp_path: Path) -> None:
    """--first-foot thesis: every tuning trial steps first with §3.4.3's foot, and the
    table says so, so the cmp strategy plays it with the rule it was tuned with."""
    from polaris_cli import __version__

    seen: list[tuple[str, str]] = []

    class Recording(SerialExecutor):
        def imap(self, fn, items):  # noqa: ANN001, ANN202
            items = list(items)
            seen.extend((it[0].direction, it[2]) for it in items)
            return super().imap(fn, items)

    cfg = TuneConfig(backend="fake", pushes=1, passes=1, seed=3, first_foot="thesis")
    result = tune(cfg, Recording(), load_table(HAND_TABLE))
    assert {f for d, f in seen if d == "left"} == {"left"}
    assert {f for d, f in seen if d == "right"} == {"right"}
    path = tmp_path / "t.toml"
    path.write_text(table_toml(cfg, result, __version__))
    assert table_first_foot(path) == "thesis"
    assert "--first-foot thesis" in path.read_text()
