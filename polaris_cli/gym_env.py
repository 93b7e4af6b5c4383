"""Gymnasium environment wrapping one push trial: ``polaris/PushRecovery-v0``.

One episode = one push trial of the thesis protocol (trial.py), cut at the moment a
strategy would decide:

* ``reset``: a new robot walks in place; after two steps it is hit (direction and
  release distance drawn from the eval protocol's grid with the env's generator: the
  four sides and the robot's pendulum's three distances, ``env.distances``, the
  thesis's 30 / 40 / 50 cm on Polaris; or fixed by ``direction=`` / ``distance=``);
  the simulation runs until ``delay`` s (0.05) after the push started, feeding every
  IMU sample to the push detector.
* observation (``Box``, float32): the one-hot of the detector's state (the 14 of
  ``State.all()``; the first event's state, ``stable`` if none yet) followed by the
  last ``imu_samples`` IMU samples, each ``acc (3, m/s²) + gyro (3, rad/s)``, oldest
  first, clipped to +-200 m/s² and +-50 rad/s.
* action (``Box [-1, 1]^9``): the nine Table 3.4 parameters, scaled linearly onto
  the robot's ranges (-1 = minimum, +1 = maximum), for the first recovery step; the
  second step is the robot's nominal walk (the thesis's step 1, learned first); the
  first foot follows the thesis rule for the *true* push direction.
* ``step``: the plan goes to the gait, the trial runs to ``window`` s after the push;
  reward +100 if the robot recovered (did not fall and took the step), else -100
  (thesis §3.4.5.2); the episode always terminates after this one step.

``backend="fake"`` (the reduced-order model) makes it fast and deterministic for
tests; the default is pybullet, the evaluated backend.  ``register_envs`` is the
``gymnasium.envs`` entry point (for Gymnasium < 1.0, which loads plugins) and also runs
when this module is imported (Gymnasium 1.x dropped plugin loading): after
``import polaris_cli.gym_env``, ``gymnasium.make("polaris/PushRecovery-v0")`` works, as
does ``gymnasium.make("polaris_cli.gym_env:polaris/PushRecovery-v0")`` with no import;
calling it twice is harmless.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from polaris_cli.calibration_files import load_default_calibration
from polaris_cli.detectors import make_detector
from polaris_cli.errors import KinematicsError
from polaris_cli.experiment import THESIS_DIRECTIONS as DIRECTIONS
from polaris_cli.experiment import TrialSpec
from polaris_cli.push import robot_pendulum
from polaris_cli.robot import load_robot
from polaris_cli.stepout import first_foot, param_bounds
from polaris_cli.trial import build_rig, judge_success
from polaris_cli.types import Direction, ImuSample, Observation, State, StepPlan, WalkParams

ENV_ID = "polaris/PushRecovery-v0"
STATES = State.all()
ACC_CLIP, GYRO_CLIP = 200.0, 50.0


class _Hook:
    """Tick hook: IMU window + detector; hands over a pending plan once."""

    def __init__(self, detector: Any, n: int) -> None:
        self.detector = detector
        self.samples: deque[ImuSample] = deque(maxlen=n)
        self.first: State | None = None
        self.pending: StepPlan | None = None

    def __call__(self, obs: Observation, samples: Sequence[ImuSample]) -> StepPlan | None:
        for s in samples:
            self.samples.append(s)
            ev = self.detector.update(s)
            if ev is not None and self.first is None:
                self.first = ev.state
        plan, self.pending = self.pending, None
        return plan


class PushRecoveryEnv(gym.Env):
    """One push, one decision (see the module docstring)."""

    metadata = {"render_modes": []}

    def __init__(self, robot: str = "polaris", backend: str = "pybullet",
                 surface: str | Sequence[str] = "concrete", direction: str | None = None,
                 distance: float | None = None, window: float = 3.0, delay: float = 0.05,
                 imu_samples: int = 20, detector: str = "accel",
                 options: dict[str, Any] | None = None) -> None:

        self.robot = load_robot(robot)
        #: the robot's pendulum (robot.toml [push]; the thesis's on Polaris)
        self.pendulum = robot_pendulum(self.robot)
        self.distances: tuple[float, float, float] = self.pendulum.distances
        self.backend_name = backend
        self.surfaces = (surface,) if isinstance(surface, str) else tuple(surface)
        self.direction, self.distance = direction, distance
        self.window, self.delay, self.n_imu = float(window), float(delay), int(imu_samples)
        self.detector_name = detector
        self.options = dict(options or {})
        self.lo, self.hi = param_bounds(self.robot)
        n_obs = len(STATES) + 6 * self.n_imu
        low = np.concatenate([np.zeros(len(STATES)),
                              np.tile([-ACC_CLIP] * 3 + [-GYRO_CLIP] * 3, self.n_imu)])
        high = np.concatenate([np.ones(len(STATES)),
                               np.tile([ACC_CLIP] * 3 + [GYRO_CLIP] * 3, self.n_imu)])
        self.observation_space = spaces.Box(low.astype(np.float32), high.astype(np.float32),
                                            shape=(n_obs,), dtype=np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(9,), dtype=np.float32)
        self._rig: Any = None
        self._done = True

    # ------------------------------------------------------------------ helpers
    def scale_action(self, action: np.ndarray) -> np.ndarray:
        a = np.clip(np.asarray(action, dtype=float).reshape(9), -1.0, 1.0)
        return self.lo + (a + 1.0) / 2.0 * (self.hi - self.lo)

    def _obs(self) -> np.ndarray:
        onehot = np.zeros(len(STATES))
        st = self._hook.first or State("stable")
        onehot[[s.name for s in STATES].index(st.name)] = 1.0
        imu = np.zeros((self.n_imu, 6))
        samples = list(self._hook.samples)[-self.n_imu:]
        for i, s in enumerate(samples, start=self.n_imu - len(samples)):
            imu[i, :3] = np.clip(s.acc, -ACC_CLIP, ACC_CLIP)
            imu[i, 3:] = np.clip(s.gyro, -GYRO_CLIP, GYRO_CLIP)
        return np.concatenate([onehot, imu.reshape(-1)]).astype(np.float32)

    def _close_backend(self) -> None:
        if self._rig is not None:
            self._rig.close()
            self._rig = None

    # ------------------------------------------------------------------ gym API
    def reset(self, *, seed: int | None = None,
              options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)

        self._close_backend()
        rng = self.np_random
        opts = options or {}
        # a cell of the eval protocol's grid (the thesis's sides, the robot's distances):
        # the pushes eval scores
        direction = opts.get("direction", self.direction) or \
            DIRECTIONS[rng.integers(len(DIRECTIONS))]
        distance = opts.get("distance", self.distance) or \
            self.distances[rng.integers(len(self.distances))]
        surface = self.surfaces[int(rng.integers(len(self.surfaces)))]
        trial_seed = int(rng.integers(2**31 - 1))
        spec = TrialSpec(strategy="random", surface=surface, robot=self.robot.name,
                         backend=self.backend_name, direction=direction,
                         distance_m=float(distance), seed=trial_seed,
                         options=tuple(sorted(self.options.items())))
        self._spec = spec
        cal = load_default_calibration(self.robot, self.options.get("calibration"),
                                       warn=False, backend=self.backend_name, surface=surface)
        self._hook = _Hook(make_detector(self.detector_name, cal), self.n_imu)
        rig = self._rig = build_rig(spec, self.robot, [self._hook])
        self.t_push = rig.t_push
        while (rig.loop.obs is None or rig.loop.obs.t < self.t_push + self.delay) \
                and not rig.judge.fell:
            rig.loop.tick()
        self._done = False
        info = {"direction": direction, "distance_m": float(distance), "surface": surface,
                "trial_seed": trial_seed}
        return self._obs(), info

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:

        if self._done:
            raise RuntimeError("call reset() before step()")
        params = WalkParams.from_array(self.scale_action(action))
        d = Direction[self._spec.direction.upper()]
        strength = self.pendulum.strength_of(float(self._spec.distance_m))
        plan = StepPlan((params, self.robot.walk), first_foot(State("push", d, strength)),
                        note="gym action")
        self._hook.pending = plan
        rig = self._rig
        steps0 = rig.gait.steps_taken
        fell = rig.judge.fell
        try:
            while not rig.judge.fell and rig.loop.obs is not None and \
                    rig.loop.obs.t < self.t_push + self.window:
                rig.loop.tick()
            fell = rig.judge.fell
        except KinematicsError:  # a step the legs cannot reach mid-fall (not a config error)
            fell = True
        acted = rig.gait.steps_taken > steps0 or rig.gait.step is not None
        success = judge_success(not fell, acted, reacts=True)
        self._done = True
        obs = self._obs()
        self._close_backend()
        return obs, 100.0 if success else -100.0, True, False, {
            "survived": not fell, "acted": acted, "success": success,
            "params": params.to_array().tolist()}

    def close(self) -> None:
        self._close_backend()


def register_envs() -> None:
    """Called by Gymnasium's plugin loader (entry point group ``gymnasium.envs``)."""
    if ENV_ID not in gym.registry:
        gym.register(ENV_ID, entry_point="polaris_cli.gym_env:PushRecoveryEnv",
                     max_episode_steps=1)


# Gymnasium >= 1.0 no longer loads ``gymnasium.envs`` entry points by itself, so the
# id is registered when this module is imported: ``import polaris_cli.gym_env`` then
# ``gymnasium.make("polaris/PushRecovery-v0")``, or in one go
# ``gymnasium.make("polaris_cli.gym_env:polaris/PushRecovery-v0")``.
register_envs()
