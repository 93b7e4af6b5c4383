"""Plugin discovery: entry points are the only door; fixtures register and remove."""

from __future__ import annotations

import json
import subprocess
import textwrap
from collections.abc import Iterator
from pathlib import Path

import pytest
import typer
from typer.testing import CliRunner

from polaris_cli import plugins
from polaris_cli.errors import PluginError, UnknownNameError
from polaris_cli.strategy import Strategy
from polaris_cli.testing import run_cli
from polaris_cli.types import Observation, PushEvent, StepPlan


class _EchoStrategy(Strategy):
    name = "echo_test"
    description = "does nothing; registered by a test fixture"

    def react(self, event: PushEvent, obs: Observation) -> StepPlan | None:
        return None


class _FixturePlugin:
    @plugins.hookimpl
    def polaris_register(self, registry: plugins.Registry) -> None:
        registry.add_strategy(_EchoStrategy)


@pytest.fixture
def fixture_plugin() -> Iterator[str]:
    plugins.register_plugin(_FixturePlugin(), "fixture_plugin")
    yield "fixture_plugin"
    plugins.unregister_plugin("fixture_plugin")


def test_builtin_plugins_come_from_entry_points() -> None:
    reg = plugins.get_registry()
    assert "polaris" in reg.names("robot")
    assert "fake" in reg.names("backend")
    info = reg.plugins[reg.entries["robot"]["polaris"].plugin]
    assert info.source.startswith("entry point of polaris-cli")


def test_fixture_plugin_registered_and_removed(fixture_plugin: str) -> None:
    reg = plugins.get_registry()
    assert reg.get("strategy", "echo_test") is _EchoStrategy
    assert reg.plugins[fixture_plugin].registers == ["strategy:echo_test"]
    plugins.unregister_plugin(fixture_plugin)
    assert "echo_test" not in plugins.get_registry().names("strategy")


def test_builtin_plugin_registers_the_shipped_servo_and_imu_files() -> None:
    reg = plugins.get_registry()
    assert {"servo", "imu"} <= set(plugins.KINDS)
    assert {"MX-28", "MX-64", "MX-106", "XM430-W350", "XM540-W270",
            "XL430-W250"} <= set(reg.names("servo"))
    assert {"phidget_spatial_precision", "mpu6050", "bno055"} <= set(reg.names("imu"))
    mx = reg.entries["servo"]["MX-106"]
    assert mx.plugin == reg.entries["backend"]["fake"].plugin  # the core's own plugin
    assert Path(mx.load()).name == "mx106.toml" and "MX-106" in mx.description
    assert Path(reg.get("imu", "bno055")).name == "bno055.toml"
    with pytest.raises(UnknownNameError, match="choose one of: .*XM430-W350"):
        reg.get("servo", "AX-12")
    with pytest.raises(UnknownNameError, match="choose one of: bno055, mpu6050"):
        reg.get("imu", "nope")


def test_add_servo_and_add_imu_are_listed(tmp_path: Path) -> None:
    class Files:
        @plugins.hookimpl
        def polaris_register(self, registry: plugins.Registry) -> None:
            registry.add_servo("TEAM-S", tmp_path / "s.toml", "a servo")
            registry.add_imu("team_i", tmp_path / "i.toml", "an IMU")

    plugins.register_plugin(Files(), "files_plugin")
    try:
        reg = plugins.get_registry()
        assert reg.plugins["files_plugin"].registers == ["servo:TEAM-S", "imu:team_i"]
        assert reg.get("servo", "TEAM-S") == tmp_path / "s.toml"
        assert reg.entries["imu"]["team_i"].description == "an IMU"
    finally:
        plugins.unregister_plugin("files_plugin")


def test_plugins_command_lists_servos_and_imus() -> None:
    out = run_cli("plugins", "--json", timeout=120)
    assert out.returncode == 0, out.stderr
    doc = json.loads(out.stdout)
    assert doc["registered"]["servo"]["XM430-W350"]["plugin"] == "backends"
    assert doc["registered"]["imu"]["bno055"]["plugin"] == "backends"
    row = next(p for p in doc["plugins"] if p["plugin"] == "backends")
    assert "servo:MX-106" in row["registers"] and "imu:mpu6050" in row["registers"]
    human = run_cli("plugins", timeout=120, env={"COLUMNS": "80"})
    assert human.returncode == 0, human.stderr
    assert "servo:XL430-W250" in human.stdout + human.stderr


def test_unknown_name_lists_choices() -> None:
    with pytest.raises(UnknownNameError, match="choose one of: .*fake"):
        plugins.get_registry().get("backend", "nope")


def test_duplicate_name_is_rejected(fixture_plugin: str) -> None:
    class Twin:
        @plugins.hookimpl
        def polaris_register(self, registry: plugins.Registry) -> None:
            registry.add_strategy(_EchoStrategy)

    plugins.register_plugin(Twin(), "twin_plugin")
    try:
        with pytest.raises(PluginError, match="registered by both plugin"):
            plugins.get_registry()
    finally:
        plugins.unregister_plugin("twin_plugin")


def _make_dist(root: Path, name: str, module_body: str) -> None:
    """A plugin package with real dist-info metadata, as pip would install it."""
    pkg = root / name
    pkg.mkdir()
    (pkg / "__init__.py").write_text(textwrap.dedent(module_body))
    info = root / f"{name}-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {name}\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text(f"[polaris]\n{name} = {name}\n")


def _polaris(args: list[str], extra_path: Path) -> subprocess.CompletedProcess[str]:
    return run_cli(*args, env={"PYTHONPATH": str(extra_path)}, timeout=120)


def test_third_party_plugin_discovered_through_entry_point(tmp_path: Path) -> None:
    _make_dist(tmp_path, "team_strategy", """
        from polaris_cli.plugins import hookimpl
        from polaris_cli.strategy import Strategy

        class Lean(Strategy):
            name = "lean_forward"
            def react(self, event, obs):
                return None

        @hookimpl
        def polaris_register(registry):
            registry.add_strategy(Lean)
    """)
    out = _polaris(["plugins", "--json"], tmp_path)
    assert out.returncode == 0, out.stderr
    doc = json.loads(out.stdout)
    row = next(p for p in doc["plugins"] if p["plugin"] == "team_strategy")
    assert row["registers"] == ["strategy:lean_forward"]
    assert row["source"] == "entry point of team_strategy 0.1"
    assert doc["registered"]["strategy"]["lean_forward"]["plugin"] == "team_strategy"


def test_broken_plugin_is_named_and_others_still_work(tmp_path: Path) -> None:
    _make_dist(tmp_path, "broken_plugin", "import does_not_exist_anywhere\n")
    out = _polaris(["plugins", "--json"], tmp_path)
    assert out.returncode == 0
    assert "plugin 'broken_plugin'" in out.stderr and "failed to load" in out.stderr
    doc = json.loads(out.stdout)
    row = next(p for p in doc["plugins"] if p["plugin"] == "broken_plugin")
    assert "does_not_exist_anywhere" in row["error"]
    assert "polaris" in doc["registered"]["robot"]


class _CommandPlugin:
    """Adds one command, tries to take a core command's name, as a careless plugin might."""

    @plugins.hookimpl
    def polaris_register_commands(self, app: typer.Typer) -> None:
        @app.command("hello-test")
        def hello() -> None:
            """Say hello."""
            typer.echo("hello from a plugin")

        @app.command("push")
        def not_push() -> None:
            typer.echo("not the real push")


class _BrokenCommandPlugin:
    @plugins.hookimpl
    def polaris_register_commands(self, app: typer.Typer) -> None:
        @app.command("half-made")
        def half() -> None:
            pass

        raise RuntimeError("command plugin broke")


def _app_with_core_push() -> typer.Typer:
    app = typer.Typer()

    @app.command("push")
    def push() -> None:
        typer.echo("the real push")

    return app


def test_plugin_commands_come_through_the_hook_and_never_replace_a_core_one(
        capsys: pytest.CaptureFixture[str]) -> None:
    plugins.register_plugin(_CommandPlugin(), "command_plugin")
    plugins.register_plugin(_BrokenCommandPlugin(), "broken_command_plugin")
    try:
        app = _app_with_core_push()
        plugins.register_commands(app)
    finally:
        plugins.unregister_plugin("command_plugin")
        plugins.unregister_plugin("broken_command_plugin")
    err = capsys.readouterr().err
    assert "plugin 'command_plugin' adds command 'push'" in err
    assert "plugin 'broken_command_plugin' failed to add its commands" in err
    runner = CliRunner()
    assert runner.invoke(app, ["push"]).output == "the real push\n"
    assert runner.invoke(app, ["hello-test"]).output == "hello from a plugin\n"
    names = [c.name for c in app.registered_commands]
    assert "half-made" not in names  # a failed plugin leaves nothing half registered
    assert "tune-cmp" in names  # the built-in cmp plugin's, through the same door


def test_third_party_command_through_entry_point(tmp_path: Path) -> None:
    _make_dist(tmp_path, "team_command", """
        import typer

        from polaris_cli.plugins import hookimpl

        @hookimpl
        def polaris_register_commands(app):
            @app.command("team-hello")
            def team_hello(name: str = typer.Option("robot", "--name")):
                '''Greet from the team's plugin.'''
                print(f"hello {name}")
    """)
    out = _polaris(["team-hello", "--name", "polaris"], tmp_path)
    assert out.returncode == 0, out.stderr
    assert out.stdout == "hello polaris\n"
    listed = _polaris(["--help"], tmp_path).stdout
    assert "team-hello" in listed and "tune-cmp" in listed
