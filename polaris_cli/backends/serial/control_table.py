"""Dynamixel control tables, loaded from the servo files (``polaris_cli/data/servos``).

The addresses live in data so that a team with another servo model adds a file, not
code: the same file as the model's ``[datasheet]`` (polaris_cli/servos.py), found by
name through the plugin registry's ``servo`` kind, so a plugin's
``registry.add_servo(name, path)`` gives the serial backend its table too.  One
:class:`ControlTable` is one model under one protocol's firmware (``[protocol1]``,
``[protocol2]``; the X series ships only the latter); the same register *name* means
the same quantity in both protocols, so the backend is written once against names.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path
from typing import Any

from polaris_cli.errors import ConfigError, ParameterError, UnknownNameError
from polaris_cli.servos import file_model_name, read_servo_toml, servo_files

PROTOCOLS = (1.0, 2.0)


@dataclass(frozen=True)
class Register:
    """One control-table entry."""

    name: str
    addr: int
    size: int
    writable: bool
    eeprom: bool
    default: int | None = None


@dataclass(frozen=True)
class ControlTable:
    """A servo model's registers and units under one protocol."""

    model: str
    protocol: float
    model_number: int
    registers: dict[str, Register]
    ticks_per_rev: int
    centre_tick: int
    speed_encoding: str  # "sign_magnitude_1024" | "signed"
    speed_unit_rpm: float
    load_encoding: str
    load_unit: float  # fraction of full torque per unit
    voltage_unit: float
    torque_limit_register: str
    torque_limit_max: int
    eeprom_locked_under_torque: bool
    baud: dict[int, int] = field(default_factory=dict)  # register value -> bit/s

    def reg(self, name: str) -> Register:
        try:
            return self.registers[name]
        except KeyError:
            raise UnknownNameError(
                f"{self.model} protocol {self.protocol:g} register", name, self.registers
            ) from None

    def has(self, name: str) -> bool:
        return name in self.registers

    @property
    def rad_per_tick(self) -> float:
        return 2.0 * math.pi / self.ticks_per_rev

    @property
    def max_tick(self) -> int:
        return self.ticks_per_rev - 1

    def baud_value(self, bps: int) -> int:
        """The register value for ``bps`` (within 3 %, the UART tolerance)."""
        for value, rate in self.baud.items():
            if abs(rate - bps) <= 0.03 * bps:
                return value
        raise ConfigError(
            f"{self.model} protocol {self.protocol:g}",
            "baud",
            f"{bps} bit/s is not a rate this servo supports",
            f"use one of {sorted(set(self.baud.values()))}",
        )

    def baud_rate(self, value: int) -> int | None:
        return self.baud.get(value)

    def decode_speed(self, raw: int) -> float:
        """rad/s from a Present Speed register value."""
        return _decode(raw, self.speed_encoding, 4 if self.protocol == 2.0 else 2) * (
            self.speed_unit_rpm * 2.0 * math.pi / 60.0
        )

    def encode_speed(self, rad_s: float) -> int:
        units = int(round(rad_s / (self.speed_unit_rpm * 2.0 * math.pi / 60.0)))
        return _encode(units, self.speed_encoding, 4 if self.protocol == 2.0 else 2)

    def decode_load(self, raw: int) -> float:
        """Signed fraction of full torque from Present Load / Present Current."""
        return _decode(raw, self.load_encoding, 2) * self.load_unit

    def encode_load(self, fraction: float) -> int:
        return _encode(int(round(fraction / self.load_unit)), self.load_encoding, 2)


def _decode(raw: int, encoding: str, size: int) -> int:
    if encoding == "sign_magnitude_1024":
        return -(raw & 0x3FF) if raw & 0x400 else raw & 0x3FF
    bits = 8 * size
    return raw - (1 << bits) if raw & (1 << (bits - 1)) else raw


def _encode(units: int, encoding: str, size: int) -> int:
    if encoding == "sign_magnitude_1024":
        mag = min(abs(units), 1023)
        return mag | 0x400 if units < 0 else mag
    return units & ((1 << (8 * size)) - 1)


def _section_table(model: str, proto: float, sec: dict[str, Any]) -> ControlTable:
    regs = {
        n: Register(
            n,
            int(r["addr"]),
            int(r["size"]),
            "w" in r["access"],
            r["area"] == "eeprom",
            r.get("default"),
        )
        for n, r in sec["registers"].items()
    }
    return ControlTable(
        model=model,
        protocol=proto,
        model_number=int(sec["model_number"]),
        registers=regs,
        ticks_per_rev=int(sec["ticks_per_rev"]),
        centre_tick=int(sec["centre_tick"]),
        speed_encoding=sec["speed_encoding"],
        speed_unit_rpm=float(sec["speed_unit_rpm"]),
        load_encoding=sec["load_encoding"],
        load_unit=float(sec["load_unit"]),
        voltage_unit=float(sec["voltage_unit"]),
        torque_limit_register=sec.get("torque_limit_register", "torque_limit"),
        torque_limit_max=int(sec["torque_limit_max"]),
        eeprom_locked_under_torque=bool(sec["eeprom_locked_under_torque"]),
        baud={int(k): int(v) for k, v in sec["baud"].items()},
    )


@cache
def _file_tables(model: str, path: str, mtime_ns: int) -> dict[float, ControlTable]:
    """protocol -> table, for one servo file (parsed once per file version)."""
    raw = read_servo_toml(path)
    out: dict[float, ControlTable] = {}
    for proto in PROTOCOLS:
        sec = raw.get(f"protocol{int(proto)}")
        if sec is None:
            continue
        try:
            out[proto] = _section_table(model, proto, sec)
        except (KeyError, TypeError, ValueError) as exc:
            raise ConfigError(path, f"protocol{int(proto)}", f"bad control table ({exc!r})",
                              "give every key polaris_cli/data/servos/mx28.toml has") from None
    return out


def _tables(model: str, path: Path) -> dict[float, ControlTable]:
    file_model_name(path)  # the file names its model (and exists)
    return _file_tables(model, str(path), path.stat().st_mtime_ns)


def _load_all() -> dict[tuple[str, float], ControlTable]:
    """(model, protocol) -> table, for every servo file the registry knows."""
    return {(model, proto): table
            for model, path in servo_files().items()
            for proto, table in _tables(model, path).items()}


def models(protocol: float | None = None) -> list[str]:
    """The servo models that have a control table under ``protocol`` (None: either)."""
    return sorted({m for m, p in _load_all() if protocol is None or p == float(protocol)})


def load_table(model: str, protocol: float) -> ControlTable:
    """The control table of ``model`` (e.g. "MX-106") under ``protocol`` (1.0 or 2.0).

    An unknown model lists the known ones; a model without a table for ``protocol``
    (the X series under 1.0) is a :class:`ParameterError` that says which it speaks."""
    protocol = float(protocol)
    if protocol not in PROTOCOLS:
        raise UnknownNameError("Dynamixel protocol", f"{protocol:g}", ["1", "2"])
    files = servo_files()
    name = model if model in files else next(
        (n for n in files if n.upper() == model.upper()), None)
    if name is None:
        raise UnknownNameError(f"servo model (protocol {protocol:g})", model, models())
    tables = _tables(name, files[name])
    if not tables:
        raise ConfigError(files[name], None, f"servo model {name} has no control table",
                          "add a [protocol2] table (see polaris_cli/data/servos/mx28.toml)")
    if protocol not in tables:
        other = max(tables)
        raise ParameterError(
            f"servo model {name} speaks Dynamixel protocol {other:.1f} only, not "
            f"{protocol:.1f} ({files[name].name} has no [protocol{int(protocol)}] control "
            f"table); set [serial] protocol = {int(other)} in robot.toml or pass "
            f"--protocol {int(other)}"
        )
    return tables[protocol]


def table_for_number(model_number: int, protocol: float) -> ControlTable | None:
    """The table whose Model Number register reads ``model_number``; None if unknown."""
    for (_, proto), table in _load_all().items():
        if proto == float(protocol) and table.model_number == model_number:
            return table
    return None
