"""Evaluation protocols: which pushes, in which order, with which seeds; and results.

The thesis protocol (section 4): per surface, 4 directions x 3 release distances x N
pushes, conditions in random order.  The three distances are the robot's pendulum's
(robot.toml ``[push]``, polaris_cli.push.robot_pendulum): the thesis's 30 / 40 / 50 cm
for a robot that declares none, Polaris included.  Every strategy sees the *same* pushes (the same
conditions, push times and trial seeds): common random numbers make the comparison
between strategies fairer than independent draws would.  The seed of every trial is
derived from the evaluation seed, the surface and the trial's index, never from the
strategy or the executor, so results do not depend on ``--workers``.
"""

from __future__ import annotations

import csv
import gzip
import io
import json
import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import numpy as np

from polaris_cli import __version__
from polaris_cli.detectors import TRIGGERS
from polaris_cli.errors import ConfigError, ParameterError, UnknownNameError
from polaris_cli.executor import Executor
from polaris_cli.output import to_jsonable, write_atomic
from polaris_cli.push import parse_direction, robot_pendulum
from polaris_cli.stats import Rate, fit_logistic, mcnemar_exact
from polaris_cli.types import Direction

#: sides of the thesis protocol; its release distances are types.THESIS_DISTANCES, a
#: robot's own are its pendulum's (:func:`protocol_distances`)
THESIS_DIRECTIONS = ("front", "back", "left", "right")


#: how a push is delivered: "force" (eqs. 3.27-3.32) | "pendulum" (the robot's pendulum body)
PUSH_MODELS = ("force", "pendulum")


@dataclass(frozen=True)
class TrialOptions:
    """A trial's options, typed: what ``TrialSpec.options`` (pairs, as recorded) means.

    Read through :attr:`TrialSpec.opts`; a key that is not a field here is refused when
    the spec is made (an option no code reads would be silently ignored otherwise, as
    ``--latency-ms`` once was).  The backend's own options are :data:`BACKEND` fields,
    passed to its constructor when set.
    """

    gait: str = "feedback"  # gait.GAIT_MODES
    push_model: str = "force"  # "force" (eqs. 3.27-3.32) | "pendulum" (the 2 kg body)
    latency_ms: float = 0.0  # IMU samples reach the controller this late
    world: str = "nominal"  # "random": a randomised world drawn from the trial seed
    detector: str = "accel"
    #: the detector event the strategy acts on (None: its own Strategy.trigger)
    trigger: str | None = None
    calibration: str | None = None  # an IMU calibration file; None: the usual lookup
    first_foot: str = "left"  # which foot the walk starts on
    push_after_cycles: float = 1.0  # two-step cycles walked before the push's cycle
    # the backend's constructor options (None: its default)
    imu_rate: float | None = None
    imu_model: str | None = None
    physics_hz: float | None = None
    torque_scale: Any = None  # per-servo factors on the torque envelope (diagnostics)
    p_gain: float | None = None
    d_gain: float | None = None
    #: where the servos' rotor inertia goes (MuJoCo: "joint", exact, or "link",
    #: pybullet's approximation; pybullet has "link" only): an engine comparison's knob
    armature: str | None = None
    #: which IMU unit a simulated trial reads (imu_noise.IMU_UNITS; None: "robot", the
    #: robot's one unit, the one its calibration measured; "trial", one per trial)
    imu_unit: str | None = None
    #: the P gain the gait's sag feed-forward assumes (None: the backend's); a diagnostic
    #: that holds the feed-forward while ``p_gain`` and ``torque_scale`` trade off
    sag_p_gain: float | None = None
    #: the serial backend's flags (port, baud, protocol, imu, imu_port; None: robot.toml's
    #: ``[serial]`` and the defaults): the real robot's walks (calibration, ``polaris walk``)
    serial: Any = None

    BACKEND = ("imu_rate", "imu_model", "physics_hz", "torque_scale", "p_gain", "d_gain",
               "armature", "imu_unit")

    def __post_init__(self) -> None:
        for key, allowed in (("push_model", PUSH_MODELS),
                             ("world", ("nominal", "random")),
                             ("trigger", (None, *TRIGGERS))):
            if getattr(self, key) not in allowed:
                raise ParameterError(f"trial option {key} = {getattr(self, key)!r}: give "
                                     f"one of {', '.join(a for a in allowed if a)}")

    def trigger_for(self, strategy: Any) -> str:
        """The detector event ``strategy`` acts on: this trial's ``trigger`` if set, else
        the strategy's own (``Strategy.trigger``)."""
        return self.trigger or strategy.trigger

    @classmethod
    def of(cls, pairs: Iterable[tuple[str, Any]]) -> TrialOptions:
        """From ``TrialSpec.options``; unknown keys are a ParameterError naming the valid."""
        d = dict(pairs)
        known = [f.name for f in fields(cls)]
        unknown = sorted(set(d) - set(known))
        if unknown:
            raise ParameterError(f"unknown trial option {', '.join(unknown)}: the options "
                                 f"are {', '.join(known)}")
        return cls(**d)

    def backend_kwargs(self) -> dict[str, Any]:
        """The backend constructor's options that are set."""
        return {k: getattr(self, k) for k in self.BACKEND if getattr(self, k) is not None}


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
    #: an operator's release: the rope let go this far from the nominal ``distance_m``
    #: (the table cell stays the nominal one), and the ball meets the torso this much
    #: higher than the usual contact point (m)
    release_offset_m: float = 0.0
    push_height_m: float = 0.0

    def __post_init__(self) -> None:
        TrialOptions.of(self.options)  # refuse an option no code would read, now

    @property
    def opts(self) -> TrialOptions:
        """The options, typed (:class:`TrialOptions`)."""
        return TrialOptions.of(self.options)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready; :meth:`from_dict` gives the same spec back."""
        d = {f.name: getattr(self, f.name) for f in fields(self)}
        d["options"] = dict(self.options)
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> TrialSpec:
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(d) - known)
        if unknown or "strategy" not in d:
            what = f"unknown keys {', '.join(unknown)}" if unknown else "no strategy"
            raise ParameterError(f"not a trial record: {what}")
        kw = dict(d)
        kw["options"] = tuple(sorted((kw.get("options") or {}).items()))
        return cls(**kw)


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
    calibration: str | None = None  # the IMU calibration file the detector used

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
            "release_offset_m": self.spec.release_offset_m,
            "push_height_m": self.spec.push_height_m,
            "delivered_impulse_ns": self.delivered_impulse_ns,
            **{f"world_{k}": v for k, v in self.world},
        }

    def to_record(self) -> dict[str, Any]:
        """Everything about the push, JSON-ready; :meth:`from_record` inverts it."""
        d = {f.name: getattr(self, f.name) for f in fields(self) if f.name != "spec"}
        d["timeline"] = [list(e) for e in self.timeline]
        d["world"] = dict(self.world)
        d["plan"] = [dict(p) for p in self.plan]
        return {"spec": self.spec.to_dict(), **d}

    @classmethod
    def from_record(cls, rec: dict[str, Any]) -> TrialResult:
        kw = {k: v for k, v in rec.items() if k in {f.name for f in fields(cls)}}
        if not isinstance(kw.get("spec"), dict) or "success" not in kw:
            raise ParameterError("not a trial record: it needs 'spec' and 'success'")
        kw["spec"] = TrialSpec.from_dict(kw["spec"])
        kw["timeline"] = tuple((float(t), str(e)) for t, e in kw.get("timeline", ()))
        kw["world"] = tuple(sorted((kw.get("world") or {}).items()))
        kw["plan"] = tuple(kw.get("plan", ()))
        for k in ("fell_at", "detect_latency"):  # JSON has no NaN: None stays None
            kw.setdefault(k, None)
        return cls(**kw)


# ------------------------------------------------------------------------ protocols


def trial_seed(seed: int, surface: str, index: int) -> int:
    """A trial's seed from the evaluation seed, the surface and the trial index."""
    tag = int.from_bytes(surface.encode()[:8].ljust(8, b"\0"), "little")
    ss = np.random.SeedSequence([seed, tag, index + 1])  # index -1 seeds the shuffle
    return int(ss.generate_state(1)[0])


#: how pushes are timed and released: ``random`` (default) as an operator releases a
#: pendulum, ``fixed`` the thesis-exact single moment right after two steps
PHASES = ("random", "fixed")
#: an operator's spread (uniform, ±): release distance and contact height, m
RELEASE_SPREAD_M = 0.01
HEIGHT_SPREAD_M = 0.02


def check_phase(phase: str) -> str:
    """``--phase`` names one of :data:`PHASES` (exit 2 otherwise)."""

    if phase not in PHASES:
        raise UnknownNameError("push phase mode", phase, PHASES)
    return phase


def operator_release(seed: int, by_distance: bool) -> tuple[float, float, float]:
    """(gait phase in [0, 1), release offset m, contact height m) of one push, from its
    trial seed, so a record re-runs alone.  A person cannot time a pendulum to the
    millisecond nor aim it to the centimetre: the push arrives at a uniformly random
    phase of the two-step cycle that follows the first two steps, released within
    ±1 cm of the nominal distance (pushes given as an impulse have none) and hitting
    within ±2 cm of the usual height."""
    rng = np.random.default_rng([seed, 0x0BE7])
    phase = float(rng.uniform(0.0, 1.0))
    offset = float(rng.uniform(-RELEASE_SPREAD_M, RELEASE_SPREAD_M))
    height = float(rng.uniform(-HEIGHT_SPREAD_M, HEIGHT_SPREAD_M))
    return phase, offset if by_distance else 0.0, height


def released(spec: TrialSpec, phase: str) -> TrialSpec:
    """``spec`` as the ``phase`` mode releases it (``fixed``: unchanged)."""
    if check_phase(phase) == "fixed":
        return spec
    ph, off, h = operator_release(spec.seed, spec.distance_m is not None)
    return replace(spec, push_phase=ph, release_offset_m=off, push_height_m=h)


def protocol_distances(robot: str) -> tuple[float, float, float]:
    """The protocol's three release distances (m) for ``robot`` (a name or folder): its
    pendulum's (robot.toml ``[push] distances_m``), else the thesis's 0.30 / 0.40 / 0.50."""

    return robot_pendulum(robot).distances


def thesis_protocol(strategies: Sequence[str], surfaces: Sequence[str], n: int, seed: int,
                    robot: str = "polaris", backend: str = "pybullet",
                    directions: Sequence[str] = THESIS_DIRECTIONS,
                    distances: Sequence[float] | None = None,
                    policy: dict[str, str] | None = None,
                    options: tuple[tuple[str, Any], ...] = (),
                    any_angle: bool = False, phase: str = "random") -> list[TrialSpec]:
    """The thesis grid, shuffled per surface with ``seed``; the same pushes per strategy.

    ``distances`` default: the robot's (:func:`protocol_distances`; 30 / 40 / 50 cm on
    Polaris and on any robot without robot.toml ``[push]``).

    ``phase`` ``random`` (default) releases each push as an operator would
    (:func:`operator_release`), ``fixed`` at the thesis's one moment.  ``any_angle``
    draws each push's side uniformly on the circle (the cell is the nearest named
    side).  Everything drawn is in the spec, so it is recorded.
    """
    if n < 1:
        raise ParameterError(f"--pushes {n} must be >= 1")
    check_phase(phase)
    if distances is None:
        distances = protocol_distances(robot)
    specs: list[TrialSpec] = []
    for surface in surfaces:
        cells = [(d, x) for d in directions for x in distances for _ in range(n)]
        rng = np.random.default_rng(trial_seed(seed, surface, -1))
        order = rng.permutation(len(cells))
        for idx, k in enumerate(order):
            d, x = cells[k]
            angle = rng.uniform(0.0, 360.0)
            if any_angle:
                d = f"{angle:.1f}"
            base = released(TrialSpec(strategy="", surface=surface, robot=robot,
                                        backend=backend, direction=d, distance_m=x,
                                        seed=trial_seed(seed, surface, idx),
                                        options=options), phase)
            specs += [replace(base, strategy=s, policy=(policy or {}).get(s))
                      for s in strategies]
    return specs


def sweep_protocol(strategies: Sequence[str], surface: str, impulses: Sequence[float], n: int,
                   seed: int, robot: str = "polaris", backend: str = "pybullet",
                   directions: Sequence[str] = THESIS_DIRECTIONS,
                   policy: dict[str, str] | None = None,
                   options: tuple[tuple[str, Any], ...] = (),
                   phase: str = "random") -> list[TrialSpec]:
    """Pushes from harmless to hopeless: ``n`` per (direction, impulse level).

    With ``phase`` ``random`` (default) each push comes at a uniformly random phase of
    the gait cycle and height (:func:`operator_release`), so a level's success rate is
    a probability over the gait, not one outcome repeated (the simulator is
    deterministic but for sensor noise).
    """
    if n < 1:
        raise ParameterError(f"--pushes {n} must be >= 1")
    check_phase(phase)
    specs: list[TrialSpec] = []
    idx = 0
    for d in directions:
        for j in impulses:
            for _ in range(n):
                base = released(TrialSpec(
                    strategy="", surface=surface, robot=robot, backend=backend, direction=d,
                    distance_m=None, impulse_ns=float(j),
                    seed=trial_seed(seed, surface, 10_000_000 + idx), options=options), phase)
                idx += 1
                specs += [replace(base, strategy=s, policy=(policy or {}).get(s))
                          for s in strategies]
    return specs


class Interrupted(Exception):
    """Ctrl-C during :func:`run_specs` (or, with ``stop_on``, a device that stopped):
    the results that finished, by protocol index, and the cause."""

    def __init__(self, done: dict[int, TrialResult], cause: BaseException | None = None) -> None:
        super().__init__(f"interrupted after {len(done)} trials")
        self.done, self.cause = done, cause


def run_specs(specs: Sequence[TrialSpec], fn: Callable[[TrialSpec], TrialResult],
              executor: Executor,
              on_result: Callable[[TrialResult], None] | None = None,
              done: dict[int, TrialResult] | None = None,
              stop_on: tuple[type[BaseException], ...] = ()) -> list[TrialResult]:
    """Run every trial; results come back in ``specs`` order whatever the executor.

    ``done``: results already at hand by index (``--resume``), not run again.  On
    Ctrl-C, or an exception of a ``stop_on`` type (a real robot's bus or battery),
    :class:`Interrupted` carries every finished result (``done`` included).
    """
    out: dict[int, TrialResult] = dict(done or {})
    todo = [i for i in range(len(specs)) if i not in out]
    try:
        for j, res in executor.imap(fn, [specs[i] for i in todo]):
            out[todo[j]] = res
            if on_result:
                on_result(res)
    except KeyboardInterrupt:
        raise Interrupted(out) from None
    except stop_on as exc:
        raise Interrupted(out, exc) from exc
    return [out[i] for i in range(len(specs))]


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


@dataclass(frozen=True)
class PairedComparison:
    """Two strategies over the pushes both saw on one surface (McNemar's table)."""

    surface: str
    a: str
    b: str
    n: int
    both: int  # both recovered
    a_only: int  # a recovered, b did not
    b_only: int
    neither: int
    p_value: float  # exact McNemar, two-sided

    @property
    def winner(self) -> str | None:
        """The strategy that recovers more of the discordant pushes, where p < 0.05."""
        if self.p_value >= 0.05:
            return None
        return self.a if self.a_only > self.b_only else self.b

    @property
    def verdict(self) -> str:
        """"A beats B" only where p < 0.05; otherwise no difference shown."""
        w = self.winner
        if w is None:
            return "no difference shown"
        return f"{w} beats {self.b if w == self.a else self.a}"

    def to_dict(self) -> dict[str, Any]:
        return {"surface": self.surface, "a": self.a, "b": self.b, "n_pairs": self.n,
                "both": self.both, "a_only": self.a_only, "b_only": self.b_only,
                "neither": self.neither, "p_value": self.p_value, "verdict": self.verdict}


def push_key(spec: TrialSpec) -> tuple[Any, ...]:
    """What makes two trials the same push whatever the strategy."""
    return (spec.surface, spec.seed, spec.direction, spec.distance_m, spec.impulse_ns)


def paired_comparisons(results: Iterable[TrialResult]) -> list[PairedComparison]:
    """Every pair of strategies on every surface, over the pushes both saw.

    The protocols give every strategy the same pushes (seeds, phases, releases), so
    the comparison is paired: only discordant pushes (one recovered, the other not)
    carry evidence, and the exact McNemar test turns them into a p-value.
    """
    from itertools import combinations


    outcome: dict[tuple[str, str], dict[tuple[Any, ...], bool]] = {}
    for r in results:
        outcome.setdefault((r.spec.surface, r.spec.strategy), {})[push_key(r.spec)] = r.success
    out = []
    surfaces = list(dict.fromkeys(s for s, _ in outcome))
    for surf in surfaces:
        strategies = [st for s, st in outcome if s == surf]
        for a, b in combinations(strategies, 2):
            oa, ob = outcome[(surf, a)], outcome[(surf, b)]
            keys = [k for k in oa if k in ob]
            both = sum(oa[k] and ob[k] for k in keys)
            a_only = sum(oa[k] and not ob[k] for k in keys)
            b_only = sum(ob[k] and not oa[k] for k in keys)
            out.append(PairedComparison(surf, a, b, len(keys), both, a_only, b_only,
                                        len(keys) - both - a_only - b_only,
                                        mcnemar_exact(a_only, b_only)))
    return out


def push_sizes(impulses_ns: Iterable[float], mass: float, omega: float) -> list[dict[str, float]]:
    """A push as another robot can compare it: Δv = J / m (m/s) and the capture point's
    jump Δv / ω (m); ``mass`` kg and ``omega`` 1/s are the robot's (bounds.robot_bounds)."""
    return [{"impulse_ns": j, "dv_m_s": j / mass, "cp_offset_m": j / mass / omega}
            for j in impulses_ns]


def mixed_cells(results: Iterable[TrialResult]) -> int:
    """Cells (strategy, surface, side, distance) whose pushes neither all succeeded nor
    all failed: how many cells carry more than one outcome's information."""
    cells: dict[tuple[Any, ...], set[bool]] = {}
    for r in results:
        key = (r.spec.strategy, r.spec.surface, side_label(r.spec.direction),
               dist_label(r.spec.distance_m) if r.spec.distance_m is not None else
               r.spec.impulse_ns)
        cells.setdefault(key, set()).add(r.success)
    return sum(len(v) == 2 for v in cells.values())


# ------------------------------------------------------------------------ files


def provenance(**extra: Any) -> dict[str, Any]:
    """What every published figure records."""

    return {"version": __version__, **extra}


def write_results(out_dir: Path, name: str, results: Sequence[TrialResult],
                  summary: dict[str, Any], indices: Sequence[int] | None = None,
                  scale: tuple[float, float] | None = None) -> dict[str, Path]:
    """``<name>.json`` (summary + provenance), ``<name>.csv`` (one row per trial) and
    ``<name>.jsonl`` (one full record per trial: :func:`load_records` reads it back,
    ``polaris push --replay <name>.jsonl:INDEX`` re-runs one).

    ``indices``: each result's position in the protocol (default 0, 1, ...);
    ``scale``: the robot's (mass kg, ω 1/s), to add Δv and the capture-point jump.
    """
    idx = list(range(len(results))) if indices is None else list(indices)
    buf = io.StringIO()
    rows = [r.row() for r in results]
    if rows:
        w = csv.DictWriter(buf, fieldnames=list(dict.fromkeys(k for r in rows for k in r)))
        w.writeheader()
        w.writerows(rows)
    jsonl = out_dir / f"{name}.jsonl"
    lines = []
    for i, r in zip(idx, results, strict=True):
        rec: dict[str, Any] = {"index": i, **r.to_record()}
        if scale is not None:
            size = push_sizes([r.impulse_ns], *scale)[0]
            rec["dv_m_s"], rec["cp_offset_m"] = size["dv_m_s"], size["cp_offset_m"]
        rec["replay"] = f"polaris push --replay {jsonl}:{i}"
        lines.append(json.dumps(to_jsonable(rec)))
    paths = {
        "json": write_atomic(out_dir / f"{name}.json",
                             json.dumps(to_jsonable(summary), indent=2) + "\n"),
        "csv": write_atomic(out_dir / f"{name}.csv", buf.getvalue()),
        "records": write_atomic(jsonl, "".join(line + "\n" for line in lines)),
    }
    return paths


def load_records(path: Path | str) -> dict[int, TrialResult]:
    """The records of an eval's ``.jsonl`` (or the ``.jsonl.gz`` results/ ships) by
    protocol index (exit 2 on a bad file)."""

    path = Path(path)
    try:
        raw = path.read_bytes()
        text = (gzip.decompress(raw) if raw[:2] == b"\x1f\x8b" else raw).decode()
    except OSError as exc:
        raise ConfigError(path, None, f"cannot read it ({exc.strerror or exc})",
                          "give the .jsonl an eval wrote") from None
    except (UnicodeDecodeError, EOFError) as exc:
        raise ConfigError(path, None, f"not text records ({exc.__class__.__name__})",
                          "give the .jsonl (or .jsonl.gz) an eval wrote") from None
    out: dict[int, TrialResult] = {}
    for n, line in enumerate(text.splitlines(), 1):
        if not line.strip():
            continue
        try:
            rec = json.loads(line)
            out[int(rec["index"])] = TrialResult.from_record(rec)
        except (ValueError, KeyError, TypeError, ParameterError) as exc:
            raise ConfigError(path, f"line {n}", f"not a trial record ({exc})",
                              "give the .jsonl an eval wrote") from None
    return out
