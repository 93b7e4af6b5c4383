"""Learned step-out by Q-learning (thesis section 3.4.5.2), and its random base case."""

from __future__ import annotations

from polaris_cli.plugins import Registry, hookimpl
from polaris_plugins.stepout_rl.learned import LearnedStep
from polaris_plugins.stepout_rl.random_step import RandomStep


@hookimpl
def polaris_register(registry: Registry) -> None:
    registry.add_strategy(RandomStep)
    registry.add_strategy(LearnedStep)
