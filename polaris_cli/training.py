"""The training driver of ``polaris train``: rounds of pushes, checkpoints, resume.

Stages (``state["stage"]``):

``rl``      Q-learning of every model against simulated pushes (polaris_cli.qlearning).
            Each *round*, every unfinished model proposes up to ``batch`` actions from
            its current tables (fixed model order); the round's trials run in parallel
            on the executor; the outcomes are applied in proposal order.  ``batch`` is
            a setting, not the worker count, so ``--workers`` changes speed only.
``net``     (drl) the reward network per (model, step) on that model's trials, 20%
            held out (deterministic split) to measure accuracy on real outcomes.
``verify``  (drl) Q-learning reset and retrained per model with the network as
            reward (p >= threshold -> +100, else -100); with ``verify_share`` > 0 (our
            default, not the thesis's) the best ``verify_candidates`` first steps it
            ranks, and the RL plan, are each re-tested with real pushes and the plan
            with the highest Wilson lower bound is kept.
``done``

Training trials bypass the push detector (``run_trial(forced_plan=...)``): the plan
reaches the gait ``delay`` s (0.05) after the push starts, as a correctly detecting
IMU would deliver it, so a miscalibrated detector cannot corrupt the labels.  The
evaluated strategies use the ordinary ``react()`` path.

Every push's seed and surface derive from (seed, model, step, iteration), and every
decision's generator likewise (``qlearning.iteration_rng``); the checkpoint, written
atomically after each round, is JSON of the tables and counters.  Resuming from it
replays nothing and draws nothing differently, so an interrupted-and-resumed run ends
with the same policy as an uninterrupted one.
"""

from __future__ import annotations

import json
import sys
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from polaris_cli import reward_net as netmod
from polaris_cli.cmp_table import apply_deltas, table_robot
from polaris_cli.errors import KinematicsError, ParameterError, PolicyError, RunInterrupted
from polaris_cli.experiment import TrialSpec, check_phase, released
from polaris_cli.output import write_atomic
from polaris_cli.plugins import get_registry
from polaris_cli.qlearning import (
    Grid,
    ModelLearner,
    Proposal,
    QConfig,
    iteration_rng,
    model_keys,
    split_key,
)
from polaris_cli.robot import load_robot
from polaris_cli.stepout import FIRST_FOOT_RULES, first_foot
from polaris_cli.training_drl import train_nets, verify
from polaris_cli.training_outputs import finish
from polaris_cli.trial import run_trial
from polaris_cli.types import Direction, State, Strength, WalkParams
from polaris_cli.types import StepPlan as _SP
from polaris_cli.types import WalkParams as _WP

CHECKPOINT_FORMAT = "polaris-train-checkpoint"
CHECKPOINT_VERSION = 1


@dataclass(frozen=True)
class TrainConfig:
    """Everything that decides the result (``workers`` does not)."""

    strategy: str = "rl"
    robot: str = "polaris"
    surfaces: tuple[str, ...] = ("concrete", "turf")
    backend: str = "pybullet"
    seed: int = 0
    budget: int = 1800  # simulated pushes in all (drl: RL stage + verification)
    iterations: int | None = None  # per model (both steps); None: budget / models
    batch: int = 4  # proposals per model per round
    mirror: bool = False  # learn right pushes, mirror them for left pushes
    per_surface: bool = False  # a model per (surface, push state), not per push state
    window: float = 3.0  # s after the push judged (as in evaluation)
    delay: float = 0.05  # s after push start the plan reaches the gait
    #: "fixed": every training push at the thesis's one moment; "random": released as
    #: ``polaris eval`` releases them (experiment.operator_release), so a plan must work
    #: at any gait phase
    phase: str = "fixed"
    step1_share: float = 0.6  # of a model's iterations spent on step 1
    #: which foot steps first (stepout.first_foot): "thesis" (§3.4.3) or "lateral" (side
    #: hits: the foot the robot is pushed toward, which the feedback gait puts out at once)
    first_foot: str = "thesis"
    q: QConfig = field(default_factory=QConfig)
    # drl
    net: dict[str, Any] = field(default_factory=dict)  # NetConfig fields
    drl_q: QConfig = field(default_factory=QConfig)
    drl_iterations: int = 10_500  # net-rewarded Q-learning iterations per model and step
    drl_threshold: float = 0.9  # p >= threshold -> +reward (thesis 0.9)
    verify_share: float = 0.2  # of the budget spent re-testing DRL candidates (0 = thesis)
    verify_candidates: int = 3
    holdout: float = 0.2  # of each model's trials held out to test the net

    def to_json(self) -> dict[str, Any]:
        d = asdict(self)
        d["surfaces"] = list(self.surfaces)
        return d

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> TrainConfig:
        d = dict(d)
        d["surfaces"] = tuple(d["surfaces"])
        d["q"] = QConfig(**d["q"])
        d["drl_q"] = QConfig(**d["drl_q"])
        return cls(**d)


def presets() -> dict[str, TrainConfig]:
    """``thesis``: §3.4.5 as written.  ``fast``: our default (see the README)."""
    thesis_q = QConfig(levels=11, n_explore=500, alpha=0.05, gamma=0.9, epsilon=0.05,
                       replay=0.25, start_box=1.0, include_nominal=False, early_stop=0)
    fast_q = QConfig(levels=11, n_explore=16, alpha=0.05, gamma=0.9, epsilon=0.05,
                     replay=0.35, start_box=0.3, include_nominal=True, include_cmp=True,
                     early_stop=12, widen=True)
    return {
        "thesis": TrainConfig(q=thesis_q, drl_q=thesis_q, iterations=10_000, batch=1,
                              mirror=False, net=asdict(netmod.THESIS_NET), verify_share=0.0,
                              drl_iterations=10_500),
        "fast": TrainConfig(q=fast_q, drl_q=replace(fast_q, n_explore=500, start_box=0.6),
                            iterations=None, batch=4, mirror=False, per_surface=True,
                            budget=3600, net=asdict(netmod.DEFAULT_NET),
                            verify_share=0.2, drl_iterations=3000, step1_share=0.7,
                            phase="random", first_foot="lateral"),
    }


# --------------------------------------------------------------------------- trials


def train_trial(item: tuple[Any, list[list[float]], str, float, float]) -> bool:
    """Worker: one push with a forced plan; True if it recovered (top-level: picklable).
    Public: the cmp plugin's tuner (``polaris tune-cmp``) runs its pushes through it too."""

    spec, steps, foot, window, delay = item
    # as the table strategies play their plans (types.StepPlan.interrupt)
    plan = _SP(tuple(_WP.from_array(np.array(s)) for s in steps), foot, note="training",
               interrupt=False)
    try:
        return bool(run_trial(spec, window=window, forced_plan=plan, forced_delay=delay).success)
    except KinematicsError:  # a step the legs cannot reach mid-fall: a failed action
        return False  # (any other error is a configuration problem, never a fall)


class TrainingInterrupted(RunInterrupted):
    """Ctrl-C: the checkpoint of the last complete round is on disk."""


@dataclass
class Trainer:
    """One training run; ``state`` is what the checkpoint holds."""

    cfg: TrainConfig
    out_dir: Path
    state: dict[str, Any] = field(default_factory=dict)
    wall_s: float = 0.0

    # ---------------------------------------------------------------- setup
    def __post_init__(self) -> None:

        self.robot = load_robot(self.cfg.robot)
        self.grid = Grid.for_robot(self.robot, self.cfg.q.levels, self.cfg.q.start_box)
        self.keys = model_keys(self.cfg.mirror)
        if self.split_surfaces:
            self.keys = [f"{g}/{k}" for g in self.cfg.surfaces for k in self.keys]
        self._check_budget()
        if not self.state:
            self.state = self._fresh()
        self.learners = {d["key"]: ModelLearner.from_json(d) for d in self.state["models"]}

    @property
    def split_surfaces(self) -> bool:
        """Models keyed ``<surface>/<push state>`` (``per_surface`` and two or more)."""
        return self.cfg.per_surface and len(self.cfg.surfaces) > 1

    @staticmethod
    def parts(key: str) -> tuple[str | None, str]:
        """'turf/front-light' -> ('turf', 'front-light'); 'front-light' -> (None, ...)."""
        surface, _, state = key.rpartition("/")
        return surface or None, state

    @property
    def policy_path(self) -> Path:
        return self.out_dir / f"{self.cfg.strategy}.json"

    @property
    def checkpoint_path(self) -> Path:
        return self.out_dir / f"{self.cfg.strategy}.ckpt.json"

    @property
    def curve_path(self) -> Path:
        return self.out_dir / f"{self.cfg.strategy}.curve.png"

    def _verify_need(self) -> int:
        """Pushes kept for re-testing DRL candidates: the share, but at least one per plan
        re-tested (each model's candidates and its RL plan), so the budget is a limit."""
        if self.cfg.strategy != "drl" or self.cfg.verify_share <= 0:
            return 0
        return max(int(round(self.cfg.budget * self.cfg.verify_share)),
                   len(self.keys) * (self.cfg.verify_candidates + 1))

    def _rl_budget(self) -> int:
        return self.cfg.budget - self._verify_need()

    def _check_budget(self) -> None:
        """The budget must cover the smallest run: never spend more than it says."""
        n = len(self.keys)
        per = 2  # the fewest pushes a model is given (``_fresh``); more are capped by budget
        if self._rl_budget() < per * n:
            need = per * n + (n * (self.cfg.verify_candidates + 1)
                              if self._verify_need() else 0)
            raise ParameterError(
                f"--budget {self.cfg.budget}: {n} models need at least {need} pushes ({per} "
                "per model in the RL stage" + (f", {need - per * n} to re-test the DRL "
                                                "candidates" if need > per * n else "")
                + f"); give --budget >= {need}, fewer --surface, or --one-model")

    def _fresh(self) -> dict[str, Any]:
        n = len(self.keys)
        per = self.cfg.iterations if self.cfg.iterations else max(2, self._rl_budget() // n)
        c1 = max(1, int(round(per * self.cfg.step1_share)))
        caps = (c1, max(0, per - c1))
        models = [ModelLearner(k, i, caps).to_json() for i, k in enumerate(self.keys)]
        return {"format": CHECKPOINT_FORMAT, "version": CHECKPOINT_VERSION,
                "config": self.cfg.to_json(), "stage": "rl", "round": 0, "pushes": 0,
                "models": models, "curve": [], "log": {k: [] for k in self.keys},
                "net": {}, "verify": {}, "wall_s": 0.0}

    # ---------------------------------------------------------------- checkpoints
    def save(self) -> Path:

        self.state["models"] = [self.learners[k].to_json() for k in self.keys]
        self.state["wall_s"] = round(self.wall_s, 3)
        return write_atomic(self.checkpoint_path, json.dumps(self.state) + "\n")

    @classmethod
    def resume(cls, cfg: TrainConfig, out_dir: Path) -> Trainer:
        path = out_dir / f"{cfg.strategy}.ckpt.json"
        fix = "start afresh without --resume, or give the --out of the interrupted run"
        try:
            state = json.loads(path.read_text())
        except FileNotFoundError:
            raise PolicyError(path, None, "no checkpoint to resume", fix) from None
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise PolicyError(path, None, f"corrupt or truncated checkpoint ({exc})",
                              fix) from None
        if not isinstance(state, dict) or state.get("format") != CHECKPOINT_FORMAT:
            raise PolicyError(path, "format", f"not a {CHECKPOINT_FORMAT} file", fix)
        if state.get("version") != CHECKPOINT_VERSION:
            raise PolicyError(path, "version", f"{state.get('version')!r} unsupported", fix)
        saved = state.get("config")
        if saved != cfg.to_json():
            diff = sorted(k for k in cfg.to_json() if (saved or {}).get(k) != cfg.to_json()[k])
            raise PolicyError(path, "config", f"settings differ from the checkpoint's "
                                              f"({', '.join(diff)})",
                              "resume with the same flags (only --workers may change)")
        try:
            t = cls(cfg, out_dir, state)
        except (KeyError, TypeError, ValueError) as exc:
            raise PolicyError(path, "models", f"malformed checkpoint ({exc})", fix) from None
        t.wall_s = float(state.get("wall_s", 0.0))
        return t

    # ---------------------------------------------------------------- plans
    def push_state(self, key: str) -> State:
        d, s = self.parts(key)[1].split("-")
        return State("push", Direction[d.upper()], Strength[s.upper()])

    def item(self, key: str, prop_row: int, iteration: int, first: tuple[int, ...],
              second: tuple[int, ...], stream: int = 0) -> tuple[Any, ...]:
        m = self.learners[key]
        rng = iteration_rng(self.cfg.seed, m.index, prop_row, iteration, 100 + stream)
        surface = self.cfg.surfaces[int(rng.integers(len(self.cfg.surfaces)))]
        seed = int(rng.integers(2**31 - 1))
        own, state = self.parts(key)
        surface = own or surface  # the same draws either way; a surface's model, its ground
        direction, dist = split_key(state, self.robot)  # the robot's pendulum's distance
        spec = released(TrialSpec(strategy="random", surface=surface, robot=self.cfg.robot,
                                  backend=self.cfg.backend, direction=direction,
                                  distance_m=dist, seed=seed), self.cfg.phase)
        steps = [self.grid.values(first).tolist(), self.grid.values(second).tolist()]
        return (spec, steps, first_foot(self.push_state(key), self.cfg.first_foot),
                self.cfg.window, self.cfg.delay)

    def starts(self, key: str) -> tuple[list[tuple[int, ...]], list[tuple[int, ...]]]:
        """Warm starts per row: the CMP table's steps and/or the nominal walk, snapped."""
        cache = self.__dict__.setdefault("_starts_cache", {})
        if key not in cache:
            cache[key] = self._starts(key)
        return cache[key]

    def _starts(self, key: str) -> tuple[list[tuple[int, ...]], list[tuple[int, ...]]]:
        nominal = tuple(int(v) for v in self.grid.nominal)
        rows: tuple[list[tuple[int, ...]], list[tuple[int, ...]]] = ([], [])
        table = self._cmp_table() if self.cfg.q.include_cmp else None
        if table is not None:
            entry = table.get(self.parts(key)[1], ({}, {}))
            for row in (0, 1):
                d = entry[row] if row < len(entry) else {}
                rows[row].append(tuple(int(v) for v in self.grid.nearest(
                    apply_deltas(self.robot, d).to_array())))
        if self.cfg.q.include_nominal:
            for row in (0, 1):
                if nominal not in rows[row]:
                    rows[row].append(nominal)
        return rows

    def _cmp_table(self) -> dict[str, Any] | None:
        """The table the registered ``cmp`` strategy plays by default (the core reads the
        format, the plugin owns the file), read once; None, said in one line on stderr,
        when its ``[meta] robot`` is another robot (the cmp strategy refuses it at reset,
        so it is no warm start for this one: its steps were tuned for that robot)."""
        if "_cmp_cache" not in self.__dict__:
            strategy = get_registry().get("strategy", "cmp")()
            made_for = getattr(strategy, "made_for", None)
            path = getattr(strategy, "table_path", None)
            if made_for is None and path is not None:
                made_for = table_robot(Path(path))
            table = strategy.table
            if made_for and made_for != self.robot.name:
                then = ("starts from the nominal walk" if self.cfg.q.include_nominal
                        else "explores without it")
                where = f" {path}" if path else ""
                print(f"polaris: warning: no CMP warm start: the cmp table{where} is "
                      f"for robot {made_for!r}, not {self.robot.name!r}, so training {then} "
                      f"(`polaris tune-cmp --robot {self.robot.name}` writes one for it)",
                      file=sys.stderr)
                table = None
            self.__dict__["_cmp_cache"] = table
        return self.__dict__["_cmp_cache"]

    def rl_plans(self) -> dict[str, tuple[tuple[int, ...], tuple[int, ...]]]:
        return {k: self.learners[k].plan_actions(self.grid) for k in self.keys}

    # ---------------------------------------------------------------- the loop
    def run(self, executor: Any, on_round: Callable[[Trainer, int, int], None] | None = None,
            stop_after_rounds: int | None = None) -> dict[str, Any]:
        """Train to the end (or raise TrainingInterrupted with the checkpoint saved)."""
        rounds_here = 0
        t_start = time.perf_counter() - self.wall_s
        if not self.checkpoint_path.exists():
            self.save()  # round 0: Ctrl-C in the first round leaves something to resume
        try:
            while self.state["stage"] == "rl":
                if stop_after_rounds is not None and rounds_here >= stop_after_rounds:
                    raise KeyboardInterrupt
                props = self._rl_round_proposals()
                if not props:
                    self.state["stage"] = "net" if self.cfg.strategy == "drl" else "done"
                    self.save()
                    break
                items = [self.item(p.model, p.row, p.iteration, p.first, p.second)
                         for p in props]
                outcomes = self.run_items(executor, items)
                for p, ok in zip(props, outcomes, strict=True):
                    self.learners[p.model].learn(p, ok, self.cfg.q, self.grid)
                    self.state["log"][p.model].append(
                        [p.row, list(p.first), list(p.second), int(ok)])
                for m in self.learners.values():
                    m.advance(self.grid, self.cfg.q)
                self.state["pushes"] += len(props)
                self.state["round"] += 1
                self.state["curve"].append([self.state["pushes"], len(props), int(sum(outcomes))])
                self.wall_s = time.perf_counter() - t_start
                self.save()
                rounds_here += 1
                if on_round:
                    on_round(self, len(props), int(sum(outcomes)))
            if self.state["stage"] == "net":
                train_nets(self)
                self.state["stage"] = "verify"
                self.save()
            if self.state["stage"] == "verify":
                verify(self, executor, on_round)
                self.state["stage"] = "done"
                self.wall_s = time.perf_counter() - t_start
                self.save()
        except KeyboardInterrupt:
            raise TrainingInterrupted(
                f"interrupted; checkpoint of round {self.state['round']} "
                f"({self.state['pushes']} pushes) in {self.checkpoint_path}; continue with "
                f"the same flags and --resume") from None
        self.wall_s = time.perf_counter() - t_start
        return finish(self)

    def _rl_round_proposals(self) -> list[Proposal]:
        budget = self._rl_budget() - self.state["pushes"]
        props: list[Proposal] = []
        for k in self.keys:
            m = self.learners[k]
            if budget - len(props) <= 0:
                break
            props += m.propose(min(self.cfg.batch, budget - len(props)), self.grid,
                               self.cfg.q, self.cfg.seed, self.starts(k))
        return props

    @staticmethod
    def run_items(executor: Any, items: list[Any]) -> list[bool]:
        out: list[bool] = [False] * len(items)
        for i, ok in executor.imap(train_trial, items):
            out[i] = bool(ok)
        return out

def check_config(cfg: TrainConfig) -> TrainConfig:
    if cfg.strategy not in ("rl", "drl"):
        raise ParameterError(f"--strategy {cfg.strategy!r}: choose rl or drl")
    if cfg.budget < 1:
        raise ParameterError(f"--budget {cfg.budget} must be >= 1")

    check_phase(cfg.phase)
    if cfg.iterations is not None and cfg.iterations < 2:
        raise ParameterError(f"--iterations {cfg.iterations} must be >= 2")
    if not cfg.surfaces or len(set(cfg.surfaces)) != len(cfg.surfaces):
        raise ParameterError(f"--surface {','.join(cfg.surfaces)!r}: name each surface once")
    if cfg.batch < 1:
        raise ParameterError(f"--batch {cfg.batch} must be >= 1")
    if not 0 <= cfg.verify_share < 1:
        raise ParameterError(f"--verify-share {cfg.verify_share} must be in [0, 1)")
    if not 0 < cfg.step1_share <= 1:
        raise ParameterError(f"--step1-share {cfg.step1_share} must be in (0, 1]")
    if cfg.first_foot not in FIRST_FOOT_RULES:
        raise ParameterError(f"--first-foot {cfg.first_foot}: use one of "
                             f"{', '.join(FIRST_FOOT_RULES)}")
    cfg.q.validate()
    cfg.drl_q.validate()
    _ = WalkParams
    return cfg
