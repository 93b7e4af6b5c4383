"""polaris/PushRecovery-v0: Gymnasium's checker, registration, rewards (fake backend)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import polaris_cli.gym_env as ge
from polaris_cli.errors import ConfigError, ParameterError, UnknownNameError


def test_env_checker_passes() -> None:
    env = ge.PushRecoveryEnv(backend="fake")
    check_env(env, skip_render_check=True)
    env.close()


def test_registered_and_idempotent() -> None:
    ge.register_envs()
    ge.register_envs()
    env = gym.make("polaris/PushRecovery-v0", backend="fake")
    obs, info = env.reset(seed=1)
    assert env.observation_space.contains(obs)
    assert info["direction"] in ge.DIRECTIONS
    env.close()
    env = gym.make("polaris_cli.gym_env:polaris/PushRecovery-v0", backend="fake")
    env.close()


def test_one_step_episode_and_thesis_reward() -> None:
    env = ge.PushRecoveryEnv(backend="fake", direction="front", distance=0.3)
    nominal = (env.robot.walk.to_array() - env.lo) / (env.hi - env.lo) * 2 - 1
    obs, _ = env.reset(seed=0)
    obs, r, term, trunc, info = env.step(nominal.astype(np.float32))
    assert term and not trunc and r in (100.0, -100.0)
    assert (r > 0) == info["success"]
    assert obs.shape == env.observation_space.shape
    np.testing.assert_allclose(env.scale_action(np.ones(9)), env.hi)
    np.testing.assert_allclose(env.scale_action(-np.ones(9)), env.lo)
    # a light front push on the fake model is recovered by the nominal step
    assert info["success"]
    env.close()


def test_same_seed_same_episode() -> None:
    env = ge.PushRecoveryEnv(backend="fake")
    a, ia = env.reset(seed=3)
    b, ib = env.reset(seed=3)
    assert ia == ib
    np.testing.assert_array_equal(a, b)
    env.close()


def _raise(exc: Exception):  # noqa: ANN202
    def tick() -> None:
        raise exc
    return tick


def test_an_unreachable_step_mid_push_is_a_fall() -> None:
    """KinematicsError while the push plays out (legs asked past their reach) is the
    one error the env scores as a failed push."""
    from polaris_cli.errors import KinematicsError

    env = ge.PushRecoveryEnv(backend="fake", direction="front", distance=0.3)
    env.reset(seed=0)
    env._rig.loop.tick = _raise(KinematicsError("left leg target out of reach"))
    _, r, term, _, info = env.step(np.zeros(9, dtype=np.float32))
    assert term and r == -100.0 and not info["survived"] and not info["success"]
    env.close()


@pytest.mark.parametrize("exc", [
    ConfigError("surfaces/x.toml", "friction", "is negative", "make it > 0"),
    ParameterError("--latency-ms -5 must be >= 0"),
    UnknownNameError("detector", "acel", ["accel"]),
])
def test_a_configuration_error_mid_push_raises_instead_of_scoring_a_fall(
        exc: Exception) -> None:
    env = ge.PushRecoveryEnv(backend="fake", direction="front", distance=0.3)
    env.reset(seed=0)
    env._rig.loop.tick = _raise(exc)
    with pytest.raises(type(exc)):
        env.step(np.zeros(9, dtype=np.float32))
    env.close()


def test_a_misconfigured_env_raises_on_reset() -> None:
    env = ge.PushRecoveryEnv(backend="fake", surface="ice")
    with pytest.raises(UnknownNameError, match="surface 'ice'"):
        env.reset(seed=0)
    env.close()
