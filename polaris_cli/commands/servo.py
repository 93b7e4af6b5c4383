"""``polaris servo scan|setup|home``: the real robot's servos (thesis §3.2.2).

``scan`` finds servos and their models; ``setup`` assigns IDs, raises the baud rate
(factory 57,600 -> 2,000,000) and writes robot.toml's angle limits, EEPROM only with
torque off and only where a value differs; ``home`` moves the robot to robot.toml's
home pose, or (``--capture``) measures the offsets that make the pose you hold it in
read as home.  ``--dry-run`` shows what would change and writes nothing.
"""

from __future__ import annotations

import math
import time

import typer
from rich.table import Table

from polaris_cli.backends.serial.bus import (
    ftdi_latency_ms,
    latency_warning,
    resolve_port,
    scan_bauds,
)
from polaris_cli.backends.serial.imu import make_imu
from polaris_cli.backends.serial.setup import apply_setup, capture_offsets, plan_setup, read_present
from polaris_cli.errors import DeviceError, ParameterError
from polaris_cli.output import console, print_json, write_atomic
from polaris_cli.robot import load_robot

PORT_HELP = (
    "Serial port of the U2D2 / USB2Dynamixel: a path or a glob such as '/dev/ttyUSB*' "
    "(found again after an unplug)."
)
ROBOT_HELP = "Robot name or folder with robot.toml."


def parse_ids(text: str) -> list[int]:
    """'1-20,25' -> [1..20, 25]."""
    out: list[int] = []
    try:
        for part in text.split(","):
            part = part.strip()
            if not part:
                continue
            if "-" in part:
                a, b = (int(x) for x in part.split("-", 1))
                out.extend(range(a, b + 1))
            else:
                out.append(int(part))
    except ValueError:
        raise ParameterError(f"--ids '{text}': use numbers and ranges, e.g. 1-20,25") from None
    bad = [i for i in out if not 0 <= i <= 252]
    if bad:
        raise ParameterError(f"--ids: {bad[0]} is not a servo id (0-252)")
    return sorted(set(out))


def parse_bauds(text: str) -> list[int]:
    try:
        bauds = [int(float(b)) for b in text.replace("_", "").split(",") if b.strip()]
    except ValueError:
        raise ParameterError(f"--baud '{text}': give bit/s, e.g. 57600,2000000") from None
    if not bauds:
        raise ParameterError("--baud: give at least one rate")
    return bauds


def parse_protocols(text: str, allow_auto: bool) -> list[float]:
    t = text.strip().lower()
    if allow_auto and t == "auto":
        return [1.0, 2.0]
    if t in ("1", "1.0"):
        return [1.0]
    if t in ("2", "2.0"):
        return [2.0]
    choices = "1, 2" + (", auto" if allow_auto else "")
    raise ParameterError(f"--protocol '{text}': choose one of {choices}")


def _one_port(port: str) -> str:

    paths = resolve_port(port)
    if not paths:
        raise DeviceError(f"no serial port matches {port}; plug the U2D2 in or pass --port")
    warning = latency_warning(paths[0], ftdi_latency_ms(paths[0]))
    if warning:
        console.print(f"[yellow]warning:[/yellow] {warning}")
    return paths[0]


def register(app: typer.Typer) -> None:
    servo_app = typer.Typer(
        help="Find, set up and home the robot's Dynamixel servos.", no_args_is_help=True
    )
    app.add_typer(servo_app, name="servo")
    _register_imu(servo_app)

    @servo_app.command("scan")
    def scan(
        port: str = typer.Option("/dev/ttyUSB*", "--port", help=PORT_HELP),
        baud: str = typer.Option(
            "2000000,57600,1000000", "--baud", help="Rates to try, comma-separated (bit/s)."
        ),
        protocol: str = typer.Option("auto", "--protocol", help="1, 2 or auto (both)."),
        ids: str = typer.Option("0-252", "--ids", help="Ids to ping, e.g. 1-20."),
        dry_run: bool = typer.Option(
            False, "--dry-run", help="Scan only ever reads; accepted for symmetry."
        ),
        json_out: bool = typer.Option(False, "--json", help="Print one JSON document."),
        robot: str = typer.Option(
            "polaris",
            "--robot",
            help=ROBOT_HELP + " Its servo ids are pinged until they answer, and a missing one "
            "is an error (exit 2); 'none' checks nothing.",
        ),
    ) -> None:
        """Ping every id at every rate and protocol; list servos and their models."""

        spec = None
        if robot != "none":
            from polaris_cli.robot import load_robot

            spec = load_robot(robot)
        path = _one_port(port)
        t0 = time.monotonic()
        wanted = parse_ids(ids)
        expect = [j.servo_id for j in spec.joints] if spec is not None else []
        found = scan_bauds(
            path, parse_bauds(baud), parse_protocols(protocol, True), wanted, expect=expect
        )
        got = {f.id for f in found}
        missing = [j for j in (spec.joints if spec else []) if j.servo_id not in got]
        doc = {
            "port": path,
            "count": len(found),
            "seconds": round(time.monotonic() - t0, 3),
            "servos": [
                {
                    "id": f.id,
                    "model": f.model,
                    "model_number": f.model_number,
                    "protocol": f.protocol,
                    "baud": f.baud,
                }
                for f in found
            ],
        }
        if spec is not None:
            doc["robot"] = spec.name
            doc["missing"] = [{"id": j.servo_id, "joint": j.name} for j in missing]
        if json_out:
            print_json(doc)
            _scan_verdict(doc, spec, wanted)
            return
        t = Table(title=f"{len(found)} servos on {path}")
        for c in ("id", "model", "model number", "protocol", "baud"):
            t.add_column(c)
        for s in doc["servos"]:
            t.add_row(
                str(s["id"]),
                s["model"] or "unknown",
                str(s["model_number"]),
                f"{s['protocol']:g}",
                str(s["baud"]),
            )
        console.print(t)
        _scan_verdict(doc, spec, wanted)

    @servo_app.command("setup")
    def setup(
        robot: str = typer.Option("polaris", "--robot", help=ROBOT_HELP),
        port: str = typer.Option("/dev/ttyUSB*", "--port", help=PORT_HELP),
        baud: int = typer.Option(
            2_000_000, "--baud", help="Target rate, bit/s (thesis: 2,000,000)."
        ),
        from_baud: str = typer.Option(
            "57600,1000000", "--from-baud", help="Rates to look for servos at besides --baud."
        ),
        protocol: str = typer.Option("1", "--protocol", help="Servo firmware protocol: 1 or 2."),
        joint: str | None = typer.Option(
            None,
            "--joint",
            help="Give this joint's id to the one servo connected (factory servos all have id 1).",
        ),
        ids: str | None = typer.Option(
            None, "--ids", help="With --joint: ids to look at (default 0-252)."
        ),
        dry_run: bool = typer.Option(
            False, "--dry-run", help="Show what would change; write nothing."
        ),
        json_out: bool = typer.Option(False, "--json", help="Print one JSON document."),
    ) -> None:
        """IDs, baud rate, angle limits, return delay: EEPROM with torque off, only if different."""

        spec = load_robot(robot)
        proto = parse_protocols(protocol, False)[0]
        path = _one_port(port)
        plan = plan_setup(
            spec,
            path,
            proto,
            baud,
            search_bauds=[baud, *parse_bauds(from_baud)],
            joint=joint,
            scan_ids=parse_ids(ids) if ids else None,
        )
        done = [] if dry_run else apply_setup(spec, plan)
        doc = {
            "port": path,
            "protocol": proto,
            "baud": baud,
            "dry_run": dry_run,
            "found": len(plan.found),
            "missing": plan.missing,
            "changes": [c.__dict__ for c in plan.changes],
            "written": len(done),
        }
        if json_out:
            print_json(doc)
        else:
            if not plan.changes:
                console.print(f"{len(plan.found)} servos found; nothing to change")
            else:
                t = Table(title=("would change" if dry_run else "changed"))
                for c in ("servo", "joint", "register", "old", "new", "eeprom"):
                    t.add_column(c)
                for c in plan.changes:
                    t.add_row(
                        str(c.servo_id),
                        c.joint,
                        c.register,
                        str(c.old),
                        str(c.new),
                        "yes" if c.eeprom else "",
                    )
                console.print(t)
        if plan.missing:
            raise DeviceError(
                f"no servo answered for {len(plan.missing)} joint(s) ({', '.join(plan.missing)}); "
                "connect them, or set each up alone with --joint NAME"
            )

    @servo_app.command("home")
    def home(
        robot: str = typer.Option("polaris", "--robot", help=ROBOT_HELP),
        port: str = typer.Option("/dev/ttyUSB*", "--port", help=PORT_HELP),
        baud: int = typer.Option(2_000_000, "--baud", help="Bus rate, bit/s."),
        protocol: str = typer.Option("1", "--protocol", help="Servo firmware protocol: 1 or 2."),
        speed: float = typer.Option(0.5, "--speed", help="Homing speed, rad/s."),
        hold: float = typer.Option(
            0.0, "--hold", help="Seconds to hold the pose before torque off."
        ),
        capture: bool = typer.Option(
            False,
            "--capture",
            help="Torque off; hold the robot in its home pose; print the offsets that make it "
            "read home.",
        ),
        out: str | None = typer.Option(
            None, "--out", help="With --capture: write the offsets (TOML) here."
        ),
        dry_run: bool = typer.Option(
            False, "--dry-run", help="Show present vs home; move nothing."
        ),
        json_out: bool = typer.Option(False, "--json", help="Print one JSON document."),
    ) -> None:
        """Move to robot.toml's home pose (torque off at the end), or capture offsets."""

        if speed <= 0:
            raise ParameterError(f"--speed {speed}: give a positive rad/s, e.g. 0.5")
        spec = load_robot(robot)
        proto = parse_protocols(protocol, False)[0]
        path = _one_port(port)
        present = read_present(spec, path, baud, proto, torque_off=capture and not dry_run)
        rows = []
        for i, j in enumerate(spec.joints):
            p = present[j.name]
            rows.append(
                {
                    "joint": j.name,
                    "servo_id": j.servo_id,
                    "present_deg": math.degrees(p["q"]),
                    "home_deg": math.degrees(float(spec.home_q[i])),
                    "servo_deg": math.degrees(p["servo"]),
                }
            )
        doc: dict = {"port": path, "dry_run": dry_run, "joints": rows}
        off: list[dict] = []  # joints that ended too far from home
        if capture:
            offsets = capture_offsets(spec, {j.name: present[j.name]["servo"] for j in spec.joints})
            doc["offsets_deg"] = {k: round(math.degrees(v), 3) for k, v in offsets.items()}
            snippet = "".join(
                f'# [[joints]] name = "{k}"\noffset_deg = {v}\n'
                for k, v in doc["offsets_deg"].items()
            )
            if out and not dry_run:
                write_atomic(
                    out, "# offsets measured by `polaris servo home --capture`\n" + snippet
                )
                doc["written"] = out
        elif not dry_run:
            from polaris_cli.backends.serial.backend import SerialBackend

            with SerialBackend(path, baud, proto, imu=None, home_speed=speed) as be:
                obs = be.reset(spec)
                t_end = time.monotonic() + hold
                while time.monotonic() < t_end:
                    obs = be.read()
                    be.step()
                for r, q in zip(rows, obs.q, strict=True):
                    r["reached_deg"] = math.degrees(float(q))
            doc["torque"] = "off"
            off = [r for r in rows if abs(r["reached_deg"] - r["home_deg"]) > HOME_TOL_DEG]
            doc["reached"] = not off
        if json_out:
            print_json(doc)
            _home_verdict(off)
            return
        t = Table(title="home" + (" (dry run)" if dry_run else ""))
        cols = (
            ["joint", "id", "present°", "home°"]
            + (["offset°"] if capture else [])
            + (["reached°"] if "reached_deg" in rows[0] else [])
        )
        for c in cols:
            t.add_column(c)
        for r in rows:
            cells = [
                r["joint"],
                str(r["servo_id"]),
                f"{r['present_deg']:.1f}",
                f"{r['home_deg']:.1f}",
            ]
            if capture:
                cells.append(f"{doc['offsets_deg'][r['joint']]:.2f}")
            if "reached_deg" in r:
                cells.append(f"{r['reached_deg']:.1f}")
            t.add_row(*cells)
        console.print(t)
        if capture and not out:
            console.print("paste into robot.toml (per joint):\n" + snippet)
        _home_verdict(off)


def _scan_verdict(doc: dict, spec: object, wanted: list[int]) -> None:
    """Fewer servos than the robot has is a failure (exit 2), named, after the table."""
    missing = doc.get("missing") or []
    if not missing:
        return
    names = ", ".join(f"{m['id']} ({m['joint']})" for m in missing[:6])
    more = f" and {len(missing) - 6} more" if len(missing) > 6 else ""
    outside = [m["id"] for m in missing if m["id"] not in set(wanted)]
    hint = (
        f"--ids leaves out {', '.join(map(str, outside))}"
        if outside
        else "check their cables and power, or try other --baud / --protocol"
    )
    raise DeviceError(
        f"{doc['count']} servo(s) answered but robot '{doc['robot']}' has "
        f"{len(spec.joints)}: missing {names}{more}; {hint} (--robot none skips this check)"
    )


#: degrees: a joint further than this from home after ``servo home`` did not get there
HOME_TOL_DEG = 2.0


def _home_verdict(off: list[dict]) -> None:
    """A home that was not reached (``off``: those joints' rows) is a failure (exit 2),
    not a table to read closely."""
    if not off:
        return
    worst = ", ".join(
        f"{r['joint']} {r['reached_deg']:.1f} deg of {r['home_deg']:.1f}" for r in off[:4]
    )
    more = f" and {len(off) - 4} more" if len(off) > 4 else ""
    raise DeviceError(
        f"home pose not reached: {worst}{more} (tolerance {HOME_TOL_DEG:g} deg); check the "
        "servos' power and that nothing blocks those joints, then run `polaris servo home` again"
    )


def _register_imu(servo_app: typer.Typer) -> None:
    @servo_app.command("imu")
    def imu(
        kind: str = typer.Option("phidget", "--imu", help="phidget (PhidgetSpatial) or mpu6050."),
        imu_port: str | None = typer.Option(
            None, "--imu-port", help="The Arduino's port (mpu6050)."
        ),
        seconds: float = typer.Option(1.0, "--seconds", help="How long to listen."),
        json_out: bool = typer.Option(False, "--json", help="Print one JSON document."),
    ) -> None:
        """Listen to the IMU: sample rate, longest silence, gravity magnitude (should be 9.8)."""
        import numpy as np


        if seconds <= 0:
            raise ParameterError(f"--seconds {seconds}: give a positive duration")
        reader = make_imu(kind, imu_port)
        if reader is None:
            raise ParameterError("--imu none: nothing to listen to; choose phidget or mpu6050")
        accs, gaps = [], []
        with reader:
            reader.wait_first()
            n0 = reader.samples
            last = reader.latest()[1]  # type: ignore[index]
            t_end = time.monotonic() + seconds
            while time.monotonic() < t_end:
                got = reader.latest()
                if got is not None and got[1] != last:
                    gaps.append(got[1] - last)
                    last = got[1]
                    accs.append(got[0].acc)
                time.sleep(0.0005)
            n = reader.samples - n0
            rejected = reader.rejected
        mean = np.mean(accs, axis=0) if accs else np.full(3, np.nan)
        doc = {
            "imu": reader.name,
            "samples": n,
            "rate_hz": n / seconds,
            "longest_silence_ms": 1e3 * max(gaps, default=float("nan")),
            "rejected_lines": rejected,
            "mean_acc": mean,
            "gravity_m_s2": float(np.linalg.norm(mean)),
        }
        if json_out:
            print_json(doc)
            return
        console.print(
            f"{reader.name}: {n} samples in {seconds:g} s ({doc['rate_hz']:.0f} Hz), longest "
            f"silence {doc['longest_silence_ms']:.1f} ms, {rejected} bad lines, |g| = "
            f"{doc['gravity_m_s2']:.3f} m/s^2"
        )
