"""Protocol grids, tables and survival curves (no simulator: synthetic outcomes)."""

from pathlib import Path

import numpy as np
import pytest

from polaris_cli.errors import ParameterError
from polaris_cli.executor import SerialExecutor
from polaris_cli.experiment import (
    TrialResult,
    TrialSpec,
    run_specs,
    survival_curves,
    sweep_protocol,
    tabulate,
    thesis_protocol,
    write_results,
)
from polaris_cli.report import bar_chart, comparison_chart, survival_chart, thesis_table


def _fake_result(spec: TrialSpec, success: bool, impulse: float = 2.0) -> TrialResult:
    return TrialResult(spec, success, success, True, None, "front-medium", 0.05, impulse,
                       impulse / 0.1, 180.0)


def test_thesis_grid_has_every_cell_and_same_pushes_per_strategy() -> None:
    specs = thesis_protocol(["a", "b"], ["concrete", "turf"], n=3, seed=1)
    assert len(specs) == 2 * 2 * 12 * 3
    for surface in ("concrete", "turf"):
        a = [(s.direction, s.distance_m, s.seed) for s in specs
             if s.strategy == "a" and s.surface == surface]
        b = [(s.direction, s.distance_m, s.seed) for s in specs
             if s.strategy == "b" and s.surface == surface]
        assert a == b  # common random numbers
        cells = {(d, x) for d, x, _ in a}
        assert len(cells) == 12
        assert len({sd for *_, sd in a}) == len(a)  # one seed per trial


def test_grid_order_is_shuffled_but_seeded() -> None:
    one = thesis_protocol(["a"], ["concrete"], n=5, seed=7)
    two = thesis_protocol(["a"], ["concrete"], n=5, seed=7)
    other = thesis_protocol(["a"], ["concrete"], n=5, seed=8)
    assert one == two
    assert [s.direction for s in one] != [s.direction for s in other]
    assert [s.direction for s in one[:15]] != ["front"] * 15


def test_bad_push_count() -> None:
    with pytest.raises(ParameterError, match="--pushes 0"):
        thesis_protocol(["a"], ["concrete"], n=0, seed=0)


def test_table_counts_and_totals(tmp_path: Path) -> None:
    specs = thesis_protocol(["a"], ["concrete"], n=10, seed=3)
    # succeed on every push except strong ones on the front
    results = run_specs(specs, lambda s: _fake_result(
        s, not (s.direction == "front" and s.distance_m == 0.5)), SerialExecutor())
    (t,) = tabulate(results)
    assert t.cells["front"]["50cm"].k == 0 and t.cells["front"]["50cm"].n == 10
    assert t.cells["back"]["30cm"].k == 10
    assert t.by_direction["front"].k == 20 and t.by_direction["front"].n == 30
    assert t.overall.k == 110 and t.overall.n == 120
    text = thesis_table(t)
    assert text.row_count == 5
    paths = write_results(tmp_path, "eval", results, {"tables": [t.to_dict()]})
    assert paths["csv"].read_text().count("\n") == 121
    caption = "n=120 seed=3 backend=fake surface=concrete robot=polaris"
    assert bar_chart(t, tmp_path / "bars.png", caption).stat().st_size > 1000
    assert comparison_chart([t], tmp_path / "cmp.png", caption).stat().st_size > 1000


def test_survival_curve_recovers_a_threshold(tmp_path: Path) -> None:
    specs = sweep_protocol(["a"], "concrete", impulses=np.linspace(0.5, 6, 12), n=20, seed=0,
                           directions=["front"])
    rng = np.random.default_rng(0)

    def outcome(s: TrialSpec) -> TrialResult:
        p = 1 / (1 + np.exp(-(8.0 - 2.0 * s.impulse_ns)))  # J50 = 4
        return _fake_result(s, bool(rng.random() < p), s.impulse_ns)

    (curve,) = survival_curves(run_specs(specs, outcome, SerialExecutor()))
    assert curve.j50 == pytest.approx(4.0, abs=0.3)
    assert curve.j90 < curve.j50
    assert len(curve.rates) == 12
    path = survival_chart([curve], "front", {"J0": 3.0, "J1": 3.9}, tmp_path / "s.png", "n=240")
    assert path.exists()


def test_no_transition_gives_no_fit() -> None:
    specs = sweep_protocol(["a"], "concrete", impulses=[1.0, 2.0], n=3, seed=0,
                           directions=["back"])
    (curve,) = survival_curves(run_specs(specs, lambda s: _fake_result(s, True, s.impulse_ns),
                                         SerialExecutor()))
    assert np.isnan(curve.j50)


def test_pushes_are_released_as_an_operator_does_by_default() -> None:
    from polaris_cli.experiment import HEIGHT_SPREAD_M, RELEASE_SPREAD_M, operator_release

    specs = thesis_protocol(["a", "b"], ["concrete"], n=10, seed=4)
    a = [s for s in specs if s.strategy == "a"]
    phases = [s.push_phase for s in a]
    assert len(set(phases)) == len(a) and all(0 <= p < 1 for p in phases)
    assert np.mean(phases) == pytest.approx(0.5, abs=0.1)  # uniform over the cycle
    assert all(abs(s.release_offset_m) <= RELEASE_SPREAD_M for s in a)
    assert all(abs(s.push_height_m) <= HEIGHT_SPREAD_M for s in a)
    assert max(s.push_height_m for s in a) > HEIGHT_SPREAD_M / 2  # it does spread
    # drawn from the trial seed alone: one record re-creates its push
    s = a[7]
    assert operator_release(s.seed, True) == (s.push_phase, s.release_offset_m, s.push_height_m)
    b = [s for s in specs if s.strategy == "b"]
    assert [(s.seed, s.push_phase, s.push_height_m) for s in b] == \
        [(s.seed, s.push_phase, s.push_height_m) for s in a]
    fixed = thesis_protocol(["a"], ["concrete"], n=10, seed=4, phase="fixed")
    assert {(s.push_phase, s.release_offset_m, s.push_height_m) for s in fixed} == {(None, 0, 0)}
    sweep = sweep_protocol(["a"], "concrete", [1.0, 2.0], n=3, seed=4)
    assert all(s.release_offset_m == 0 and s.push_phase is not None for s in sweep)


def test_specs_and_results_survive_a_record_round_trip() -> None:
    import json

    spec = thesis_protocol(["a"], ["turf"], n=1, seed=2, options=(("detector", "accel"),))[3]
    res = TrialResult(spec, False, False, True, 0.81, "left-strong", 0.042, 2.7, 27.0, 270.0,
                      "pybullet", ({"step_x": 0.02, "foothold_x": 0.1},),
                      ((1.0, "push"), (1.8, "fell")), (("friction", 0.7),), None, "/x.json")
    back = TrialResult.from_record(json.loads(json.dumps(res.to_record())))
    assert back == res
    with pytest.raises(ParameterError, match="unknown keys colour"):
        TrialSpec.from_dict({"strategy": "a", "colour": "red"})


def test_paired_comparison_counts_discordant_pushes() -> None:
    from polaris_cli.experiment import mixed_cells, paired_comparisons

    specs = thesis_protocol(["a", "b", "c"], ["concrete"], n=5, seed=1)

    def outcome(s: TrialSpec) -> TrialResult:
        ok = {"a": True, "b": s.direction != "front",  # b fails the 15 front pushes
              "c": s.distance_m != 0.5 or s.direction != "left"}[s.strategy]
        return _fake_result(s, ok)

    results = run_specs(specs, outcome, SerialExecutor())
    pairs = {(p.a, p.b): p for p in paired_comparisons(results)}
    ab = pairs[("a", "b")]
    assert (ab.n, ab.both, ab.a_only, ab.b_only, ab.neither) == (60, 45, 15, 0, 0)
    assert ab.p_value == pytest.approx(2 / 2**15) and ab.verdict == "a beats b"
    ac = pairs[("a", "c")]
    assert ac.a_only == 5 and ac.p_value == pytest.approx(2 / 32)
    assert ac.verdict == "no difference shown"  # 5 of 5 discordant: p = 0.0625
    bc = pairs[("b", "c")]
    assert (bc.a_only, bc.b_only) == (5, 15)
    assert mixed_cells(results) == 0  # every cell all-or-nothing here


def test_a_device_that_stops_keeps_what_finished() -> None:
    """A real robot's eval: a dead battery mid-run (a DeviceError) hands back every
    finished push and the cause, so the command can save them for --resume."""
    from polaris_cli.errors import DeviceError
    from polaris_cli.executor import SerialExecutor
    from polaris_cli.experiment import Interrupted

    specs = thesis_protocol(["a"], ["concrete"], n=1, seed=3)

    def trial(s: TrialSpec) -> TrialResult:
        if s is specs[5]:
            raise DeviceError("servo 3 supply 9.8 V, outside 10.5-16.8 V")
        return _fake_result(s, True)

    with pytest.raises(Interrupted) as stop:
        run_specs(specs, trial, SerialExecutor(), stop_on=(DeviceError,))
    assert sorted(stop.value.done) == [0, 1, 2, 3, 4]
    assert isinstance(stop.value.cause, DeviceError)
    with pytest.raises(DeviceError):  # not asked to stop on it: an error as before
        run_specs(specs, trial, SerialExecutor())


def test_trial_options_are_typed_and_unknown_ones_refused() -> None:
    from polaris_cli.experiment import TrialOptions

    spec = TrialSpec("open_loop", options=(("gait", "thesis"), ("latency_ms", 10.0),
                                           ("p_gain", 40.0)))
    assert spec.opts.gait == "thesis" and spec.opts.latency_ms == 10.0
    assert spec.opts.push_model == "force" and spec.opts.world == "nominal"
    assert spec.opts.backend_kwargs() == {"p_gain": 40.0}
    with pytest.raises(ParameterError, match=r"unknown trial option latency: the options are "
                                             r"gait, push_model, latency_ms"):
        TrialSpec("open_loop", options=(("latency", 10.0),))
    with pytest.raises(ParameterError, match="push_model = 'ball'"):
        TrialOptions.of([("push_model", "ball")])


def test_user_errors_survive_the_trip_back_from_a_worker_process():
    """A worker's ConfigError (or any PolarisError with its own constructor) comes back
    to the parent whole: once it broke the process pool instead of exiting 2."""
    import pickle

    from polaris_cli.errors import ConfigError, PolarisError, UnknownNameError

    for err in (ConfigError("p.json", "rl", "no policy", "pass --policy rl=FILE"),
                UnknownNameError("strategy", "nope", ["a", "b"])):
        back = pickle.loads(pickle.dumps(err))
        assert type(back) is type(err) and str(back) == str(err)
        assert isinstance(back, PolarisError) and back.exit_code == 2
        assert back.__dict__ == err.__dict__
