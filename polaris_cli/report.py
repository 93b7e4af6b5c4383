"""Rendering results: rich tables for people, matplotlib figures for papers.

Figures are written atomically (rendered to memory, then renamed into place) with the
Agg backend, so no display is needed.  Every figure's title carries n, seed, backend,
surface, robot and version, as every published figure must.
"""

from __future__ import annotations

import io
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from rich.table import Table

from polaris_cli.experiment import CellTable, PairedComparison, SurvivalCurve
from polaris_cli.output import write_atomic


def thesis_table(t: CellTable, sizes: dict[str, dict[str, float]] | None = None) -> Table:
    """The thesis's table: directions x distances, successes out of N, totals; with
    ``sizes`` (distance label -> push_sizes entry) each column names J, Δv and the
    capture point's jump, so another robot's table can be read against it."""
    dists = sorted({x for row in t.cells.values() for x in row})
    table = Table(title=f"{t.strategy} on {t.surface}: successes / pushes")
    table.add_column("side hit")
    for x in dists:
        z = (sizes or {}).get(x)
        head = x if z is None else (f"{x}\n{z['impulse_ns']:.2f} N·s\nΔv {z['dv_m_s']:.2f} m/s"
                                    f"\nΔξ {100 * z['cp_offset_m']:.1f} cm")
        table.add_column(head, justify="right")
    table.add_column("total", justify="right")
    table.add_column("rate [95% CI]", justify="right")
    for d, row in t.cells.items():
        tot = t.by_direction[d]
        table.add_row(d, *[f"{row[x].k}/{row[x].n}" if x in row else "-" for x in dists],
                      f"{tot.k}/{tot.n}", tot.text())
    o = t.overall
    table.add_row("[bold]all[/bold]", *["" for _ in dists], f"{o.k}/{o.n}", o.text())
    return table


def comparison_table(tables: Sequence[CellTable]) -> Table:
    """Overall success per strategy and surface (the thesis's Figure 4.67 as a table)."""
    surfaces = sorted({t.surface for t in tables})
    strategies = list(dict.fromkeys(t.strategy for t in tables))
    out = Table(title="success over all pushes, Wilson 95% interval")
    out.add_column("strategy")
    for s in surfaces:
        out.add_column(s, justify="right")
    for st in strategies:
        cells = []
        for s in surfaces:
            match = [t for t in tables if t.strategy == st and t.surface == s]
            cells.append(match[0].overall.text() if match else "-")
        out.add_row(st, *cells)
    return out


def sweep_table(curves: Sequence[SurvivalCurve], bounds: dict[str, dict[str, float]],
                mass: float | None = None) -> Table:
    """J50 / J90 beside the LIPM bounds; with ``mass`` (kg) also as Δv = J / m."""
    out = Table(title="survival sweep: impulse survived 50% / 90% of the time (N·s)")
    cols = ["strategy", "side hit", "J50", "J90"]
    if mass:
        cols += ["Δv50 m/s", "Δv90 m/s"]
    for c in (*cols, "bound 0 steps", "1 step", "2 steps"):
        out.add_column(c, justify="right")
    for c in curves:
        b = bounds.get(c.direction, {})
        dv = [_num(c.j50 / mass), _num(c.j90 / mass)] if mass else []
        out.add_row(c.strategy, c.direction, _num(c.j50), _num(c.j90), *dv, _num(b.get("J0")),
                    _num(b.get("J1")), _num(b.get("J2")))
    return out


def paired_table(pairs: Sequence[PairedComparison]) -> Table:
    """Per pair of strategies: the discordant pushes and the exact McNemar p-value."""
    out = Table(title="paired over the same pushes: A only / B only = pushes only A / only B "
                      "recovered; exact McNemar p; 'better' only where p < 0.05")
    for c in ("surface", "A vs B", "A only", "B only", "pairs", "p", "better"):
        out.add_column(c, justify="left" if c in ("surface", "A vs B", "better") else "right")
    for p in pairs:
        better = p.winner or "-"
        out.add_row(p.surface, f"{p.a} vs {p.b}", str(p.a_only), str(p.b_only), str(p.n),
                    f"{p.p_value:.2g}", better)
    return out


def _err(v: float) -> float:
    """An error-bar length in percent; rounding can make a zero one slightly negative."""
    return max(0.0, 100.0 * v)


def _num(v: float | None) -> str:
    return "-" if v is None or not math.isfinite(v) else f"{v:.2f}"


# ------------------------------------------------------------------------ figures


def _save(fig: Any, path: Path) -> Path:
    import matplotlib.pyplot as plt

    buf = io.BytesIO()
    fig.savefig(buf, format=path.suffix.lstrip(".") or "png", dpi=110, bbox_inches="tight")
    plt.close(fig)
    return write_atomic(path, buf.getvalue())


def _plt() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def bar_chart(t: CellTable, path: Path, caption: str) -> Path:
    """Successes per direction and distance (like the thesis's Figures 4.43-4.64)."""
    plt = _plt()
    dists = sorted({x for row in t.cells.values() for x in row})
    dirs = list(t.cells)
    fig, ax = plt.subplots(figsize=(7, 4))
    width = 0.8 / max(1, len(dists))
    for i, x in enumerate(dists):
        rates = [t.cells[d].get(x) for d in dirs]
        ys = [100 * r.p if r else 0 for r in rates]
        lo = [_err(r.p - r.ci[0]) if r else 0 for r in rates]
        hi = [_err(r.ci[1] - r.p) if r else 0 for r in rates]
        xs = [j + (i - (len(dists) - 1) / 2) * width for j in range(len(dirs))]
        ax.bar(xs, ys, width, yerr=[lo, hi], capsize=3, label=x)
    ax.set_xticks(range(len(dirs)), dirs)
    ax.set_ylim(0, 105)
    ax.set_ylabel("success (%), Wilson 95% CI")
    ax.set_title(f"{t.strategy} on {t.surface}: {t.overall.text()}", fontsize=10)
    ax.legend(title="release distance")
    fig.text(0.01, -0.02, caption, fontsize=7)
    return _save(fig, path)


def comparison_chart(tables: Sequence[CellTable], path: Path, caption: str) -> Path:
    """Overall success per strategy per surface (like the thesis's Figure 4.67)."""
    plt = _plt()
    surfaces = sorted({t.surface for t in tables})
    strategies = list(dict.fromkeys(t.strategy for t in tables))
    fig, ax = plt.subplots(figsize=(7, 4))
    width = 0.8 / max(1, len(surfaces))
    for i, s in enumerate(surfaces):
        xs, ys, err_lo, err_hi = [], [], [], []
        for j, st in enumerate(strategies):
            m = [t for t in tables if t.strategy == st and t.surface == s]
            if not m:
                continue
            r = m[0].overall
            xs.append(j + (i - (len(surfaces) - 1) / 2) * width)
            ys.append(100 * r.p)
            err_lo.append(_err(r.p - r.ci[0]))
            err_hi.append(_err(r.ci[1] - r.p))
        ax.bar(xs, ys, width, yerr=[err_lo, err_hi], capsize=3, label=s)
    ax.set_xticks(range(len(strategies)), strategies)
    ax.set_ylim(0, 105)
    ax.set_ylabel("success (%), Wilson 95% CI")
    ax.legend(title="surface")
    fig.text(0.01, -0.02, caption, fontsize=7)
    return _save(fig, path)


def survival_chart(curves: Sequence[SurvivalCurve], direction: str,
                   bounds: dict[str, float], path: Path, caption: str) -> Path:
    """Success against impulse with the LIPM 0/1/2-step capturability bounds."""
    import numpy as np

    plt = _plt()
    fig, ax = plt.subplots(figsize=(7, 4))
    for c in (c for c in curves if c.direction == direction):
        xs = np.array(c.impulses)
        ys = np.array([r.p for r in c.rates])
        lo = [_err(r.p - r.ci[0]) for r in c.rates]
        hi = [_err(r.ci[1] - r.p) for r in c.rates]
        line = ax.errorbar(xs, 100 * ys, yerr=[lo, hi], fmt="o", capsize=2,
                           label=f"{c.strategy} (J50 {_num(c.j50)}, J90 {_num(c.j90)})")
        if math.isfinite(c.fit_b):
            grid = np.linspace(xs.min(), xs.max(), 200)
            p = 1 / (1 + np.exp(-(c.fit_a + c.fit_b * grid)))
            ax.plot(grid, 100 * p, color=line[0].get_color(), lw=1)
    for key, style in (("J0", ":"), ("J1", "--"), ("J2", "-.")):
        if key in bounds:
            ax.axvline(bounds[key], color="k", ls=style, lw=1,
                       label=f"LIPM bound, {key[1]} step(s): {bounds[key]:.2f} N·s")
    ax.set_xlabel("push impulse (N·s)")
    ax.set_ylabel("success (%), Wilson 95% CI")
    ax.set_ylim(-3, 103)
    ax.set_title(f"survival curve, hit on the {direction}", fontsize=10)
    ax.legend(fontsize=7)
    fig.text(0.01, -0.02, caption, fontsize=7)
    return _save(fig, path)
