"""``polaris robot show|reach``: what the toolchain knows about a robot, and what its
legs deliver (measured in simulation, written as robot.toml ``[reach]``)."""

from __future__ import annotations

import typer
from rich.table import Table

from polaris_cli import __version__
from polaris_cli.errors import ParameterError
from polaris_cli.kinematics import Kinematics
from polaris_cli.output import console, print_json, write_atomic
from polaris_cli.reach import measure, reach_toml, replace_reach
from polaris_cli.robot import load_robot

ROBOT_HELP = "Robot name (a plugin registered it) or path to a folder with robot.toml."


def register(app: typer.Typer) -> None:
    robot_app = typer.Typer(help="Inspect robot models.", no_args_is_help=True)
    app.add_typer(robot_app, name="robot")

    @robot_app.command("show")
    def show(
        robot: str = typer.Option("polaris", "--robot", help=ROBOT_HELP),
        json_out: bool = typer.Option(False, "--json", help="Print one JSON document."),
    ) -> None:
        """Mass, height, centre of mass, joints with limits and servos, parameter ranges."""

        spec = load_robot(robot)
        kin = Kinematics(spec)
        info = spec.summary()
        info.update(kin.summary())
        if json_out:
            print_json(info)
            return
        console.print(f"[bold]{spec.name}[/bold]: {spec.description}")
        console.print(f"mass {info['mass_kg']:.3f} kg, standing height "
                      f"{info['standing_height_m']:.3f} m, CoM at home "
                      f"{[round(c, 4) for c in info['com_home_m']]} m (torso frame)")
        t = Table(title="joints")
        for c in ("#", "name", "role", "servo id", "servo", "axis", "lower°", "upper°", "N·m",
                  "rad/s", "P/D gain"):
            t.add_column(c)
        for i, j in enumerate(info["joints"]):
            t.add_row(str(i), j["name"], j["role"], str(j["servo_id"]), j["servo"],
                      "-" if j["axis_sign"] < 0 else "+",
                      f"{j['lower_deg']:.1f}", f"{j['upper_deg']:.1f}", f"{j['effort_nm']:.1f}",
                      f"{j['velocity_rad_s']:.2f}", f"{j['p_gain']:g}/{j['d_gain']:g}")
        console.print(t)
        r = Table(title="single-step parameter ranges (Table 3.4)")
        for c in ("parameter", "min", "max"):
            r.add_column(c)
        for k, (lo, hi) in info["ranges"].items():
            r.add_row(k, f"{lo:.4g}", f"{hi:.4g}")
        console.print(r)

    @robot_app.command("reach")
    def reach(
        robot: str = typer.Option("polaris", "--robot", help=ROBOT_HELP),
        surface: str = typer.Option("concrete", "--surface", help="Surface to step on."),
        lengths: str | None = typer.Option(None, "--lengths",
                                           help="Step lengths to try, cm, comma list "
                                                "(default 5 to 30 by 2.5)."),
        paces: str | None = typer.Option(None, "--paces",
                                         help="Step times to try for the shortest one, ms "
                                              "(default 500 to 125)."),
        phases: int = typer.Option(4, "--phases", min=1,
                                   help="Gait phases each step is commanded at (all must "
                                        "land)."),
        tol: float = typer.Option(2.0, "--tol", help="Landing error that still lands, cm."),
        workers: int = typer.Option(1, "--workers", min=1, help="Worker processes."),
        write: bool = typer.Option(False, "--write",
                                   help="Replace the [reach] table of the robot's robot.toml "
                                        "(atomically; the old file kept as robot.toml.bak)."),
        json_out: bool = typer.Option(False, "--json", help="Print one JSON document."),
    ) -> None:
        """Measure the longest step per direction and the shortest step time (pybullet).

        Each step is commanded from walking in place at several gait phases; it lands when
        the sole touches down within --tol of where it was told and the robot stands.
        """
        import math
        import shlex
        import sys


        def floats(text: str | None, flag: str, scale: float) -> list[float] | None:
            if text is None:
                return None
            try:
                vals = [float(v) * scale for v in text.split(",") if v.strip()]
            except ValueError:
                raise ParameterError(f"{flag} '{text}': give a comma list of numbers") from None
            if not vals or any(not math.isfinite(v) for v in vals):
                raise ParameterError(f"{flag} '{text}': give a comma list of numbers")
            return vals

        if not (math.isfinite(tol) and tol > 0):
            raise ParameterError(f"--tol {tol}: must be > 0 cm")
        spec = load_robot(robot)
        kw = {k: v for k, v in (("lengths", floats(lengths, "--lengths", 0.01)),
                                ("paces", floats(paces, "--paces", 0.001))) if v is not None}
        res = measure(str(spec.root), surface, phases=[i / phases for i in range(phases)],
                      tol=tol / 100.0, workers=workers, **kw)
        cmd = "polaris " + " ".join(shlex.quote(a) for a in sys.argv[1:])
        block = reach_toml(res["reach"], f"{cmd} (polaris {__version__}, {surface})")
        res["toml"] = block
        if write:
            path = spec.root / "robot.toml"
            text = path.read_text()
            write_atomic(path.with_name("robot.toml.bak"), text)
            write_atomic(path, replace_reach(text, block))
            load_robot(str(spec.root))  # what was written must load back
            res["written"] = str(path)
        if json_out:
            print_json(res)
            return
        t = Table(title=f"reach of {res['robot']} on {surface}: {res['n_steps']} steps, "
                        f"each at {phases} phase(s), landed within {tol:g} cm")
        for c in ("direction", "longest step that lands"):
            t.add_column(c)
        for d, x in res["longest_m"].items():
            t.add_row(d, f"{100 * x:.1f} cm" if x else "none")
        console.print(t)
        sp = res["shortest_pace_s"]
        console.print(f"shortest step time for a {100 * res['ref_length_m']:.0f} cm step "
                      f"forward: {'none landed' if sp is None else f'{1000 * sp:.0f} ms'}")
        console.print(block.rstrip())
        if write:
            console.print(f"written to {res['written']} (the old one: robot.toml.bak)")
