"""``polaris robot show``: what the toolchain knows about a robot."""

from __future__ import annotations

import typer
from rich.table import Table

from polaris_cli.output import console, print_json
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
        from polaris_cli.kinematics import Kinematics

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
        for c in ("#", "name", "role", "servo id", "servo", "lower°", "upper°", "N·m", "rad/s"):
            t.add_column(c)
        for i, j in enumerate(info["joints"]):
            t.add_row(str(i), j["name"], j["role"], str(j["servo_id"]), j["servo"],
                      f"{j['lower_deg']:.1f}", f"{j['upper_deg']:.1f}", f"{j['effort_nm']:.1f}",
                      f"{j['velocity_rad_s']:.2f}")
        console.print(t)
        r = Table(title="single-step parameter ranges (Table 3.4)")
        for c in ("parameter", "min", "max"):
            r.add_column(c)
        for k, (lo, hi) in info["ranges"].items():
            r.add_row(k, f"{lo:.4g}", f"{hi:.4g}")
        console.print(r)
