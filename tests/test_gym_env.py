"""polaris/PushRecovery-v0: Gymnasium's checker, registration, rewards (fake backend)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium.utils.env_checker import check_env

import polaris_cli.gym_env as ge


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
