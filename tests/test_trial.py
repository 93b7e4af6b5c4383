"""One push trial on the fake backend: deterministic, judged from truth."""

import numpy as np
import pytest

from polaris_cli.errors import ParameterError
from polaris_cli.experiment import TrialOptions, TrialSpec
from polaris_cli.trial import make_push, run_trial


def _spec(**kw) -> TrialSpec:  # noqa: ANN003
    base = {"strategy": "cmp", "backend": "fake", "direction": "back", "distance_m": 0.4,
            "seed": 3}
    base.update(kw)
    return TrialSpec(**base)


def test_trial_is_deterministic_for_a_seed() -> None:
    a, b = run_trial(_spec()), run_trial(_spec())
    assert a == b
    assert a.model_label.startswith("reduced-order LIPM")


def test_pendulum_push_from_distance() -> None:
    p = make_push(_spec(direction="front", distance_m=0.5), 1.0)
    assert p.force == pytest.approx(26.9, abs=0.1) and p.duration == 0.1
    assert p.angle_deg == 180.0 and p.t_start == 1.0


def test_push_by_impulse() -> None:
    p = make_push(_spec(distance_m=None, impulse_ns=3.0), 0.5)
    assert p.impulse == pytest.approx(3.0)
    with pytest.raises(ParameterError):
        make_push(_spec(distance_m=None, impulse_ns=-1.0), 0.5)


def test_no_push_is_survived_and_a_huge_one_is_not() -> None:
    calm = run_trial(_spec(strategy="open_loop", distance_m=None, impulse_ns=0.0))
    assert calm.survived and calm.success and not calm.acted
    huge = run_trial(_spec(strategy="open_loop", distance_m=None, impulse_ns=20.0))
    assert not huge.survived and not huge.success
    assert huge.fell_at is not None and 0 < huge.fell_at < 3.0


def test_reactive_strategy_records_detection_and_plan() -> None:
    r = run_trial(_spec(strategy="cmp", direction="back", distance_m=0.4))
    assert r.detected is not None and r.detected.startswith("back-")  # the side it was hit
    assert 0 < r.detect_latency < 0.1  # after the push started, within the window
    assert r.acted and len(r.plan) == 2  # the CMP table's two steps, taken
    assert [e for _, e in r.timeline if e.startswith("plan: cmp back-")]


def test_the_strategy_is_told_the_declared_surface_before_reset() -> None:
    from polaris_cli import plugins
    from polaris_cli.strategy import Strategy

    calls: list[tuple[str, str]] = []

    class Ground(Strategy):
        name = "ground_test"

        def set_surface(self, surface: str) -> None:
            calls.append(("surface", surface))

        def reset(self, robot, seed=0) -> None:  # noqa: ANN001
            calls.append(("reset", robot.name))

        def react(self, event, obs):  # noqa: ANN001, ANN201
            return None

    class Plugin:
        @plugins.hookimpl
        def polaris_register(self, registry: plugins.Registry) -> None:
            registry.add_strategy(Ground)

    plugins.register_plugin(Plugin(), "ground_test_plugin")
    try:
        run_trial(_spec(strategy="ground_test", surface="turf"))
    finally:
        plugins.unregister_plugin("ground_test_plugin")
    assert calls == [("surface", "turf"), ("reset", "polaris")]


def test_sensor_latency_delays_detection_by_that_much() -> None:
    """--latency-ms reaches the controller: the IMU samples arrive that late, so the
    push is detected that much later (same push and noise)."""
    pb = {"backend": "pybullet", "options": (("gait", "thesis"),)}  # calibrated walk
    now = run_trial(_spec(**pb))
    late = run_trial(_spec(backend="pybullet", options=(("gait", "thesis"), ("latency_ms", 50.0))))
    assert now.detect_latency is not None and late.detect_latency is not None
    assert late.detect_latency - now.detect_latency == pytest.approx(0.05, abs=0.011)


def test_dcm_step_acts_at_the_detector_onset() -> None:
    """dcm_step reads the DCM, not the event's class, so it gets the detector's onset:
    within 20 ms of the push (the tick after it) where the classified event of the same
    detector comes one window later; --trigger picks either for any strategy."""
    pb = {"backend": "pybullet", "strategy": "dcm_step"}
    onset = run_trial(_spec(**pb))
    classified = run_trial(_spec(**pb, options=(("trigger", "classified"),)))
    cmp_onset = run_trial(_spec(backend="pybullet", options=(("trigger", "onset"),)))
    assert onset.detect_latency is not None and classified.detect_latency is not None
    assert 0 < onset.detect_latency <= 0.02
    assert classified.detect_latency - onset.detect_latency >= 0.03
    assert cmp_onset.detect_latency == onset.detect_latency  # same walk, same crossing
    with pytest.raises(ParameterError, match="classified, onset"):
        TrialOptions.of([("trigger", "soon")])


def test_the_walk_mirrors_with_its_first_foot() -> None:
    """Polaris is mirror symmetric: started on the right foot, a hit on the left side
    goes as a hit on the right side does when it starts on the left (pybullet)."""
    kw = {"strategy": "open_loop", "backend": "pybullet", "distance_m": None,
          "impulse_ns": 2.7, "push_phase": 0.25, "seed": 1}
    a = run_trial(TrialSpec(direction="right", **kw))
    b = run_trial(TrialSpec(direction="left", options=(("first_foot", "right"),), **kw))
    c = run_trial(TrialSpec(direction="left", **kw))
    assert a.survived == b.survived
    assert a.fell_at == pytest.approx(b.fell_at) if a.fell_at is not None else b.fell_at is None
    assert a.survived != c.survived  # the walk's start, not the model, makes the sides differ


def test_push_after_more_cycles() -> None:
    r = run_trial(_spec(strategy="open_loop", options=(("push_after_cycles", 3),)))
    assert r.timeline[0][0] == pytest.approx(2 * 3 * 0.325, abs=1e-9)


def test_an_event_before_the_push_can_come_is_noted_not_answered_and_rearms() -> None:
    """The protocol pushes only after the first two steps (trial.arm_time): a detector
    event before (a randomised world's start-up) is noted in the timeline, the strategy
    is not told, and the detector is re-armed once the push can come."""
    from types import SimpleNamespace

    from polaris_cli.trial import _Reactor
    from polaris_cli.types import Direction, ImuSample, PushEvent, State, Strength

    class Det:  # events at t = 0.3 (start-up) and 0.9 (the push)
        rearmed = 0

        def update(self, s: ImuSample) -> PushEvent | None:
            hit = State("push", Direction.BACK, Strength.LIGHT)
            return PushEvent(s.t, hit, 1.0, 0.0) if s.t in (0.3, 0.9) else None

        def rearm(self) -> None:
            self.rearmed += 1

    class Strat:
        uses_imu = True

        def __init__(self) -> None:
            self.reacted: list[float] = []

        def observe(self, obs: object, samples: object) -> None: ...

        def react(self, ev: PushEvent, obs: object) -> None:
            self.reacted.append(ev.t)

        def replan(self, obs: object) -> None: ...

    det, strat = Det(), Strat()
    reactor = _Reactor(det, strat, 0.8, armed_at=0.65)  # type: ignore[arg-type]
    for t in (0.1, 0.3, 0.5, 0.7, 0.9, 1.1):
        sample = ImuSample(t, np.zeros(3), np.zeros(3))
        reactor(SimpleNamespace(t=t), [sample])  # type: ignore[arg-type]
    assert strat.reacted == [0.9] and reactor.first is not None and reactor.first.t == 0.9
    assert det.rearmed == 1
    assert [t for t, e in reactor.timeline if e.startswith("ignored before")] == [0.3]
