"""``polaris servo`` against the emulated bus: scan, setup (IDs, baud, idempotent), home."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap

import pytest
import typer
from typer.testing import CliRunner

from polaris_cli.backends.serial.setup import apply_setup, plan_setup
from polaris_cli.commands import servo
from polaris_cli.emulated.dynamixel import EmulatedBus, EmulatedServo, polaris_bus
from polaris_cli.robot import RobotSpec

RUNNER = CliRunner()


def _app() -> typer.Typer:
    app = typer.Typer()

    @app.callback()
    def _root() -> None: ...

    servo.register(app)
    return app


def _cli(*args: str) -> dict:
    result = RUNNER.invoke(_app(), ["servo", *args, "--json"], catch_exceptions=False)
    assert result.exit_code == 0, result.output
    return json.loads(result.stdout)


def _polaris(*args: str) -> subprocess.CompletedProcess:
    """The real entry point (cli.main) with the servo command registered."""
    code = textwrap.dedent(f"""
        import sys
        import polaris_cli.cli as cli
        from polaris_cli.commands import servo
        if "servo" not in [g.name for g in cli.app.registered_groups]:
            servo.register(cli.app)
        sys.argv = ["polaris", *{list(args)!r}]
        cli.main()
    """)
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)


@pytest.mark.parametrize("proto", [1.0, 2.0])
def test_scan_finds_20_servos_with_their_models(proto: float) -> None:
    with polaris_bus(proto, baud=57600) as bus:
        doc = _cli(
            "scan",
            "--port",
            bus.pattern,
            "--baud",
            "2000000,57600",
            "--ids",
            "0-22",
            "--protocol",
            "auto" if proto == 2.0 else "1",
        )
    assert doc["count"] == 20
    models = {s["id"]: s["model"] for s in doc["servos"]}
    assert models == {
        i: "MX-106" if i <= 12 else "MX-64" if i <= 18 else "MX-28" for i in range(1, 21)
    }
    assert {s["baud"] for s in doc["servos"]} == {57600}
    assert {s["protocol"] for s in doc["servos"]} == {proto}


@pytest.mark.parametrize("proto", [1.0, 2.0])
def test_scan_rides_out_lost_replies_and_names_missing_servos(proto: float) -> None:
    p = "1" if proto == 1.0 else "2"
    args = ("scan", "--port", "", "--baud", "2000000", "--ids", "1-20", "--protocol", p)
    with polaris_bus(proto) as bus:
        # 5% of replies lost (seeded): the robot's ids are pinged until they answer
        bus.set_fault_rates(seed=1, drop=0.05)
        doc = _cli(*[bus.path if a == "" else a for a in args])
        assert doc["count"] == 20 and doc["missing"] == [] and bus.stats.applied["drop"] > 0
        bus.clear_faults()
        bus.vanish_servo(19)
        bus.vanish_servo(20)
        r = _polaris("servo", *[bus.path if a == "" else a for a in args])
    assert r.returncode == 2, r.stderr
    line = r.stderr.strip().splitlines()[-1]
    assert "18 servo(s) answered but robot 'polaris' has 20: missing 19 (neck_yaw), " in line
    assert "20 (neck_pitch)" in line


def test_a_lost_broadcast_reply_falls_back_to_single_pings() -> None:
    # protocol 2.0, all 253 ids: one broadcast ping (sent twice); servo 7's reply lost
    # both times, so it is pinged alone
    with polaris_bus(2.0) as bus:
        bus.inject("drop", 2, servo_id=7)
        doc = _cli("scan", "--port", bus.path, "--baud", "2000000", "--protocol", "2")
        assert bus.stats.applied["drop"] == 2
    assert doc["count"] == 20 and 7 in {s["id"] for s in doc["servos"]}


@pytest.mark.parametrize("proto", [1.0, 2.0])
def test_setup_raises_baud_writes_limits_and_is_idempotent(robot: RobotSpec, proto: float) -> None:
    p = "1" if proto == 1.0 else "2"
    with polaris_bus(proto, baud=57600) as bus:
        for s in bus.servos:
            s.set("torque_enable", 1)  # set-up must switch torque off before EEPROM
        dry = _cli("setup", "--port", bus.path, "--protocol", p, "--dry-run")
        assert dry["written"] == 0 and sum(s.eeprom_writes for s in bus.servos) == 0
        regs = {c["register"] for c in dry["changes"]}
        assert {"baud_rate", "return_delay_time", "min_position_limit"} <= regs
        done = _cli("setup", "--port", bus.path, "--protocol", p)
        assert done["written"] == len(dry["changes"])
        assert all(s.baud == 2_000_000 for s in bus.servos)
        assert sum(s.eeprom_writes_under_torque for s in bus.servos) == 0
        writes = sum(s.eeprom_writes for s in bus.servos)
        assert writes == len(dry["changes"])  # only where the value differed
        again = _cli("setup", "--port", bus.path, "--protocol", p)
        assert again["changes"] == [] and again["written"] == 0
        assert sum(s.eeprom_writes for s in bus.servos) == writes
        knee = bus.servo(4)
        lo, hi = knee.get("min_position_limit"), knee.get("max_position_limit")
        assert (lo, hi) == (2048, 2048 + round(2.618 / (3.14159265 / 2048)))  # 0..150 deg


def test_setup_assigns_an_id_to_a_factory_servo(robot: RobotSpec) -> None:
    """Factory servos all answer at id 1, 57,600: connect one, give it its joint's id."""
    factory = EmulatedServo(1, "MX-64", 2.0, baud=57600)
    with EmulatedBus([factory], 2.0) as bus:
        doc = _cli(
            "setup", "--port", bus.path, "--protocol", "2", "--joint", "r_elbow", "--ids", "0-9"
        )
        assert {"id", "baud_rate"} <= {c["register"] for c in doc["changes"]}
        assert factory.id == 18 and factory.baud == 2_000_000
        again = _cli(
            "setup", "--port", bus.path, "--protocol", "2", "--joint", "r_elbow", "--ids", "15-20"
        )
        assert again["changes"] == []


def test_setup_library_refuses_the_wrong_servo(robot: RobotSpec) -> None:
    from polaris_cli.errors import DeviceError

    wrong = "robot.toml puts a MX-106 at l_knee"
    with (
        EmulatedBus([EmulatedServo(1, "MX-28", 1.0, baud=57600)], 1.0) as bus,
        pytest.raises(DeviceError, match=wrong),
    ):
        plan_setup(robot, bus.path, 1.0, joint="l_knee", scan_ids=range(0, 5))
    with polaris_bus(1.0, baud=2_000_000, ids=range(1, 19)) as bus:
        plan = plan_setup(robot, bus.path, 1.0)
        assert plan.missing == ["neck_yaw", "neck_pitch"]
        apply_setup(robot, plan)


def test_home_dry_run_moves_nothing_then_homes_and_torques_off(robot: RobotSpec) -> None:
    with polaris_bus(1.0) as bus:
        for s in bus.servos:
            s.set("return_delay_time", 0)
        doc = _cli("home", "--port", bus.path, "--dry-run")
        assert all(abs(r["present_deg"]) < 0.1 for r in doc["joints"])
        assert sum(s.goal_writes for s in bus.servos) == 0
        doc = _cli("home", "--port", bus.path, "--speed", "4")
        knee = next(r for r in doc["joints"] if r["joint"] == "l_knee")
        assert abs(knee["reached_deg"] - knee["home_deg"]) < 0.2
        assert not any(s.torque_on for s in bus.servos) and doc["torque"] == "off"
        cap = _cli("home", "--port", bus.path, "--capture")
        assert all(abs(v) < 0.2 for v in cap["offsets_deg"].values())


def test_home_that_is_not_reached_fails_with_the_joints_named(robot: RobotSpec) -> None:
    # servos that answer and take goals but never move (no motor power, a jammed gear):
    # the home pose is not reached, and `servo home` says so with exit 2
    with polaris_bus(1.0) as bus:
        for s in bus.servos:
            s.set("return_delay_time", 0)
            s.jammed = s.id in (4, 10)  # the knees
        r = _polaris("servo", "home", "--port", bus.path, "--speed", "4")
    assert r.returncode == 2, r.stderr
    msg = r.stderr.strip().splitlines()[-1]  # after the table of present / home / reached
    assert msg.startswith("polaris: error: home pose not reached: l_knee 0.0 deg of 71.3")
    assert "knee" in msg and "tolerance 2 deg" in msg


def test_user_errors_are_one_line_exit_2() -> None:
    r = _polaris("servo", "scan", "--port", "/dev/does-not-exist*")
    assert r.returncode == 2 and r.stderr.count("\n") == 1
    assert "no serial port matches /dev/does-not-exist*" in r.stderr
    r = _polaris("servo", "scan", "--port", "/dev/null", "--protocol", "3")
    assert r.returncode == 2 and "choose one of 1, 2, auto" in r.stderr
    r = _polaris("servo", "imu", "--imu", "mpu6050", "--imu-port", "/dev/nope0")
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "--imu-port" in r.stderr


def test_phidget_without_its_library_is_one_line_exit_2() -> None:
    """Without Phidget22 (or its native library) only asking for it fails, in one line."""
    code = textwrap.dedent("""
        import sys
        sys.modules["Phidget22"] = None  # as if not installed, whatever this venv has
        import polaris_cli.cli as cli
        from polaris_cli.commands import servo
        servo.register(cli.app)
        sys.argv = ["polaris", "servo", "imu", "--imu", "phidget"]
        cli.main()
    """)
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and r.stderr.count("\n") == 1
    assert "pip install 'polaris-cli[phidget]'" in r.stderr
    # and every other servo command still works without it
    code2 = code.replace('"imu", "--imu", "phidget"', '"scan", "--help"')
    r = subprocess.run([sys.executable, "-c", code2], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and "--port" in r.stdout
