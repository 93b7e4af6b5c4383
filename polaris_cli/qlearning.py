"""The Q-learning core shared by the ``rl`` and ``drl`` step-out strategies (§3.4.5.2).

One *model* per push condition (direction x release distance).  Each model is a
look-up table with two state rows, the thesis's two learned steps (row 0: the first
step, which absorbs the push; row 1: the second, which relieves the servos), and one
column per *action* tried so far.  An action is a vector of nine integer *levels*, one
per Table 3.4 parameter, ``levels`` evenly spaced values across the robot's range.

Learning a model, step 1 then step 2 (thesis order):

* exploration: the first ``n_explore`` iterations of a step draw uniform random
  actions inside the *start box* (the robot's full ranges for the thesis; a box of
  ``start_box`` x each range around the robot's nominal walk for our default, §5.4
  "smaller starting ranges"); optionally the nominal walk itself is tried first;
* exploitation: the incumbent (the row's arg-max Q) with *one parameter moved one
  level* (the thesis changes one parameter at a time), or the incumbent itself again
  (probability ``replay``), or a random action (probability ``epsilon``);
* update (eq. 3.34 with a learning rate): ``Q(s,a) += alpha (r + gamma max Q(s',.) - Q(s,a))``
  with ``r = +reward`` if the robot recovered, ``-reward`` if it fell; row 0's next
  state is row 1, row 1 is terminal.  While step 2 is learned, step 1 is fixed to
  row 0's incumbent and every trial also updates that (row 0, action) pair.
  While step 1 is learned, the second step is the robot's nominal walk.
* widen (ours; off for the thesis): while no action of a step has recovered yet
  (incumbent Q <= 0) after its explorations, keep exploring, in the whole ranges;
* early stop (ours; 0 = off): a step is done once its incumbent succeeded
  ``early_stop`` times in a row.

Every random choice comes from a generator seeded by (train seed, model, step,
iteration), never from a running generator, so a run can be batched, parallelised
and resumed without changing a single decision.

The policy file (``write_policy`` / ``load_policy``) is JSON only (no pickle): the
plans per detector state plus the tables as data.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import numpy as np

from polaris_cli.errors import ParameterError, PolicyError
from polaris_cli.output import to_jsonable, write_atomic
from polaris_cli.push import robot_pendulum
from polaris_cli.stepout import param_bounds
from polaris_cli.types import Direction, State, StepPlan, Strength, WalkParams

POLICY_FORMAT = "polaris-stepout-policy"
POLICY_VERSION = 1
N_PARAMS = len(WalkParams.names())
PUSH_STATES = [s.name for s in State.all() if s.kind == "push"]
#: detector strength class <-> the thesis release distance it stands for: Polaris's and
#: any robot's without robot.toml ``[push]``; a robot's own are :func:`distance_of`'s
DISTANCE_OF = {s.label: s.value for s in Strength}


def distance_of(robot: Any = None) -> dict[str, float]:
    """Strength class -> release distance (m) on ``robot`` (a spec, or a name or folder):
    its pendulum's light / medium / strong (``push.robot_pendulum``); without a robot,
    or on one that declares no ``[push]``, the thesis's :data:`DISTANCE_OF`."""
    if robot is None:
        return dict(DISTANCE_OF)

    pend = robot_pendulum(robot)
    return {s.label: pend.distance(s) for s in Strength}


# --------------------------------------------------------------------------- config


@dataclass(frozen=True)
class QConfig:
    """Hyper-parameters of one model's Q-learning (see the module docstring)."""

    levels: int = 11  # per parameter, across the robot's range
    n_explore: int = 500  # random explorations per step (thesis: 500)
    alpha: float = 0.05  # learning rate (thesis: 0.05)
    gamma: float = 0.9  # discount, row 0 -> row 1 (thesis: "between 0 and 1")
    reward: float = 100.0  # +reward recovered, -reward fell (thesis: 100)
    epsilon: float = 0.05  # random action during exploitation
    replay: float = 0.25  # exploitation re-tries the incumbent unchanged
    start_box: float = 1.0  # exploration box: fraction of each range around the walk
    include_nominal: bool = False  # try the nominal walk as an early exploration
    include_cmp: bool = False  # try the hand-tuned CMP table's step first (warm start)
    early_stop: int = 0  # incumbent succeeded this many times in a row: step done
    widen: bool = False  # no success yet after exploring the box: explore the whole ranges

    def validate(self) -> QConfig:

        checks = [
            (self.levels >= 2, f"--levels {self.levels} must be >= 2"),
            (self.n_explore >= 0, f"--explore {self.n_explore} must be >= 0"),
            (0 < self.alpha <= 1, f"--alpha {self.alpha} must be in (0, 1]"),
            (0 <= self.gamma <= 1, f"--gamma {self.gamma} must be in [0, 1]"),
            (self.reward > 0, f"--reward {self.reward} must be > 0"),
            (0 <= self.epsilon <= 1, f"--epsilon {self.epsilon} must be in [0, 1]"),
            (0 <= self.replay <= 1, f"--replay {self.replay} must be in [0, 1]"),
            (0 < self.start_box <= 1, f"--start-box {self.start_box} must be in (0, 1]"),
            (self.early_stop >= 0, f"--early-stop {self.early_stop} must be >= 0"),
        ]
        for ok, msg in checks:
            if not ok:
                raise ParameterError(msg)
        return self


# --------------------------------------------------------------------------- grid


class Grid:
    """Integer levels <-> WalkParams for one robot."""

    def __init__(self, lo: np.ndarray, hi: np.ndarray, nominal: np.ndarray, levels: int,
                 start_box: float = 1.0) -> None:
        self.lo, self.hi, self.k = np.asarray(lo, float), np.asarray(hi, float), int(levels)
        self.nominal = self.nearest(nominal)
        half = start_box * (self.k - 1) / 2.0
        self.box_lo = np.maximum(0, np.floor(self.nominal - half)).astype(int)
        self.box_hi = np.minimum(self.k - 1, np.ceil(self.nominal + half)).astype(int)

    @classmethod
    def for_robot(cls, robot: Any, levels: int, start_box: float = 1.0) -> Grid:

        lo, hi = param_bounds(robot)
        return cls(lo, hi, robot.walk.to_array(), levels, start_box)

    def values(self, a: Sequence[int]) -> np.ndarray:
        return self.lo + (self.hi - self.lo) * np.asarray(a, float) / (self.k - 1)

    def params(self, a: Sequence[int]) -> WalkParams:
        return WalkParams.from_array(self.values(a))

    def normalised(self, a: Sequence[int] | np.ndarray) -> np.ndarray:
        """Levels as inputs in [-1, 1] (the reward network's input)."""
        return 2.0 * np.asarray(a, float) / (self.k - 1) - 1.0

    def nearest(self, values: np.ndarray) -> np.ndarray:
        span = np.where(self.hi > self.lo, self.hi - self.lo, 1.0)
        return np.clip(np.rint((np.asarray(values) - self.lo) / span * (self.k - 1)),
                       0, self.k - 1).astype(int)

    def random(self, rng: np.random.Generator, full: bool = False) -> tuple[int, ...]:
        """Uniform levels in the start box (``full``: in the whole ranges)."""
        if full:
            return tuple(int(v) for v in rng.integers(0, self.k, size=len(self.box_lo)))
        return tuple(int(v) for v in rng.integers(self.box_lo, self.box_hi + 1))

    def neighbour(self, a: Sequence[int], rng: np.random.Generator) -> tuple[int, ...]:
        """``a`` with one parameter moved one level (the other way at a range end)."""
        out = list(a)
        movable = [i for i in range(len(out)) if self.k > 1]
        i = movable[int(rng.integers(len(movable)))]
        step = 1 if rng.random() < 0.5 else -1
        if not 0 <= out[i] + step < self.k:
            step = -step
        out[i] += step
        return tuple(out)


def mirror_params(p: WalkParams) -> WalkParams:
    """Left/right mirror image of a step: the lateral step changes sign."""
    return replace(p, step_y=-p.step_y)


def mirror_foot(foot: str) -> str:
    return "left" if foot == "right" else "right"


# --------------------------------------------------------------------------- tables


@dataclass
class QTable:
    """Rows = the two learned steps; columns = actions tried (levels)."""

    actions: list[tuple[int, ...]] = field(default_factory=list)
    q: list[list[float]] = field(default_factory=lambda: [[], []])
    visits: list[list[int]] = field(default_factory=lambda: [[], []])
    wins: list[list[int]] = field(default_factory=lambda: [[], []])
    run: list[list[int]] = field(default_factory=lambda: [[], []])  # current success streak
    _index: dict[tuple[int, ...], int] = field(default_factory=dict, repr=False)

    def col(self, a: Sequence[int]) -> int:
        key = tuple(int(v) for v in a)
        j = self._index.get(key)
        if j is None:
            j = len(self.actions)
            self._index[key] = j
            self.actions.append(key)
            for rows in (self.q, self.visits, self.wins, self.run):
                for r in rows:
                    r.append(0)
            for r in self.q:
                r[-1] = 0.0
        return j

    def best(self, row: int) -> int | None:
        """Column of the row's arg-max Q among tried actions (ties: more visits, first)."""
        best, key = None, None
        for j, (q, n) in enumerate(zip(self.q[row], self.visits[row], strict=True)):
            if n == 0:
                continue
            k = (q, n, -j)
            if key is None or k > key:
                best, key = j, k
        return best

    def max_q(self, row: int) -> float:
        j = self.best(row) if 0 <= row < len(self.q) else None
        return 0.0 if j is None else self.q[row][j]

    def update(self, row: int, a: Sequence[int], r: float, cfg: QConfig,
               success: bool | None = None) -> None:
        j = self.col(a)
        nxt = self.max_q(row + 1) if row + 1 < len(self.q) else 0.0
        self.q[row][j] += cfg.alpha * (r + cfg.gamma * nxt - self.q[row][j])
        self.visits[row][j] += 1
        ok = r > 0 if success is None else success
        self.wins[row][j] += int(ok)
        self.run[row][j] = self.run[row][j] + 1 if ok else 0

    def to_json(self) -> dict[str, Any]:
        return {"actions": [list(a) for a in self.actions], "q": self.q, "visits": self.visits,
                "wins": self.wins, "run": self.run}

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> QTable:
        t = cls([tuple(int(v) for v in a) for a in d["actions"]],
                [[float(v) for v in r] for r in d["q"]],
                [[int(v) for v in r] for r in d["visits"]],
                [[int(v) for v in r] for r in d["wins"]],
                [[int(v) for v in r] for r in d["run"]])
        t._index = {a: j for j, a in enumerate(t.actions)}
        return t


# --------------------------------------------------------------------------- learner


@dataclass
class Proposal:
    """One action to try: which model, which step row, which iteration, the plan."""

    model: str
    row: int
    iteration: int
    action: tuple[int, ...]
    first: tuple[int, ...]  # the first-step action of the plan
    second: tuple[int, ...]  # the second-step action of the plan


def iteration_rng(seed: int, model_index: int, row: int, iteration: int,
                  stream: int = 0) -> np.random.Generator:
    """The generator of one decision: a pure function of where it sits in training."""
    return np.random.default_rng(np.random.SeedSequence(
        [int(seed) & 0xFFFFFFFF, model_index, row, iteration, stream]))


@dataclass
class ModelLearner:
    """Q-learning of one push condition, step 1 then step 2; JSON-serialisable state."""

    key: str  # e.g. "front-light"
    index: int  # position in the fixed model order (seeds derive from it)
    caps: tuple[int, int]  # iterations for step 1, step 2
    table: QTable = field(default_factory=QTable)
    row: int = 0  # step being learned; 2 = done
    it: int = 0  # iteration within the step
    first_fixed: tuple[int, ...] | None = None
    pushes: int = 0
    wins: int = 0

    @property
    def done(self) -> bool:
        return self.row >= 2

    def incumbent(self, row: int, grid: Grid) -> tuple[int, ...]:
        j = self.table.best(row)
        return tuple(int(v) for v in grid.nominal) if j is None else self.table.actions[j]

    def plan_actions(self, grid: Grid) -> tuple[tuple[int, ...], tuple[int, ...]]:
        """The learned two steps (nominal walk where a row has nothing yet)."""
        first = self.first_fixed if self.row >= 1 and self.first_fixed else self.incumbent(0, grid)
        return first, self.incumbent(1, grid)

    def propose(self, n: int, grid: Grid, cfg: QConfig, seed: int,
                starts: Sequence[Sequence[tuple[int, ...]]] = ((), ())) -> list[Proposal]:
        """Up to ``n`` proposals from the current tables (fewer at the step's cap).

        ``starts[row]``: actions tried first while that row explores (warm starts)."""
        if self.done:
            return []
        out = []
        best = self.table.best(self.row)
        nominal = tuple(int(v) for v in grid.nominal)
        for k in range(min(n, self.caps[self.row] - self.it)):
            i = self.it + k
            rng = iteration_rng(seed, self.index, self.row, i)
            first_tries = list(starts[self.row]) if self.row < len(starts) else []
            if i < len(first_tries):
                a = tuple(int(v) for v in first_tries[i])
            elif i < cfg.n_explore or best is None:
                a = grid.random(rng)
            elif cfg.widen and self.table.q[self.row][best] <= 0:
                # nothing in this row has recovered yet: keep exploring, whole ranges
                a = grid.random(rng, full=True)
            else:
                u = rng.random()
                inc = self.table.actions[best]
                if u < cfg.epsilon:
                    a = grid.random(rng)
                elif u < cfg.epsilon + cfg.replay:
                    a = inc
                else:
                    a = grid.neighbour(inc, rng)
            if self.row == 0:
                out.append(Proposal(self.key, 0, i, a, a, nominal))
            else:
                assert self.first_fixed is not None
                out.append(Proposal(self.key, 1, i, a, self.first_fixed, a))
        return out

    def learn(self, prop: Proposal, success: bool, cfg: QConfig, grid: Grid) -> None:
        """Apply one trial's outcome (in proposal order) and advance the step."""
        r = cfg.reward if success else -cfg.reward
        if prop.row == 1:
            self.table.update(1, prop.action, r, cfg, success)
            self.table.update(0, prop.first, r, cfg, success)
        else:
            self.table.update(0, prop.action, r, cfg, success)
        self.pushes += 1
        self.wins += int(success)
        self.it = max(self.it, prop.iteration + 1)

    def advance(self, grid: Grid, cfg: QConfig) -> None:  # noqa: C901
        """After a batch: end the step at its cap or on the early-stop rule."""
        if self.done:
            return
        stop = self.it >= self.caps[self.row]
        if cfg.early_stop and self.it >= min(cfg.n_explore, self.caps[self.row]):
            j = self.table.best(self.row)
            stop = stop or (j is not None and self.table.run[self.row][j] >= cfg.early_stop)
        if stop:
            if self.row == 0:
                self.first_fixed = self.incumbent(0, grid)
            self.row += 1
            self.it = 0
            while not self.done and self.caps[self.row] <= 0:
                self.row += 1

    def to_json(self) -> dict[str, Any]:
        return {"key": self.key, "index": self.index, "caps": list(self.caps),
                "table": self.table.to_json(), "row": self.row, "it": self.it,
                "first_fixed": list(self.first_fixed) if self.first_fixed else None,
                "pushes": self.pushes, "wins": self.wins}

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> ModelLearner:
        return cls(d["key"], int(d["index"]), (int(d["caps"][0]), int(d["caps"][1])),
                   QTable.from_json(d["table"]), int(d["row"]), int(d["it"]),
                   tuple(int(v) for v in d["first_fixed"]) if d["first_fixed"] else None,
                   int(d["pushes"]), int(d["wins"]))


def q_learn_offline(reward_fn: Callable[[tuple[int, ...]], bool], grid: Grid, cfg: QConfig,
                    iterations: int, seed: int, model_index: int, row: int,
                    stream: int = 1) -> QTable:
    """Q-learning of one row against a computed reward (the DRL retraining).

    Same exploration / exploitation / update rules as a simulated model, but
    ``reward_fn(action)`` replaces the push; returns the fresh table (row ``row``).
    """
    t = QTable(q=[[]], visits=[[]], wins=[[]], run=[[]])
    for i in range(iterations):
        rng = iteration_rng(seed, model_index, row, i, stream)
        best = t.best(0)
        if i < cfg.n_explore or best is None:
            a = grid.random(rng)
        else:
            u = rng.random()
            inc = t.actions[best]
            a = (grid.random(rng) if u < cfg.epsilon else inc if u < cfg.epsilon + cfg.replay
                 else grid.neighbour(inc, rng))
        ok = bool(reward_fn(a))
        t.update(0, a, cfg.reward if ok else -cfg.reward, cfg, ok)
    return t


# --------------------------------------------------------------------------- models


def model_keys(mirror: bool) -> list[str]:
    """The learned models in a fixed order; with ``mirror``, no left-push models."""
    dirs = [d for d in (Direction.FRONT, Direction.BACK, Direction.RIGHT, Direction.LEFT)
            if not (mirror and d is Direction.LEFT)]
    return [f"{d.label}-{s.label}" for d in dirs for s in Strength]


def split_key(key: str, robot: Any = None) -> tuple[str, float]:
    """'front-light' -> ('front', 0.30): the release distance on ``robot``
    (:func:`distance_of`; the thesis's without one)."""
    d, s = key.split("-")
    return d, (DISTANCE_OF if robot is None else distance_of(robot))[s]


# --------------------------------------------------------------------------- policy file


def plan_entry(steps: Sequence[WalkParams], first_foot: str, source: str,
               **extra: Any) -> dict[str, Any]:
    return {"steps": [[float(v) for v in p.to_array()] for p in steps],
            "first_foot": first_foot, "source": source, **extra}


def write_policy(path: Path, strategy: str, robot: str, plans: dict[str, dict[str, Any]],
                 training: dict[str, Any], tables: dict[str, Any] | None = None,
                 net: dict[str, Any] | None = None,
                 surfaces: dict[str, dict[str, dict[str, Any]]] | None = None) -> Path:
    """The policy JSON: plans for all 12 push states, the tables, provenance.

    ``surfaces`` (optional): a full set of plans per surface name, learned on that
    ground alone; a trial on a listed surface plays those, any other surface ``plans``.
    """

    for where, section in [("", plans)] + [(f"surfaces.{k}: ", v)
                                           for k, v in (surfaces or {}).items()]:
        missing = [s for s in PUSH_STATES if s not in section]
        if missing:
            raise ValueError(f"policy {where}lacks plans for {missing}")
    doc = {"format": POLICY_FORMAT, "version": POLICY_VERSION, "strategy": strategy,
           "robot": robot, "params": WalkParams.names(), "units": "SI (m, s, rad)",
           "plans": plans, "training": training, "tables": tables or {}}
    if surfaces:
        doc["surfaces"] = surfaces
    if net is not None:
        doc["net"] = net
    return write_atomic(path, json.dumps(to_jsonable(doc), indent=1) + "\n")


@dataclass(frozen=True)
class Policy:
    """A validated policy file: state name -> two-step plan (per surface, optionally)."""

    path: str
    strategy: str
    robot: str
    plans: dict[str, StepPlan]
    doc: dict[str, Any]
    by_surface: dict[str, dict[str, StepPlan]] = field(default_factory=dict)

    def plans_for(self, surface: str | None) -> dict[str, StepPlan]:
        """The plans learned on ``surface`` if the file has them, else the general ones."""
        return self.by_surface.get(surface or "", self.plans)


def load_policy(path: Path | str, strategy: str | None = None) -> Policy:
    """Read and validate a policy JSON; any problem is a PolicyError naming file and key."""
    path = Path(path)
    fix_train = f"run `polaris train --strategy {strategy or 'rl'}` or pass --policy FILE"
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise PolicyError(path, None, "file not found", fix_train) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise PolicyError(path, None, f"unreadable ({exc})", fix_train) from None
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as exc:
        raise PolicyError(path, None, f"not valid JSON, corrupt or truncated ({exc.msg} at "
                                      f"line {exc.lineno})", fix_train) from None
    if not isinstance(doc, dict) or doc.get("format") != POLICY_FORMAT:
        raise PolicyError(path, "format", f"not a {POLICY_FORMAT} file", fix_train)
    if doc.get("version") != POLICY_VERSION:
        raise PolicyError(path, "version", f"version {doc.get('version')!r} is not "
                                           f"{POLICY_VERSION}", "retrain with this polaris")
    if strategy is not None and doc.get("strategy") != strategy:
        raise PolicyError(path, "strategy", f"a {doc.get('strategy')!r} policy, not "
                                            f"{strategy!r}", fix_train)
    if doc.get("params") != WalkParams.names():
        raise PolicyError(path, "params", "parameter names differ from Table 3.4's nine",
                          "retrain with this polaris")
    plans = _plans(path, doc, doc.get("plans"), "plans", fix_train)
    sdoc = doc.get("surfaces", {})
    if not isinstance(sdoc, dict):
        raise PolicyError(path, "surfaces", "not a table of surface -> plans", fix_train)
    by_surface = {str(k): _plans(path, doc, v, f"surfaces.{k}", fix_train)
                  for k, v in sdoc.items()}
    return Policy(str(path), str(doc["strategy"]), str(doc.get("robot", "")), plans, doc,
                  by_surface)


def _plans(path: Path, doc: dict[str, Any], plans_doc: Any, where: str,
           fix_train: str) -> dict[str, StepPlan]:
    """One section's 12 plans, validated (``where`` names it in errors)."""
    if not isinstance(plans_doc, dict):
        raise PolicyError(path, where, "missing table", fix_train)
    plans: dict[str, StepPlan] = {}
    for state in PUSH_STATES:
        e = plans_doc.get(state)
        key = f"{where}.{state}"
        if not isinstance(e, dict):
            raise PolicyError(path, key, "missing", fix_train)
        steps = e.get("steps")
        if (not isinstance(steps, list) or not 1 <= len(steps) <= 2
                or any(not isinstance(s, list) or len(s) != N_PARAMS for s in steps)):
            raise PolicyError(path, f"{key}.steps", f"not 1-2 lists of {N_PARAMS} numbers",
                              fix_train)
        try:
            arr = np.array(steps, dtype=float)
        except (TypeError, ValueError):
            raise PolicyError(path, f"{key}.steps", "non-numeric values", fix_train) from None
        if not np.isfinite(arr).all():
            raise PolicyError(path, f"{key}.steps", "non-finite values", fix_train)
        foot = e.get("first_foot")
        if foot not in ("left", "right"):
            raise PolicyError(path, f"{key}.first_foot", f"{foot!r} is not left/right",
                              fix_train)
        plans[state] = StepPlan(tuple(WalkParams.from_array(a) for a in arr), foot,
                                note=f"{doc['strategy']} {state} ({e.get('source', '')})",
                                interrupt=False)
    return plans


def config_dict(cfg: QConfig) -> dict[str, Any]:
    return asdict(cfg)


def config_from(d: dict[str, Any]) -> QConfig:
    names = {f.name for f in fields(QConfig)}
    return QConfig(**{k: v for k, v in d.items() if k in names})
