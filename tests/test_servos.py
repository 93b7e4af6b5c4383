"""Servo models are data: each model's TOML file holds its datasheet and control tables,
names resolve through the plugin registry, and the MX figures stay what they were."""

from __future__ import annotations

import math
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from polaris_cli import plugins
from polaris_cli.backends.serial.backend import STATUS_REGS
from polaris_cli.backends.serial.control_table import load_table, models, table_for_number
from polaris_cli.errors import ConfigError, ParameterError, RobotSpecError, UnknownNameError
from polaris_cli.robot import load_robot_folder
from polaris_cli.servos import (
    ARMATURE,
    DATA,
    P_GAIN_DEFAULT,
    PWM_MAX,
    RPM,
    TICKS_PER_RAD,
    ServoBank,
    armature_estimate,
    datasheet,
    servo_gains,
    servo_model,
    servo_names,
)

#: the figures servos.py held in code before they moved to the files (Robotis e-manual):
#: (stall N·m, no-load rpm) by voltage, mass kg, gear ratio
MX = {
    "MX-106": ({12.0: (8.4, 45.0), 14.8: (10.0, 55.0)}, 0.153, 225),
    "MX-64": ({12.0: (6.0, 63.0), 14.8: (7.3, 78.0)}, 0.126, 200),
    "MX-28": ({12.0: (2.5, 55.0), 14.8: (3.1, 67.0)}, 0.072, 193),
}
X = {  # name: (model number, {V: (stall, rpm)}, mass, gear, factory P gain)
    "XM430-W350": (1020, {11.1: (3.8, 43.0), 12.0: (4.1, 46.0), 14.8: (4.8, 57.0)},
                   0.082, 353.5, 800),
    "XM540-W270": (1120, {11.1: (10.0, 28.0), 12.0: (10.6, 30.0), 14.8: (12.9, 37.0)},
                   0.165, 272.5, 800),
    "XL430-W250": (1060, {12.0: (1.5, 57.0)}, 0.0572, 258.5, 640),
}
#: the registers the serial backend, servo setup and the emulator read or write by name
NEEDED = {*STATUS_REGS, "model_number", "firmware_version", "id", "baud_rate",
          "return_delay_time", "min_position_limit", "max_position_limit", "homing_offset",
          "torque_enable", "goal_position", "hardware_error_status", "status_return_level",
          "shutdown", "moving", "goal_pwm"}


@pytest.mark.parametrize("name", sorted(MX))
def test_mx_figures_are_bit_identical(name: str) -> None:
    by_voltage, mass, gear = MX[name]
    for volts, (stall, rpm) in by_voltage.items():
        m = servo_model(name, volts)
        assert (m.name, m.stall_torque, m.no_load_speed, m.mass, m.voltage) == (
            name, stall, rpm * RPM, mass, volts)
        assert m.backlash == math.radians(0.33)
        assert m.resolution == 2.0 * math.pi / 4096
    assert servo_model(name).voltage == 14.8  # the default, and the nearest rule
    assert servo_model(name, 13.0).voltage == 12.0 and servo_model(name, 24).voltage == 14.8
    assert ARMATURE[name] == 0.045 * (gear / 353) ** 2  # exactly today's value
    assert servo_model(name).armature == ARMATURE[name]


def test_module_constants_and_gains_unchanged() -> None:
    assert 4096.0 / (2.0 * math.pi) == TICKS_PER_RAD
    assert PWM_MAX == 885.0 and P_GAIN_DEFAULT == 850.0
    kp, kd = servo_gains(10.0, 850.0, 16.0)
    assert kp == 10.0 * (850.0 / 128.0) * (4096.0 / (2.0 * math.pi)) / 885.0
    assert kd == 10.0 * (16.0 / 16.0) * (4096.0 / (2.0 * math.pi)) / 885.0 * 1e-3


def test_servo_bank_of_polaris_is_unchanged(polaris_spec) -> None:
    bank = ServoBank(polaris_spec, P_GAIN_DEFAULT)
    stall = np.array([MX[j.servo_model][0][14.8][0] for j in polaris_spec.joints])
    np.testing.assert_array_equal(bank.stall, stall)
    np.testing.assert_array_equal(bank.kp, [servo_gains(s, 850.0)[0] for s in stall])


@pytest.mark.parametrize("name", sorted(X))
def test_x_series_loads(name: str) -> None:
    number, by_voltage, mass, gear, p_gain = X[name]
    for volts, (stall, rpm) in by_voltage.items():
        m = servo_model(name, volts)
        assert (m.stall_torque, m.no_load_speed, m.mass, m.voltage) == (
            stall, rpm * RPM, mass, volts)
        assert m.gear_ratio == gear and m.p_gain_default == p_gain
        assert m.pwm_max == 885.0 and m.ticks_per_rev == 4096
    table = load_table(name, 2)
    assert table.model_number == number and table_for_number(number, 2.0) is table
    assert table.ticks_per_rev == 4096 and table.centre_tick == 2048
    assert set(table.registers) >= NEEDED, NEEDED - set(table.registers)
    mx = load_table("MX-106", 2)  # the X table is the MX(2.0) layout where both have a name
    for reg in table.registers.values():
        if mx.has(reg.name):
            assert (reg.addr, reg.size) == (mx.reg(reg.name).addr, mx.reg(reg.name).size), reg
    assert table.reg("goal_position").addr == 116 and table.reg("present_position").addr == 132
    assert table.reg("present_speed").addr == 128 and table.reg("present_load").addr == 126
    assert table.reg("position_p_gain").default == p_gain
    regs = sorted((table.reg(n) for n in STATUS_REGS), key=lambda r: r.addr)
    assert regs[-1].addr + regs[-1].size - regs[0].addr <= 21  # one block read
    assert name in models(2.0) and name not in models(1.0)
    assert datasheet(name).protocols == (2.0,)


@pytest.mark.parametrize("name", sorted(X))
def test_protocol_1_for_an_x_servo_is_a_user_error(name: str) -> None:
    with pytest.raises(ParameterError, match=r"protocol 2\.0 only.*--protocol 2"):
        load_table(name, 1)


def test_every_shipped_file_follows_the_rules() -> None:
    names = servo_names()
    assert {*MX, *X} <= set(names)
    for name in names:
        ds = datasheet(name)
        assert ARMATURE[name] == ds.armature == armature_estimate(ds.gear_ratio)
        assert ds.armature == 0.045 * (ds.gear_ratio / 353) ** 2
        for proto in ds.protocols:
            t = load_table(name, proto)
            assert t.ticks_per_rev == ds.ticks_per_rev
            if t.has("position_p_gain"):
                assert t.reg("position_p_gain").default == ds.p_gain_default
            if t.has("pwm_limit"):
                assert t.reg("pwm_limit").default == ds.pwm_max
    assert set(ARMATURE) == set(names) and len(ARMATURE) == len(names)
    assert ARMATURE.get("AX-12", 0.0) == 0.0  # how the backends read it


def test_unknown_servo_lists_the_valid_names() -> None:
    with pytest.raises(UnknownNameError, match=r"unknown servo model 'AX-12'.*MX-106.*XM430"):
        servo_model("AX-12")


# --------------------------------------------------------------------- plugin servos

TEAM = "TEAM-X1"


def _team_file(folder: Path, model: str = TEAM, armature: bool = True) -> Path:
    """A servo file of the team's own: the XM430's tables, other figures."""
    text = (DATA / "xm430_w350.toml").read_text()
    text = text.replace('model = "XM430-W350"', f'model = "{model}"')
    text = text.replace("gear_ratio = 353.5", "gear_ratio = 300.0")
    text = text.replace("{ voltage_v = 12.0, stall_torque_nm = 4.1,",
                        "{ voltage_v = 12.0, stall_torque_nm = 5.5,")
    if not armature:
        lines = [ln for ln in text.splitlines() if not ln.startswith("armature_kg_m2")]
        text = "\n".join(lines) + "\n"
    path = folder / "team_x1.toml"
    path.write_text(text)
    return path


@pytest.fixture
def team_servo(tmp_path: Path) -> Iterator[Path]:
    path = _team_file(tmp_path, armature=False)

    class TeamPlugin:
        @plugins.hookimpl
        def polaris_register(self, registry: plugins.Registry) -> None:
            registry.add_servo(TEAM, path, "our own servo")

    plugins.register_plugin(TeamPlugin(), "team_servo")
    yield path
    plugins.unregister_plugin("team_servo")


def test_plugin_servo_is_usable_by_name(team_servo: Path, robot_copy: Path) -> None:
    reg = plugins.get_registry()
    assert reg.entries["servo"][TEAM].plugin == "team_servo"
    assert "servo:" + TEAM in reg.plugins["team_servo"].registers
    assert TEAM in servo_names()
    m = servo_model(TEAM, 12.0)
    assert m.stall_torque == 5.5 and m.gear_ratio == 300.0
    assert ARMATURE[TEAM] == armature_estimate(300.0)  # no armature in the file: the rule
    assert load_table(TEAM, 2).model_number == 1020
    toml = robot_copy / "robot.toml"
    toml.write_text(toml.read_text().replace('servo = "MX-28"', f'servo = "{TEAM}"', 1))
    spec = load_robot_folder(robot_copy)
    assert spec.servo_models[TEAM] == servo_model(TEAM, 14.8)  # robot.toml's 14.8 V
    plugins.unregister_plugin("team_servo")
    with pytest.raises(UnknownNameError):
        servo_model(TEAM)


def test_plugin_servo_must_be_named_as_its_file_says(tmp_path: Path) -> None:
    path = _team_file(tmp_path, model="SOMETHING-ELSE")

    class Misnamed:
        @plugins.hookimpl
        def polaris_register(self, registry: plugins.Registry) -> None:
            registry.add_servo(TEAM, path)

    plugins.register_plugin(Misnamed(), "misnamed_servo")
    try:
        with pytest.raises(ConfigError, match="names itself 'SOMETHING-ELSE'"):
            servo_model(TEAM)
    finally:
        plugins.unregister_plugin("misnamed_servo")


def test_plugin_servo_cannot_replace_a_shipped_one(tmp_path: Path) -> None:
    path = _team_file(tmp_path, model="MX-106")

    class Twin:
        @plugins.hookimpl
        def polaris_register(self, registry: plugins.Registry) -> None:
            registry.add_servo("MX-106", path)

    plugins.register_plugin(Twin(), "twin_servo")
    try:
        with pytest.raises(plugins.PluginError, match="registered by both plugin"):
            plugins.get_registry()
    finally:
        plugins.unregister_plugin("twin_servo")


def test_bad_servo_file_names_file_and_key(tmp_path: Path) -> None:
    path = _team_file(tmp_path)
    path.write_text(path.read_text().replace("mass_kg = 0.082", "mass_kg = -1"))

    class Bad:
        @plugins.hookimpl
        def polaris_register(self, registry: plugins.Registry) -> None:
            registry.add_servo(TEAM, path)

    plugins.register_plugin(Bad(), "bad_servo")
    try:
        with pytest.raises(ConfigError, match=r"team_x1.toml \[datasheet.mass_kg\]"):
            servo_model(TEAM)
    finally:
        plugins.unregister_plugin("bad_servo")


# ------------------------------------------------------------------------- robot.toml


def _without_robot_gains(toml: Path) -> str:
    """Polaris's robot.toml without its [servo_gains] (every joint at its factory gain)."""
    return toml.read_text().replace("[servo_gains]\np = 850\nd = 0\n", "")


def test_robot_with_x_servos_loads(robot_copy: Path) -> None:
    toml = robot_copy / "robot.toml"
    toml.write_text(_without_robot_gains(toml).replace('servo = "MX-28"', 'servo = "XM430-W350"'))
    spec = load_robot_folder(robot_copy)
    assert "XM430-W350" in spec.servo_models and "MX-28" not in spec.servo_models
    assert spec.servo_models["XM430-W350"].voltage == 14.8  # Polaris's 4-cell battery
    bank = ServoBank(spec, P_GAIN_DEFAULT)
    i = next(i for i, j in enumerate(spec.joints) if j.servo_model == "XM430-W350")
    assert bank.stall[i] == 4.8
    # without an override each joint runs at its own servo's factory gain (XM430: 800)
    own = ServoBank(spec)
    assert own.p_gains[i] == 800 and own.kp[i] == servo_gains(4.8, 800.0)[0]
    assert own.p_gains[0] == 850  # an MX-106 joint


def test_an_xl430_joint_gets_its_factory_d_gain(robot_copy: Path) -> None:
    toml = robot_copy / "robot.toml"
    toml.write_text(_without_robot_gains(toml).replace('servo = "MX-28"', 'servo = "XL430-W250"'))
    spec = load_robot_folder(robot_copy)
    bank = ServoBank(spec)
    i = next(i for i, j in enumerate(spec.joints) if j.servo_model == "XL430-W250")
    assert (bank.p_gains[i], bank.d_gains[i]) == (640, 4000)
    assert bank.kd[i] == servo_gains(bank.stall[i], 640.0, 4000.0)[1] > 0 and bank.has_kd


def test_robot_with_unknown_servo_lists_the_registry_names(robot_copy: Path) -> None:
    toml = robot_copy / "robot.toml"
    toml.write_text(toml.read_text().replace('servo = "MX-28"', 'servo = "AX-12"', 1))
    with pytest.raises(RobotSpecError, match=r"unknown servo model 'AX-12'.*XL430-W250") as e:
        load_robot_folder(robot_copy)
    assert str(e.value.key).endswith(".servo")


@pytest.mark.parametrize("name", sorted(X))
def test_emulated_bus_drives_an_x_servo(name: str) -> None:
    """The emulator pokes and reads registers by name: the X tables have all it needs."""
    from polaris_cli.emulated.dynamixel import EmulatedServo

    servo = EmulatedServo(3, name, 2.0, baud=1_000_000)
    assert servo.get("model_number") == X[name][0] and servo.baud == 1_000_000
    servo.set("torque_enable", 1)
    servo.set("goal_position", 2100)
    servo.update(now=servo._last + 0.5)  # half a second at the no-load speed: arrived
    assert servo.get("present_position") == 2100
    with pytest.raises(ParameterError, match="protocol 2.0 only"):
        EmulatedServo(3, name, 1.0)
