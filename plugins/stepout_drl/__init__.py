"""Learned step-out with a neural reward model (thesis section 3.4.5.3).

The ``drl`` strategy plays one of two policy files, told apart by their ``format``:

- a *residual* policy (``polaris train --strategy drl``, the default preset): a success
  model over (the push as the IMU sees it, a correction to ``dcm_step``'s plan), played
  by :class:`~polaris_plugins.stepout_drl.residual.ResidualDcm` (polaris_cli/push_learner.py);
- a *table* (``--preset thesis`` or ``fast``): two-step plans per push state as ``rl``
  plays them, filled by Q-learning against a reward network trained on the RL stage's
  labelled pushes (polaris_cli/training.py).
"""

from __future__ import annotations

from typing import Any, ClassVar

from polaris_cli.plugins import Registry, hookimpl
from polaris_cli.push_learner import is_residual_policy, load_model
from polaris_plugins.stepout_drl.residual import ResidualDcm
from polaris_plugins.stepout_rl.learned import LearnedStep


class DrlStep(LearnedStep):
    """The DRL policy: the table that net-rewarded Q-learning produced, or (a residual
    policy file) a :class:`ResidualDcm` playing it: ``DrlStep(path)`` returns whichever
    the file is, so ``--strategy drl --policy FILE`` takes both."""

    def __new__(cls, policy: str | None = None) -> Any:
        if policy is not None and is_residual_policy(policy):
            return ResidualDcm(load_model(policy))
        return super().__new__(cls)

    @staticmethod
    def exploring(action: int) -> ResidualDcm:
        """The residual strategy forced to play ``ACTIONS[action]`` on every push: the
        residual learner's training trials (polaris_cli/push_learner.py)."""
        return ResidualDcm(forced_action=action)

    name: ClassVar[str] = "drl"
    description: ClassVar[str] = ("DRL (thesis 3.4.5.3): Q-learning with a learned reward "
                                  "network, two-step table per push state")


@hookimpl
def polaris_register(registry: Registry) -> None:
    registry.add_strategy(DrlStep)
