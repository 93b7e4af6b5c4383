"""``polaris plugins``: every plugin, what it registers and where it came from."""

from __future__ import annotations

import typer
from rich.table import Table

from polaris_cli.output import console, print_json
from polaris_cli.plugins import get_registry


def register(app: typer.Typer) -> None:
    @app.command("plugins")
    def plugins_cmd(
        json_out: bool = typer.Option(False, "--json", help="Print one JSON document."),
    ) -> None:
        """List every plugin, what it registers and where it came from.

        Kinds: strategy, backend, robot, surface, servo and imu (servo and IMU models
        are TOML files; the core's built-in plugin registers the shipped ones)."""
        reg = get_registry()
        rows = [
            {"plugin": p.name, "source": p.source, "module": p.module,
             "registers": p.registers, "error": p.error}
            for p in reg.plugins.values()
        ]
        if json_out:
            kinds = {k: {n: {"plugin": e.plugin, "description": e.description}
                         for n, e in sorted(v.items())} for k, v in reg.entries.items()}
            print_json({"plugins": rows, "registered": kinds})
            return
        table = Table(title="polaris plugins")
        for col in ("plugin", "registers", "source", "status"):
            table.add_column(col, overflow="fold")  # long model names wrap, never cut
        for r in rows:
            status = f"[red]failed: {r['error']}[/red]" if r["error"] else "ok"
            table.add_row(r["plugin"], "\n".join(r["registers"]) or "-", r["source"], status)
        console.print(table)
