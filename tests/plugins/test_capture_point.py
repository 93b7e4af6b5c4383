"""capture_point: velocity from the IMU, capture point from FK, step toward it."""

import numpy as np

from polaris_cli.robot import load_robot
from polaris_cli.types import ImuSample, Observation, PushEvent, State
from polaris_plugins.capture_point import CapturePoint

ROBOT = load_robot("polaris")


def _feed(s: CapturePoint, acc_xy: tuple[float, float], seconds: float, t0: float) -> float:
    t = t0
    for _ in range(round(seconds * 1000)):
        t += 0.001
        sample = ImuSample(t, np.array([acc_xy[0], acc_xy[1], 9.81]), np.zeros(3))
        s.observe(None, [sample])  # type: ignore[arg-type]
    return t


def _obs(t: float) -> Observation:
    return Observation(t, ROBOT.home_q.copy(), np.zeros(ROBOT.dof),
                       ImuSample(t, np.array([0, 0, 9.81]), np.zeros(3)))


def test_push_velocity_is_estimated_from_the_accelerometer() -> None:
    s = CapturePoint()
    s.reset(ROBOT)
    t = _feed(s, (0.0, 0.0), 1.0, 0.0)
    t = _feed(s, (3.0, 0.0), 0.1, t)  # 0.3 m/s forward in 0.1 s
    assert 0.2 < s.vel[0] < 0.32 and abs(s.vel[1]) < 1e-6
    xi, com, _ = s.capture_point(ROBOT.home_q)
    assert xi[0] > com[0]


def test_step_goes_the_way_the_robot_is_pushed() -> None:
    for acc, state, check in [((3.0, 0.0), "back-strong", lambda p: p.step_x > 0.02),
                              ((-3.0, 0.0), "front-strong", lambda p: p.step_x < -0.02),
                              ((0.0, 3.0), "right-strong", lambda p: p.step_y > 0.0)]:
        s = CapturePoint()
        s.reset(ROBOT)
        t = _feed(s, (0.0, 0.0), 1.0, 0.0)
        t = _feed(s, acc, 0.1, t)
        plan = s.react(PushEvent(t, State.parse(state)), _obs(t))
        assert plan is not None and check(plan.steps[0]), state
        ROBOT.check_params(plan.steps[0])
        ROBOT.check_params(plan.steps[1])
    assert plan.first_foot == "left"  # pushed to the left: the left foot steps out
