"""The reward network (polaris_cli/reward_net.py) and the ``drl`` strategy plugin."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from polaris_cli import reward_net as net
from polaris_cli.plugins import get_registry
from polaris_cli.qlearning import PUSH_STATES, plan_entry, write_policy
from polaris_cli.types import WalkParams


def test_thesis_architecture() -> None:
    import torch.nn as nn

    m = net.build(net.THESIS_NET)
    lin = [x for x in m if isinstance(x, nn.Linear)]
    assert len(lin) == 21 and lin[0].in_features == 9 and lin[-1].out_features == 1
    assert all(x.out_features == 18 for x in lin[:-1])
    assert sum(isinstance(x, nn.Sigmoid) for x in m) == 20
    assert net.THESIS_NET.lr == 0.1 and net.THESIS_NET.batch == 20_000
    assert net.THESIS_NET.epochs == 10_000


def _toy(n: int = 400, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    x = rng.uniform(-1, 1, (n, 9))
    return x, (x[:, 0] + 0.5 * x[:, 6] > 0).astype(float)


def test_default_net_learns_a_separable_reward_and_numpy_matches_torch() -> None:
    import torch

    x, y = _toy()
    cfg = replace(net.DEFAULT_NET, epochs=60)
    m, losses = net.train(x[:300], y[:300], cfg, seed=1)
    assert losses[-1] < losses[0]
    w = net.weights_to_json(m, cfg)
    p = net.forward_np(w, x[300:])
    with torch.no_grad():
        pt = torch.sigmoid(m(torch.as_tensor(x[300:]))).numpy()[:, 0]
    np.testing.assert_allclose(p, pt, atol=1e-9)
    assert ((p >= 0.5) == (y[300:] > 0.5)).mean() > 0.85


def test_training_is_deterministic() -> None:
    x, y = _toy(100)
    cfg = replace(net.DEFAULT_NET, epochs=5)
    a = net.weights_to_json(net.train(x, y, cfg, seed=3)[0], cfg)
    b = net.weights_to_json(net.train(x, y, cfg, seed=3)[0], cfg)
    assert a == b


def test_drl_strategy_loads_a_drl_policy_only(tmp_path: Path, polaris_spec) -> None:
    from polaris_cli.errors import PolicyError

    plans = {s: plan_entry((WalkParams(step_y=0.01), polaris_spec.walk), "left", "t")
             for s in PUSH_STATES}
    path = write_policy(tmp_path / "drl.json", "drl", polaris_spec.name, plans, {})
    cls = get_registry().get("strategy", "drl")
    s = cls(str(path))
    s.reset(polaris_spec)
    from polaris_cli.types import PushEvent, State

    plan = s.react(PushEvent(0.0, State.parse("left-strong")), None)
    assert plan.first_foot == "left" and plan.steps[0].step_y == pytest.approx(0.01)
    rl = write_policy(tmp_path / "rl.json", "rl", polaris_spec.name, plans, {})
    with pytest.raises(PolicyError, match="strategy"):
        cls(str(rl))
