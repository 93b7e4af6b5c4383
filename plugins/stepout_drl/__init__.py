"""Learned step-out with a neural reward model (thesis section 3.4.5.3).

The ``drl`` strategy plays its policy file exactly as ``rl`` does (a table of two-step
plans per push state); what differs is how ``polaris train --strategy drl`` fills it:
a reward network (polaris_cli/reward_net.py) trained on the RL stage's labelled
pushes, then Q-learning reset and retrained against that network (see
polaris_cli/training.py).
"""

from __future__ import annotations

from typing import ClassVar

from polaris_cli.plugins import Registry, hookimpl
from polaris_plugins.stepout_rl.learned import LearnedStep


class DrlStep(LearnedStep):
    """The DRL policy: the table that net-rewarded Q-learning produced."""

    name: ClassVar[str] = "drl"
    description: ClassVar[str] = ("DRL (thesis 3.4.5.3): Q-learning with a learned reward "
                                  "network, two-step table per push state")


@hookimpl
def polaris_register(registry: Registry) -> None:
    registry.add_strategy(DrlStep)
