"""The reward network now lives in the core (polaris_cli/reward_net.py), because
``polaris train`` (core) trains it; this name stays so that existing imports work."""

from polaris_cli.reward_net import (
    DEFAULT_NET,
    THESIS_NET,
    NetConfig,
    build,
    forward_np,
    train,
    weights_to_json,
)

__all__ = ["DEFAULT_NET", "THESIS_NET", "NetConfig", "build", "forward_np", "train",
           "weights_to_json"]
