"""Trials, the Gym env and training push each robot with its own pendulum (robot.toml
``[push]``, push.robot_pendulum): the force model's impulse, the timeline's pendulum,
``polaris push --json``, the q-learning and gym distances; a CMP table made for
another robot is no warm start.  Polaris, which declares no ``[push]``, keeps the
thesis's 2 kg / 1.4 m / 30-40-50 cm."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from polaris_cli import plugins
from polaris_cli.backends.fake import FakeBackend
from polaris_cli.experiment import TrialSpec
from polaris_cli.push import THESIS_PENDULUM, pendulum_force, pendulum_impulse, robot_pendulum
from polaris_cli.qlearning import DISTANCE_OF, distance_of, split_key
from polaris_cli.robot import load_robot
from polaris_cli.testing import run_cli
from polaris_cli.trial import make_push, run_trial
from polaris_cli.types import THESIS_DISTANCES, Push

KID = Path(__file__).resolve().parent / "robots" / "kid"  # [push] scale = "delta_v"
OWN_PUSH = 'mass_kg = 1.0\ndistances_m = [0.2, 0.25, 0.3]\nscale = "delta_v"\n'


def _mini(folder: Path, push: str = OWN_PUSH) -> Path:
    """robot_copy renamed 'mini', with a [push] table (Polaris's mass, so delta_v
    scales the declared mass by 6.902 / 6.9)."""
    toml = (folder / "robot.toml").read_text().replace('name = "polaris"', 'name = "mini"')
    (folder / "robot.toml").write_text(toml + "\n[push]\n" + push)
    return folder


def _spec(**kw: Any) -> TrialSpec:
    base: dict[str, Any] = {"strategy": "open_loop", "backend": "fake", "direction": "front",
                            "distance_m": 0.4, "seed": 3}
    return TrialSpec(**{**base, **kw})


# ------------------------------------------------------------------ trial.py


def test_force_model_push_is_the_robots_scaled_pendulum() -> None:
    pend = robot_pendulum(KID)
    assert pend.scale == "delta_v" and pend.mass < 1.0  # 2 kg x 2.87 / 6.9
    spec = _spec(robot=str(KID), release_offset_m=0.02, push_height_m=0.01)
    p = make_push(spec, 1.0)
    assert p.force == pend.force(0.42) == pendulum_force(0.42, pend.mass, 1.4)
    assert p.impulse == pytest.approx(pendulum_impulse(0.42, pend.mass, 1.4))
    assert p.force < 0.5 * make_push(_spec(release_offset_m=0.02), 1.0).force
    assert (p.angle_deg, p.t_start, p.duration, p.height) == (180.0, 1.0, 0.1, 0.01)
    # the loaded spec, given, is the same as the name
    assert make_push(spec, 1.0, load_robot(KID)) == p
    # a given impulse is the impulse, on any robot
    assert make_push(_spec(robot=str(KID), distance_m=None, impulse_ns=2.0), 0.0).impulse == \
        pytest.approx(2.0)


def test_polaris_force_model_push_is_the_thesis_pendulums() -> None:
    for d in THESIS_DISTANCES:
        p = make_push(_spec(distance_m=d, release_offset_m=-0.01), 0.5)
        assert p.force == pendulum_force(d - 0.01)  # bit for bit: 2 kg, 1.4 m
    assert make_push(_spec(distance_m=0.5), 1.0).force == pytest.approx(26.9, abs=0.1)


def test_fake_trial_timeline_and_impulse_follow_the_robot() -> None:
    kid = run_trial(_spec(robot=str(KID)))
    pend = robot_pendulum(KID)
    assert kid.impulse_ns == pytest.approx(pend.impulse(0.4))
    assert kid.force_n == pend.force(0.4)
    assert kid.timeline[0][1] == f"push {pend.force(0.4):.1f} N for 0.10 s on the front (180°)"
    polaris = run_trial(_spec())
    assert polaris.timeline[0][1] == f"push {pendulum_force(0.4):.1f} N for 0.10 s on the " \
                                     "front (180°)"
    assert polaris.impulse_ns == pytest.approx(pendulum_impulse(0.4))


class _PendulumFake(FakeBackend):
    """The fake backend with a pendulum body that delivers the force model's impulse."""

    name = "fake_pendulum_test"
    pendulum_impulse: float | None = None

    def apply_pendulum(self, push: Push, distance: float) -> None:
        self.apply_push(push)
        self.pendulum_impulse = push.impulse


@pytest.fixture
def pendulum_backend() -> Any:
    class Plugin:
        @plugins.hookimpl
        def polaris_register(self, registry: plugins.Registry) -> None:
            registry.add_backend(_PendulumFake)

    plugins.register_plugin(Plugin(), "fake_pendulum_test_plugin")
    yield _PendulumFake.name
    plugins.unregister_plugin("fake_pendulum_test_plugin")


def test_pendulum_model_timeline_names_the_robots_pendulum(pendulum_backend: str) -> None:
    pb = {"backend": pendulum_backend, "options": (("push_model", "pendulum"),)}
    polaris = run_trial(_spec(**pb))
    assert polaris.timeline[0][1] == ("pendulum (2 kg, 1.4 m rope) released 0.400 m away "
                                      "hits the front (180°)")
    kid = run_trial(_spec(robot=str(KID), **pb))
    mass = robot_pendulum(KID).mass
    assert kid.timeline[0][1] == (f"pendulum ({mass:.3g} kg, 1.4 m rope) released 0.400 m "
                                  "away hits the front (180°)")
    assert f"{mass:.3g}" == "0.833"
    assert kid.delivered_impulse_ns == pytest.approx(robot_pendulum(KID).impulse(0.4))


def test_push_json_reports_the_pendulum(robot_copy: Path) -> None:
    out = run_cli("push", "--robot", str(_mini(robot_copy)), "--strategy", "open_loop",
                  "--dist", "25", "--backend", "fake", "--json")
    assert out.returncode == 0, out.stderr
    doc = json.loads(out.stdout)
    pend = robot_pendulum(robot_copy)
    assert doc["push"]["pendulum"] == json.loads(json.dumps(pend.to_dict()))
    assert doc["push"]["impulse_ns"] == pytest.approx(pend.impulse(0.25))
    out = run_cli("push", "--strategy", "open_loop", "--impulse", "0.5", "--backend", "fake",
                  "--json")
    assert out.returncode == 0, out.stderr
    assert json.loads(out.stdout)["push"]["pendulum"] is None


# ------------------------------------------------------------------ distances


def test_qlearning_and_gym_distances_follow_the_robot(robot_copy: Path) -> None:
    import polaris_cli.gym_env as ge

    mini = load_robot(_mini(robot_copy))
    assert distance_of(mini) == {"light": 0.2, "medium": 0.25, "strong": 0.3}
    assert split_key("front-strong", mini) == ("front", 0.3)
    assert split_key("left-light", str(robot_copy)) == ("left", 0.2)
    # Polaris, or no robot: the thesis's
    assert distance_of("polaris") == DISTANCE_OF == distance_of()
    assert split_key("front-strong") == split_key("front-strong", "polaris") == ("front", 0.5)
    env = ge.PushRecoveryEnv(robot=str(robot_copy), backend="fake")
    assert env.distances == (0.2, 0.25, 0.3)
    seen = {env.reset(seed=s)[1]["distance_m"] for s in range(12)}
    assert seen <= {0.2, 0.25, 0.3} and len(seen) > 1
    env.close()
    env = ge.PushRecoveryEnv(backend="fake")
    assert env.distances == THESIS_DISTANCES and env.pendulum is THESIS_PENDULUM
    env.close()


# ------------------------------------------------------------------ training


def _trainer(tmp_path: Path, robot: str) -> Any:
    from dataclasses import replace

    from polaris_cli.training import Trainer, presets

    cfg = replace(presets()["fast"], strategy="rl", backend="fake", budget=48, seed=5,
                  surfaces=("concrete",), batch=2, robot=robot)
    return Trainer(cfg, tmp_path / "out")


def test_training_pushes_with_the_robots_distances_and_skips_another_robots_cmp_table(
        robot_copy: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    tr = _trainer(tmp_path, str(_mini(robot_copy)))
    spec = tr.item("front-strong", 0, 0, (0,) * 9, (0,) * 9)[0]
    assert spec.distance_m == 0.3
    nominal = tuple(int(v) for v in tr.grid.nominal)
    assert tr.starts("front-strong") == ([nominal], [nominal])  # no CMP rows
    tr.starts("back-light")
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1, err  # said once, in one line
    assert err[0].startswith("polaris: warning: no CMP warm start")
    assert "'polaris', not 'mini'" in err[0] and "polaris tune-cmp --robot mini" in err[0]


def test_polaris_training_still_warm_starts_from_the_cmp_table(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    tr = _trainer(tmp_path, "polaris")
    assert tr.item("front-strong", 0, 0, (0,) * 9, (0,) * 9)[0].distance_m == 0.5
    rows = tr.starts("front-strong")
    assert len(rows[0]) >= 1 and len(rows[1]) >= 1
    assert "warm start" not in capsys.readouterr().err
    # the table's step, snapped, comes first (before the nominal walk)
    from polaris_cli.cmp_table import apply_deltas
    from polaris_plugins.cmp import load_table

    entry = load_table()["front-strong"]
    assert rows[0][0] == tuple(int(v) for v in tr.grid.nearest(
        apply_deltas(tr.robot, entry[0]).to_array()))
