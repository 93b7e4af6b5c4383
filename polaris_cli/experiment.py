"""Evaluation protocols: which pushes, in which order, with which seeds; and results.

The thesis protocol (section 4): per surface, 4 directions x 3 release distances x N
pushes, conditions in random order.  Every strategy sees the *same* pushes (the same
conditions, push times and trial seeds): common random numbers make the comparison
between strategies fairer than independent draws would.  The seed of every trial is
derived from the evaluation seed, the surface and the trial's index, never from the
strategy or the executor, so results do not depend on ``--workers``.
"""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from polaris_cli.errors import ParameterError
from polaris_cli.executor import Executor
from polaris_cli.output import to_jsonable, write_atomic
from polaris_cli.stats import Rate, fit_logistic

THESIS_DISTANCES = (0.30, 0.40, 0.50)
THESIS_DIRECTIONS = ("front", "back", "left", "right")


@dataclass(frozen=True)
class TrialSpec:
    """Everything one push trial needs; picklable, so workers can run it."""

    strategy: str
    surface: str = "concrete"
    robot: str = "polaris"
    backend: str = "pybullet"
    direction: str = "front"  # side hit: a name, or degrees as text
    distance_m: float | None = 0.40  # pendulum release distance (thesis units: --dist/100)
    impulse_ns: float | None = None  # instead of a distance: the impulse, N*s
    seed: int = 0
    policy: str | None = None  # a trained policy file for learned strategies
    push_phase: float | None = None  # None: thesis timing (after two steps); else gait phase
    options: tuple[tuple[str, Any], ...] = ()  # backend/world options, recorded

    def option(self, key: str, default: Any = None) -> Any:
        return dict(self.options).get(key, default)


@dataclass(frozen=True)
class TrialResult:
    """How one push went, judged from simulator truth."""

    spec: TrialSpec
    success: bool  # survived and (took its recovery action, or never acts)
    survived: bool
    acted: bool  # the strategy returned a step plan that the gait executed
    fell_at: float | None  # s after the push started
    detected: str | None  # detector state name of the first event
    detect_latency: float | None  # s from push start to detection
    impulse_ns: float
    force_n: float
    angle_deg: float
    model_label: str = ""
    plan: tuple[dict[str, float], ...] = ()
    timeline: tuple[tuple[float, str], ...] = ()
    world: tuple[tuple[str, float], ...] = ()  # the randomised world actually used
    delivered_impulse_ns: float | None = None  # push model "pendulum": what the body gave

    def row(self) -> dict[str, Any]:
        """A flat CSV row."""
        return {
            "strategy": self.spec.strategy, "surface": self.spec.surface,
            "robot": self.spec.robot, "backend": self.spec.backend,
            "direction": self.spec.direction, "distance_m": self.spec.distance_m,
            "impulse_ns": round(self.impulse_ns, 5), "force_n": round(self.force_n, 4),
            "angle_deg": self.angle_deg, "seed": self.spec.seed, "success": int(self.success),
            "survived": int(self.survived), "acted": int(self.acted),
            "fell_at_s": self.fell_at, "detected": self.detected,
            "detect_latency_s": self.detect_latency, "push_phase": self.spec.push_phase,
            "delivered_impulse_ns": self.delivered_impulse_ns,
            **{f"world_{k}": v for k, v in self.world},
        }


# ------------------------------------------------------------------------ protocols


def trial_seed(seed: int, surface: str, index: int) -> int:
    """A trial's seed from the evaluation seed, the surface and the trial index."""
    tag = int.from_bytes(surface.encode()[:8].ljust(8, b"\0"), "little")
    ss = np.random.SeedSequence([seed, tag, index + 1])  # index -1 seeds the shuffle
    return int(ss.generate_state(1)[0])


def thesis_protocol(strategies: Sequence[str], surfaces: Sequence[str], n: int, seed: int,
                    robot: str = "polaris", backend: str = "pybullet",
                    directions: Sequence[str] = THESIS_DIRECTIONS,
                    distances: Sequence[float] = THESIS_DISTANCES,
                    policy: dict[str, str] | None = None,
                    options: tuple[tuple[str, Any], ...] = (),
                    any_angle: bool = False, random_phase: bool = False) -> list[TrialSpec]:
    """The thesis grid, shuffled per surface with ``seed``; the same pushes per strategy.

    Harder variants (each recorded in the spec): ``any_angle`` draws each push's side
    uniformly on the circle (the cell is the nearest named side), ``random_phase``
    pushes at a uniformly random phase of the gait cycle instead of right after two
    steps.
    """
    if n < 1:
        raise ParameterError(f"--pushes {n} must be >= 1")
    specs: list[TrialSpec] = []
    for surface in surfaces:
        cells = [(d, x) for d in directions for x in distances for _ in range(n)]
        rng = np.random.default_rng(trial_seed(seed, surface, -1))
        order = rng.permutation(len(cells))
        for idx, k in enumerate(order):
            d, x = cells[k]
            angle = rng.uniform(0.0, 360.0)
            phase = rng.uniform(0.0, 1.0)
            if any_angle:
                d = f"{angle:.1f}"
            for s in strategies:
                specs.append(TrialSpec(
                    strategy=s, surface=surface, robot=robot, backend=backend, direction=d,
                    distance_m=x, seed=trial_seed(seed, surface, idx),
                    policy=(policy or {}).get(s), push_phase=phase if random_phase else None,
                    options=options))
    return specs


def sweep_protocol(strategies: Sequence[str], surface: str, impulses: Sequence[float], n: int,
                   seed: int, robot: str = "polaris", backend: str = "pybullet",
                   directions: Sequence[str] = THESIS_DIRECTIONS,
                   policy: dict[str, str] | None = None,
                   options: tuple[tuple[str, Any], ...] = (),
                   random_phase: bool = False) -> list[TrialSpec]:
    """Pushes from harmless to hopeless: ``n`` per (direction, impulse level).

    With ``random_phase`` each push comes at a uniformly random phase of the gait
    cycle, so a level's success rate is a probability over the gait, not one outcome
    repeated (the simulator is deterministic but for sensor noise).
    """
    specs: list[TrialSpec] = []
    idx = 0
    rng = np.random.default_rng(trial_seed(seed, f"{surface}:phase", -1))
    for d in directions:
        for j in impulses:
            for _ in range(n):
                s_seed = trial_seed(seed, surface, 10_000_000 + idx)
                idx += 1
                phase = float(rng.uniform(0.0, 1.0))
                specs += [TrialSpec(strategy=s, surface=surface, robot=robot, backend=backend,
                                    direction=d, distance_m=None, impulse_ns=float(j),
                                    seed=s_seed, policy=(policy or {}).get(s),
                                    push_phase=phase if random_phase else None,
                                    options=options)
                          for s in strategies]
    return specs


def run_specs(specs: Sequence[TrialSpec], fn: Callable[[TrialSpec], TrialResult],
              executor: Executor,
              on_result: Callable[[TrialResult], None] | None = None) -> list[TrialResult]:
    """Run every trial; results come back in ``specs`` order whatever the executor."""
    out: list[TrialResult | None] = [None] * len(specs)
    for i, res in executor.imap(fn, specs):
        out[i] = res
        if on_result:
            on_result(res)
    return [r for r in out if r is not None]


# ------------------------------------------------------------------------ summaries


@dataclass
class CellTable:
    """One strategy on one surface: the thesis table (directions x distances)."""

    strategy: str
    surface: str
    cells: dict[str, dict[str, Rate]] = field(default_factory=dict)  # direction -> dist -> rate
    by_direction: dict[str, Rate] = field(default_factory=dict)
    overall: Rate = field(default_factory=lambda: Rate(0, 0))

    def to_dict(self) -> dict[str, Any]:
        return {
            "strategy": self.strategy, "surface": self.surface,
            "cells": {d: {x: r.to_dict() for x, r in row.items()} for d, row in self.cells.items()},
            "by_direction": {d: r.to_dict() for d, r in self.by_direction.items()},
            "overall": self.overall.to_dict(),
        }


def side_label(direction: str) -> str:
    """The named side of a direction ('front', or degrees as text -> nearest side)."""
    if direction in THESIS_DIRECTIONS:
        return direction
    from polaris_cli.push import parse_direction
    from polaris_cli.types import Direction

    return Direction.nearest(parse_direction(direction)).label


def dist_label(distance_m: float | None) -> str:
    return "-" if distance_m is None else f"{round(distance_m * 100):d}cm"


def tabulate(results: Iterable[TrialResult]) -> list[CellTable]:
    """Group results into thesis tables, one per (strategy, surface)."""
    groups: dict[tuple[str, str], list[TrialResult]] = {}
    for r in results:
        groups.setdefault((r.spec.strategy, r.spec.surface), []).append(r)
    tables = []
    for (strategy, surface), rs in groups.items():
        t = CellTable(strategy, surface)
        directions = sorted({side_label(r.spec.direction) for r in rs}, key=_direction_order)
        dists = sorted({dist_label(r.spec.distance_m) for r in rs})
        for d in directions:
            t.cells[d] = {}
            for x in dists:
                sel = [r for r in rs if side_label(r.spec.direction) == d
                       and dist_label(r.spec.distance_m) == x]
                if sel:
                    t.cells[d][x] = Rate(sum(r.success for r in sel), len(sel))
            sel = [r for r in rs if side_label(r.spec.direction) == d]
            t.by_direction[d] = Rate(sum(r.success for r in sel), len(sel))
        t.overall = Rate(sum(r.success for r in rs), len(rs))
        tables.append(t)
    return tables


def _direction_order(d: str) -> tuple[int, str]:
    order = {n: i for i, n in enumerate(THESIS_DIRECTIONS)}
    return (order.get(d, len(order)), d)


@dataclass(frozen=True)
class SurvivalCurve:
    """Success against impulse for one strategy and direction, with the logistic fit."""

    strategy: str
    direction: str
    impulses: tuple[float, ...]
    rates: tuple[Rate, ...]
    j50: float
    j90: float
    fit_a: float
    fit_b: float

    def to_dict(self) -> dict[str, Any]:
        return {"strategy": self.strategy, "direction": self.direction,
                "impulses_ns": list(self.impulses), "rates": [r.to_dict() for r in self.rates],
                "J50_ns": self.j50, "J90_ns": self.j90,
                "logistic": {"a": self.fit_a, "b": self.fit_b}}


def survival_curves(results: Iterable[TrialResult]) -> list[SurvivalCurve]:
    """A logistic fit of success on impulse per (strategy, direction)."""
    groups: dict[tuple[str, str], list[TrialResult]] = {}
    for r in results:
        groups.setdefault((r.spec.strategy, r.spec.direction), []).append(r)
    curves = []
    for (strategy, direction), rs in sorted(groups.items(),
                                            key=lambda kv: (kv[0][0], _direction_order(kv[0][1]))):
        x = np.array([r.impulse_ns for r in rs])
        y = np.array([r.success for r in rs], dtype=float)
        levels = sorted({round(v, 9) for v in x})
        rates = tuple(Rate(int(sum(y[np.isclose(x, lv)])), int(np.isclose(x, lv).sum()))
                      for lv in levels)
        if y.all() or not y.any():
            j50 = j90 = math.nan  # no transition inside the sweep: say so, do not extrapolate
            a = b = math.nan
        else:
            fit = fit_logistic(x, y)
            a, b = fit.a, fit.b
            # report J only inside the swept range: outside it the fit extrapolates
            j50, j90 = (v if levels[0] <= v <= levels[-1] else math.nan
                        for v in (fit.impulse_at(0.5), fit.impulse_at(0.9)))
        curves.append(SurvivalCurve(strategy, direction, tuple(levels), rates, j50, j90, a, b))
    return curves


# ------------------------------------------------------------------------ files


def provenance(**extra: Any) -> dict[str, Any]:
    """What every published figure records."""
    from polaris_cli import __version__

    return {"version": __version__, **extra}


def write_results(out_dir: Path, name: str, results: Sequence[TrialResult],
                  summary: dict[str, Any]) -> dict[str, Path]:
    """``<name>.json`` (summary + provenance) and ``<name>.csv`` (one row per trial)."""
    buf = io.StringIO()
    rows = [r.row() for r in results]
    if rows:
        w = csv.DictWriter(buf, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    paths = {
        "json": write_atomic(out_dir / f"{name}.json",
                             json.dumps(to_jsonable(summary), indent=2) + "\n"),
        "csv": write_atomic(out_dir / f"{name}.csv", buf.getvalue()),
    }
    return paths

