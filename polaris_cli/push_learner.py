"""DRL that sees the push: a success model over (push features, action), maximised per push.

This is the thesis's reward network (§3.4.5.3) used on what the IMU tells the robot
instead of on 12 bins at one gait phase.  The learned strategy is a *residual* over
the analytic DCM stepping strategy (``dcm_step``): its action sets knobs of that
strategy's plan (``ACTION_KNOBS``), fixed for one push from the moment of detection,

``overstep``  the foothold's distance from the nominal one x this,
``swing``     the swing speed the plan counts on x this (robot.toml ``[reach]``),

each a factor on the base strategy's own value (dcm_step's overstep is 0.85 since
session 13; policy files say what their base was, ``BASE_KNOBS``), so
``ACTIONS[DEFAULT]`` = (1, 1) is ``dcm_step`` itself.  Why these two (measured by
re-running dcm_step's 51 failures of the 720-push protocol, seed 2027, with each knob
value; README): the failures are of two kinds.  On 22 (front, back, right pushes) the
outcome flips under almost any change of the plan, the analytic one included: the
push is at the edge and the fall is a coin.  The other 29 are strong left pushes in
the first third of the cycle (left foot in the air, the robot driven over its right
foot): no overstep or timing rescued one, counting on a 0.8 m/s swing instead of
0.6 rescued 15, but on all 720 pushes that belief fails 84 the analytic plan recovers
(and rescues 30): which push wants which is what the model must learn.  What it sees (``features``)
is the detector's event (direction as a unit vector, magnitude) and the state estimate
at that tick (DCM and CoM velocity relative to the stance sole, roll, pitch, which foot
stands, double support, the fraction of the step left) and the declared surface.

Training (``polaris train --strategy drl``, :class:`ResidualTrainer`) pushes as they
come: a uniformly random direction (any angle, not four sides), a release distance
uniform over the robot's protocol range, a random gait phase and operator spread,
the force pulse or the pendulum body, and a randomised world for a share of them.
Each push is run twice from the same seed, once as ``dcm_step`` and once with a random
other action, so every alternative is labelled against the analytic plan on the same
push.  The net (polaris_cli/reward_net.py) is fitted on every labelled trial; per
push the strategy plays the action of highest predicted success, and the analytic
plan unless another beats it by ``margin``.

The checkpoint and the policy are JSON (rows and weights), written atomically.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from polaris_cli.backends.base import PendulumPushable
from polaris_cli.errors import KinematicsError, ParameterError, PolicyError
from polaris_cli.experiment import TrialSpec, protocol_distances, released
from polaris_cli.output import write_atomic
from polaris_cli.plugins import get_registry
from polaris_cli.reward_net import NetConfig, forward_np, train, weights_to_json
from polaris_cli.robot import load_robot
from polaris_cli.training import TrainingInterrupted
from polaris_cli.trial import backend_class, run_trial

POLICY_FORMAT = "polaris-drl-residual"
POLICY_VERSION = 1
CHECKPOINT_FORMAT = "polaris-drl-residual-checkpoint"

#: the dcm_step attributes an action sets, in the order of each action's values
ACTION_KNOBS = ("overstep", "swing")
#: dcm_step attributes no action sets that decide what its labels mean: the policy
#: file keeps the values it was trained with, and the strategy plays them
BASE_KNOBS = ("ankle", "ankle_margin", "overstep", "outer_swing")
#: what a policy file's base was when it does not say (policies of session 12 and
#: before had no ankle strategy; every policy before session 13's second one aimed
#: its steps at the DCM target; none before session 17 counted on a faster step out)
BASE_BEFORE = {"ankle": 0.0, "overstep": 1.0, "outer_swing": 1.0}
#: (overstep, swing) pairs; index DEFAULT is the analytic plan
ACTIONS: tuple[tuple[float, float], ...] = tuple(
    (k, v) for k in (0.85, 1.0) for v in (1.0, 1.33, 1.5))
DEFAULT = ACTIONS.index((1.0, 1.0))

FEATURE_NAMES = ("dir_x", "dir_y", "magnitude", "dcm_x", "dcm_y", "com_vx", "com_vy",
                 "roll", "pitch", "stance_left", "double_support", "step_left")


def features(event: Any, est: Any, step_pace: float) -> np.ndarray:
    """The push as the robot sees it at detection, scaled to order 1 (no sim truth)."""
    a = math.radians(float(event.angle_deg))
    return np.array([
        math.cos(a), math.sin(a), float(event.magnitude) / 2.0,
        float(est.dcm[0]) / 0.1, float(est.dcm[1]) / 0.1,
        float(est.com_vel[0]) / 0.3, float(est.com_vel[1]) / 0.3,
        float(est.roll) / 0.1, float(est.pitch) / 0.1,
        1.0 if est.stance == "left" else -1.0,
        1.0 if est.double_support else -1.0,
        float(est.step_left) / max(step_pace, 1e-6),
    ])


def encode(x: np.ndarray, n_actions: int, surface: int, n_surfaces: int) -> np.ndarray:
    """Net input rows, one per action: the push's features, the surface one-hot and the
    action one-hot.  One-hot, not the knob values: measured on 1,000 paired pushes, the
    success is not monotone in the knobs (0.7 and 1.4 both beat 1.0 on some pushes), and
    a knob input made a linear model's best action always a corner of the grid."""
    onehot = np.zeros(n_surfaces)
    if 0 <= surface < n_surfaces:
        onehot[surface] = 1.0
    base = np.concatenate([np.asarray(x, float), onehot])
    return np.hstack([np.tile(base, (n_actions, 1)), np.eye(n_actions)])


@dataclass(frozen=True)
class ResidualModel:
    """A trained success model: JSON weights, the surfaces it knows, the choice rule."""

    weights: dict[str, Any]
    surfaces: tuple[str, ...]
    actions: tuple[tuple[float, float], ...] = ACTIONS
    margin: float = 0.0
    robot: str = ""
    path: str = ""
    doc: dict[str, Any] = field(default_factory=dict)
    #: the base strategy's own knobs its labels were made with (``BASE_KNOBS``); what a
    #: file does not say is ``BASE_BEFORE``
    base_knobs: dict[str, float] = field(default_factory=lambda: dict(BASE_BEFORE))

    def predict(self, x: np.ndarray, surface: str | None) -> np.ndarray:
        """P(recovered) of every action for the push ``x`` on ``surface``."""

        s = self.surfaces.index(surface) if surface in self.surfaces else -1
        return forward_np(self.weights, encode(x, len(self.actions), s, len(self.surfaces)))

    def choose(self, x: np.ndarray, surface: str | None) -> int:
        """The action to play: the best predicted, unless it beats the analytic plan by
        no more than ``margin`` (ties keep the analytic plan; a margin > 0 keeps it
        against small predicted gains too).  The default margin is 0, the argmax: on
        the 1,000 training pushes the net's best alternative beat the analytic plan by
        at most 0.022 in predicted success, and a margin of 0.02 played the analytic plan
        on all 720 protocol pushes."""
        p = self.predict(x, surface)
        best = int(np.argmax(p))
        default = self.actions.index((1.0, 1.0))
        return best if p[best] - p[default] > self.margin else default


def write_model(path: Path, model: ResidualModel, info: dict[str, Any]) -> Path:

    doc = {"format": POLICY_FORMAT, "version": POLICY_VERSION, "strategy": "drl",
           "robot": model.robot, "base": "dcm_step", "features": list(FEATURE_NAMES),
           "surfaces": list(model.surfaces), "actions": [list(a) for a in model.actions],
           "action_knobs": list(ACTION_KNOBS), "base_knobs": model.base_knobs,
           "margin": model.margin,
           "net": model.weights, "training": info}
    return write_atomic(path, json.dumps(doc, indent=1) + "\n")


def is_residual_policy(path: str | Path) -> bool:
    """True if ``path`` holds a residual policy (else it is a table or not a policy)."""
    try:
        doc = json.loads(Path(path).read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        return False
    return isinstance(doc, dict) and doc.get("format") == POLICY_FORMAT


def load_model(path: str | Path) -> ResidualModel:
    """Read and check a residual policy; any defect is a PolicyError naming file and key."""
    path = Path(path)
    fix = "run `polaris train --strategy drl` or pass --policy FILE"
    try:
        doc = json.loads(path.read_text())
    except FileNotFoundError:
        raise PolicyError(path, None, "file not found", fix) from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise PolicyError(path, None, f"unreadable or not JSON ({exc})", fix) from None
    if not isinstance(doc, dict) or doc.get("format") != POLICY_FORMAT:
        raise PolicyError(path, "format", f"not a {POLICY_FORMAT} file", fix)
    if doc.get("version") != POLICY_VERSION:
        raise PolicyError(path, "version", f"version {doc.get('version')!r} is not "
                                           f"{POLICY_VERSION}", "retrain with this polaris")
    if doc.get("features") != list(FEATURE_NAMES):
        raise PolicyError(path, "features", "feature names differ from this polaris's",
                          "retrain with this polaris")
    try:
        actions = tuple((float(k), float(h)) for k, h in doc["actions"])
        surfaces = tuple(str(s) for s in doc["surfaces"])
        margin = float(doc["margin"])
        net = doc["net"]
        n_in = len(FEATURE_NAMES) + len(surfaces) + len(actions)
        if len(net["layers"][0]["w"][0]) != n_in:
            raise ValueError(f"net takes {len(net['layers'][0]['w'][0])} inputs, not {n_in}")
        if doc.get("action_knobs") != list(ACTION_KNOBS):
            raise ValueError(f"knobs {doc.get('action_knobs')} are not {list(ACTION_KNOBS)}")
        if (1.0, 1.0) not in actions or not all(k > 0 and v > 0 for k, v in actions):
            raise ValueError("actions need (1, 1) and knobs > 0")
        base = BASE_BEFORE | {str(k): float(v) for k, v in doc.get("base_knobs", {}).items()}
        if not set(base) <= set(BASE_KNOBS):
            raise ValueError(f"base knobs {sorted(base)} are not among {list(BASE_KNOBS)}")
    except (KeyError, TypeError, ValueError, IndexError) as exc:
        raise PolicyError(path, "net", f"malformed ({exc})", fix) from None
    return ResidualModel(net, surfaces, actions, margin, str(doc.get("robot", "")), str(path),
                         doc, base)


# --------------------------------------------------------------------------- training


@dataclass(frozen=True)
class ResidualConfig:
    """Everything that decides the learned model (``workers`` does not)."""

    robot: str = "polaris"
    surfaces: tuple[str, ...] = ("concrete", "turf")
    backend: str = "pybullet"
    seed: int = 0
    budget: int = 2000  # trials in all (each push costs 2: the analytic plan + one other)
    round_pushes: int = 50  # pushes per round (a checkpoint after each)
    pendulum_share: float = 0.5  # of pushes made by the pendulum body, not the force pulse
    world_share: float = 0.3  # of pushes in a randomised world
    distance_spread: float = 0.1  # the protocol's distance range widened by this fraction
    holdout: float = 0.2  # of pushes held out to measure the net
    margin: float = 0.0
    #: one hidden layer of 16, chosen on the first run's 1,000 paired pushes (1,566 trials
    #: kept, 434 held out: held-out Brier 0.0535 against 2x32 at 150 epochs 0.0647 and
    #: logistic 0.0536); on the default run, held-out Brier 0.0744 against the class
    #: prior's 0.0776 (README)
    net: dict[str, Any] = field(default_factory=lambda: {
        "hidden": 1, "width": 16, "activation": "tanh", "optimizer": "adam", "lr": 3e-3,
        "batch": 64, "epochs": 100, "weight_decay": 1e-2, "init": "he"})

    def to_json(self) -> dict[str, Any]:
        d = asdict(self)
        d["surfaces"] = list(self.surfaces)
        return d

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> ResidualConfig:
        return cls(**{**d, "surfaces": tuple(d["surfaces"])})

    def check(self) -> ResidualConfig:
        if self.budget < 2:
            raise ParameterError(f"--budget {self.budget}: the residual learner runs two trials "
                                 "per push; give at least 2")
        if not self.surfaces or len(set(self.surfaces)) != len(self.surfaces):
            raise ParameterError(f"--surface {','.join(self.surfaces)!r}: name each surface once")
        for name, v in (("pendulum share", self.pendulum_share),
                        ("world share", self.world_share), ("holdout", self.holdout)):
            if not 0.0 <= v < 1.0 or not math.isfinite(v):
                raise ParameterError(f"{name} {v} must be in [0, 1)")
        return self


def push_spec(cfg: ResidualConfig, index: int) -> Any:
    """Training push ``index``: its own seed, surface, angle, distance, phase, push model
    and world, all drawn from (seed, index), so a resumed run draws the same pushes."""

    rng = np.random.default_rng([cfg.seed, index, 0x0D21])
    lo, hi = min(protocol_distances(cfg.robot)), max(protocol_distances(cfg.robot))
    pad = cfg.distance_spread * (hi - lo)
    options: list[tuple[str, Any]] = [("gait", "feedback")]
    surface = cfg.surfaces[int(rng.integers(len(cfg.surfaces)))]
    angle = float(rng.uniform(0.0, 360.0))
    dist = float(rng.uniform(lo - pad, hi + pad))
    # a backend with no pendulum body (fake) gets the force pulse
    if rng.uniform() < cfg.pendulum_share and issubclass(backend_class(cfg.backend),
                                                         PendulumPushable):
        options.append(("push_model", "pendulum"))
    if rng.uniform() < cfg.world_share:
        options.append(("world", "random"))
    seed = int(rng.integers(2**31 - 1))
    spec = TrialSpec(strategy="drl", surface=surface, robot=cfg.robot, backend=cfg.backend,
                     direction=f"{angle:.1f}", distance_m=round(dist, 4), seed=seed,
                     options=tuple(sorted(options)))
    return released(spec, "random")


def other_action(cfg: ResidualConfig, index: int) -> int:
    """The non-default action push ``index`` also tries (uniform, from its seed)."""
    rng = np.random.default_rng([cfg.seed, index, 0xAC7])
    others = [i for i in range(len(ACTIONS)) if i != DEFAULT]
    return others[int(rng.integers(len(others)))]


def exploring(action: int) -> Any:
    """The registered drl's residual strategy forced to ``action`` (its
    ``exploring(action)``; through the registry: the core never imports a plugin)."""
    drl = get_registry().get("strategy", "drl")
    if not hasattr(drl, "exploring"):
        raise ParameterError("the registered strategy 'drl' has no exploring(action): it "
                             "cannot be trained by the residual learner; use --preset fast")
    return drl.exploring(action)


def base_knobs() -> dict[str, float]:
    """The base strategy's ``BASE_KNOBS`` as the residual learner's trials play them."""
    strat = exploring(DEFAULT)
    return {k: float(getattr(strat, k)) for k in BASE_KNOBS if hasattr(strat, k)}


def residual_trial(item: tuple[Any, int]) -> tuple[bool, list[float] | None]:
    """Worker: one push with the residual strategy forced to an action; (recovered, the
    features it saw at detection, or None if the detector never fired)."""

    spec, action = item
    strat = exploring(action)
    try:
        ok = bool(run_trial(spec, strategy=strat).success)
    except KinematicsError:  # a step the legs cannot reach mid-fall: a failed action
        ok = False
    return ok, None if strat.seen is None else [float(v) for v in strat.seen]


class ResidualTrainer:
    """Rounds of paired pushes -> labelled rows -> the success net -> the policy file."""

    def __init__(self, cfg: ResidualConfig, out_dir: Path) -> None:
        self.cfg = cfg.check()
        self.out_dir = Path(out_dir)
        self.state: dict[str, Any] = {"pushes": 0, "trials": 0, "rows": [], "wall_s": 0.0}

    @property
    def policy_path(self) -> Path:
        return self.out_dir / "drl.json"

    @property
    def checkpoint_path(self) -> Path:
        return self.out_dir / "drl.ckpt.json"

    def save(self) -> Path:

        doc = {"format": CHECKPOINT_FORMAT, "config": self.cfg.to_json(), "state": self.state}
        return write_atomic(self.checkpoint_path, json.dumps(doc) + "\n")

    @classmethod
    def resume(cls, cfg: ResidualConfig, out_dir: Path) -> ResidualTrainer:
        tr = cls(cfg, out_dir)
        path = tr.checkpoint_path
        try:
            doc = json.loads(path.read_text())
        except FileNotFoundError:
            raise ParameterError(f"--resume: no checkpoint {path}; train without --resume "
                                 "first") from None
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise ParameterError(f"--resume: {path} is unreadable ({exc}); train again with "
                                 "--force") from None
        if not isinstance(doc, dict) or doc.get("format") != CHECKPOINT_FORMAT:
            raise ParameterError(f"--resume: {path} is not a residual drl checkpoint; train "
                                 "again with --force")
        # the net and the choice rule only fit the labelled pushes: a resume may change
        # them to refit the same pushes; anything that draws or runs pushes may not
        if replace(ResidualConfig.from_json(doc["config"]), net=cfg.net, margin=cfg.margin) != cfg:
            raise ParameterError(f"--resume: {path} was written with other settings; give the "
                                 "same flags, or --force to start over")
        tr.state = doc["state"]
        return tr

    def run(self, executor: Any, on_round: Callable[[ResidualTrainer], None] | None = None,
            stop_after_rounds: int | None = None) -> dict[str, Any]:
        """Train until the budget is spent (two trials per push), then fit and write.
        ``stop_after_rounds`` (tests) acts as a Ctrl-C after that many rounds."""

        cfg, st = self.cfg, self.state
        t0 = time.perf_counter() - st["wall_s"]
        rounds = 0
        try:
            while st["trials"] + 2 <= cfg.budget:
                if stop_after_rounds is not None and rounds >= stop_after_rounds:
                    raise KeyboardInterrupt
                rounds += 1
                n = min(cfg.round_pushes, (cfg.budget - st["trials"]) // 2)
                first = st["pushes"]
                items = []
                for i in range(first, first + n):
                    spec = push_spec(cfg, i)
                    items += [(spec, DEFAULT), (spec, other_action(cfg, i))]
                got: dict[int, tuple[bool, list[float] | None]] = dict(
                    executor.imap(residual_trial, items))
                for j in range(n):
                    for a_k in (0, 1):
                        ok, x = got[2 * j + a_k]
                        if x is not None:  # undetected pushes teach nothing about actions
                            st["rows"].append([first + j, items[2 * j + a_k][1],
                                               cfg.surfaces.index(items[2 * j][0].surface),
                                               int(ok), x])
                st["pushes"] += n
                st["trials"] += 2 * n
                st["wall_s"] = time.perf_counter() - t0
                self.save()
                if on_round is not None:
                    on_round(self)
        except KeyboardInterrupt:
            raise TrainingInterrupted(f"training interrupted after {st['trials']} trials; "
                                      "the checkpoint of the last round is kept: "
                                      "--resume continues it") from None
        return self.finish()

    # ------------------------------------------------------------------ the model
    def _arrays(self, rows: Sequence[Any]) -> tuple[np.ndarray, np.ndarray]:
        n_s = len(self.cfg.surfaces)
        x = [encode(np.array(r[4]), len(ACTIONS), r[2], n_s)[r[1]] for r in rows]
        return (np.array(x).reshape(len(rows), -1), np.array([r[3] for r in rows], float))

    def _held_out(self, push: int) -> bool:
        return bool(np.random.default_rng([self.cfg.seed, push, 0x4E7]).uniform()
                    < self.cfg.holdout)

    def fit(self, rows: Sequence[Any], seed: int) -> dict[str, Any]:

        cfg = NetConfig(**self.cfg.net)
        x, y = self._arrays(rows)
        net, _ = train(x, y, cfg, seed)
        return weights_to_json(net, cfg)

    def model(self, rows: Sequence[Any]) -> ResidualModel:
        """The policy's model fitted on ``rows`` (all of them at the end of training; a
        prefix in benchmarks/residual_cost.py)."""
        # the robot's name, as the strategy checks it (cfg.robot may be a folder path)
        return ResidualModel(self.fit(rows, self.cfg.seed), self.cfg.surfaces, ACTIONS,
                             self.cfg.margin, load_robot(self.cfg.robot).name,
                             base_knobs=base_knobs())

    def evaluate(self) -> dict[str, Any]:
        """The net fitted on the kept pushes, judged on the held-out ones: accuracy and
        Brier score against the class prior's."""
        rows = self.state["rows"]
        train_rows = [r for r in rows if not self._held_out(r[0])]
        test_rows = [r for r in rows if self._held_out(r[0])]
        if not train_rows or not test_rows:
            return {"held_out_trials": len(test_rows)}

        w = self.fit(train_rows, self.cfg.seed + 1)
        x, y = self._arrays(test_rows)
        p = forward_np(w, x)
        prior = float(np.mean([r[3] for r in train_rows]))
        maj = float(np.mean(y == (1.0 if prior >= 0.5 else 0.0)))
        brier = float(np.mean((p - y) ** 2))
        return {"held_out_trials": len(test_rows), "accuracy": float(np.mean((p >= 0.5) == y)),
                "majority_class_accuracy": maj, "brier": brier,
                "brier_prior": float(np.mean((prior - y) ** 2)),
                "train_trials": len(train_rows)}

    def finish(self) -> dict[str, Any]:
        cfg, st = self.cfg, self.state
        rows = st["rows"]
        if not rows:
            raise ParameterError("no training push was detected: nothing to learn from; check "
                                 "the IMU calibration (`polaris calibrate-imu`)")
        held = self.evaluate()
        model = self.model(rows)
        by_action = {}
        for a in range(len(ACTIONS)):
            ys = [r[3] for r in rows if r[1] == a]
            if ys:
                by_action[",".join(f"{v:g}" for v in ACTIONS[a])] = {
                    "trials": len(ys), "recovered": int(sum(ys))}
        pairs = _pairs(rows)
        info = {"config": cfg.to_json(), "pushes": st["pushes"], "trials": st["trials"],
                "labelled_trials": len(rows), "wall_s": st["wall_s"], "net": held,
                "by_action": by_action, "pairs": pairs}
        path = write_model(self.policy_path, model, info)
        self.save()  # a refit (--resume with another net or margin) records its settings
        return {**info, "files": {"policy": str(path), "checkpoint": str(self.checkpoint_path)}}


def _pairs(rows: Sequence[Any]) -> dict[str, int]:
    """On pushes labelled both ways: only the analytic plan recovered, only the other."""
    by_push: dict[int, dict[int, int]] = {}
    for push, a, _s, ok, _x in rows:
        by_push.setdefault(push, {})[a] = ok
    only_default = only_other = both = neither = 0
    for d in by_push.values():
        if DEFAULT not in d or len(d) < 2:
            continue
        other = next(v for k, v in d.items() if k != DEFAULT)
        only_default += d[DEFAULT] and not other
        only_other += other and not d[DEFAULT]
        both += d[DEFAULT] and other
        neither += not d[DEFAULT] and not other
    return {"only_default": only_default, "only_other": only_other, "both": both,
            "neither": neither}


def config_from(overrides: dict[str, Any]) -> ResidualConfig:
    """The default residual config with the flags the user gave (None = keep)."""
    known = {f for f in ResidualConfig.__dataclass_fields__}
    return replace(ResidualConfig(), **{k: v for k, v in overrides.items()
                                        if k in known and v is not None}).check()
