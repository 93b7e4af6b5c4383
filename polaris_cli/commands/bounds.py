"""``polaris bounds``: the largest push a robot could survive, by physics alone."""

from __future__ import annotations

import math

import typer
from rich.table import Table

from polaris_cli import __version__
from polaris_cli.bounds import robot_bounds
from polaris_cli.commands.robot import ROBOT_HELP
from polaris_cli.output import console, print_json
from polaris_cli.push import THESIS_ROBOT_MASS, pendulum_impulse, robot_pendulum
from polaris_cli.robot import load_robot


def register(app: typer.Typer) -> None:
    @app.command("bounds")
    def bounds_cmd(
        robot: str = typer.Option("polaris", "--robot", help=ROBOT_HELP),
        json_out: bool = typer.Option(False, "--json", help="Print one JSON document."),
    ) -> None:
        """Largest recoverable impulse with 0, 1, 2 and infinitely many steps, per side hit.

        N-step capturability of the LIPM (Koolen et al. 2012, eq. 26) from the robot's
        mass, CoM height, feet and step ranges; for the push we deliver (a force held
        0.1 s) too, and for side pushes met with the inner foot in the air (it must land
        before the stance foot can step out).  An upper bound: a real robot does worse.
        """

        spec = load_robot(robot)
        b = robot_bounds(spec)
        pend = robot_pendulum(spec)
        thesis = {f"{d}cm": pendulum_impulse(d / 100) for d in (30, 40, 50)}
        pushes = {k: {"impulse_ns": j, "dv_m_s": j / b.mass,
                      "beyond_1_step": b.beyond(j, 1),
                      "beyond_1_step_instantaneous": b.beyond(j, 1, finite=False),
                      "beyond_inf_steps": b.beyond(j, math.inf),
                      "beyond_inner_foot_in_the_air": b.beyond_inner(j)}
                  for k, j in b.pushes.items()}
        doc = {"robot": b.robot, "version": __version__, "mass_kg": b.mass, "z0_m": b.z0,
               "omega_1_s": b.omega, "dt_step_s": b.dt_step,
               "push_duration_s": b.push_duration, "directions": b.by_direction,
               "thesis_push_impulses_ns": thesis, "pendulum": pend.to_dict(),
               "protocol_pushes": pushes}
        if json_out:
            print_json(doc)
            return
        console.print(f"[bold]{b.robot}[/bold]: mass {b.mass:.3f} kg, CoM height {b.z0:.3f} m "
                      f"(ω = {b.omega:.2f} 1/s), shortest step {b.dt_step:.3f} s")
        t = Table(title="largest recoverable impulse, N·s (LIPM capturability)")
        for c in ("side hit", "r_max m", "l_max m", "0 steps", "1 step", "2 steps", "∞ steps"):
            t.add_column(c)
        for d, row in b.by_direction.items():
            t.add_row(d, f"{row['r_max_m']:.3f}", f"{row['l_max_m']:.3f}", f"{row['J0']:.2f}",
                      f"{row['J1']:.2f}", f"{row['J2']:.2f}", f"{row['J_inf']:.2f}")
        console.print(t)
        t = Table(title=f"the push we deliver: a force held {b.push_duration:g} s, CoP at "
                        "the best edge, the robot's \\[reach], one foot under it for side "
                        "pushes, N·s")
        for c in ("side hit", "r_max m", "l_max m", "0 steps", "1 step", "2 steps", "∞ steps",
                  "inner foot in the air"):
            t.add_column(c)
        for d, row in b.by_direction.items():
            t.add_row(d, f"{row['finite_r_max_m']:.3f}", f"{row['finite_l_max_m']:.3f}",
                      f"{row['F0']:.2f}", f"{row['F1']:.2f}", f"{row['F2']:.2f}",
                      f"{row['F_inf']:.2f}", f"{row['F_inner']:.2f} / "
                      f"{row['F_inner_walking']:.2f}" if "F_inner" in row else "-")
        console.print(t)
        console.print("  side pushes, inner foot in the air: it must land first (no cross-over);"
                      " the better of standing on the stance sole's edge and stepping out "
                      "with the stance foot after the double support; standing start / "
                      "walking (the DCM where a walk in place has it as the stance begins)")
        console.print("thesis pendulum pushes (m·v): " + ", ".join(
            f"{k} {v:.2f} N·s" for k, v in thesis.items()))
        console.print(f"this robot's protocol pushes ({pend.describe()}"
                      + (", the thesis's pendulum" if pend.is_thesis else "") + "):")

        def sides(over: list[str]) -> str:
            return "every side" if len(over) == 4 else ", ".join(over) or "no side"

        for k, row in pushes.items():
            inst, deliv = row["beyond_1_step_instantaneous"], row["beyond_1_step"]
            note = (f"beyond the 1-step bound: instantaneous on {sides(inst)}, as we deliver "
                    f"it on {sides(deliv)}" if inst or deliv
                    else "within the 1-step bound on every side")
            if row["beyond_inf_steps"]:
                note += f"; beyond any number of steps on {sides(row['beyond_inf_steps'])}"
            if row["beyond_inner_foot_in_the_air"]:
                note += (", beyond what it can do with the inner foot in the air on "
                         f"{sides(row['beyond_inner_foot_in_the_air'])}")
            console.print(f"  {k}: {row['impulse_ns']:.2f} N·s (Δv {row['dv_m_s']:.3f} m/s), "
                          + note)
        if (pend.is_thesis and abs(b.mass / THESIS_ROBOT_MASS - 1) > 0.05
                and any(r["beyond_1_step"] for r in pushes.values())):
            console.print("  (a robot may declare its own pendulum, or scale = \"delta_v\" "
                          "for Polaris's Δv, in robot.toml \\[push])")
