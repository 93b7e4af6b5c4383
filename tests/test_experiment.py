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
