"""Human-readable output: the summary table printed after a run, Markdown tables, the mean
and confidence interval they quote."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from rich.console import Console
from rich.table import Table

#: (key, label, format) of the rows shown after a run.
SUMMARY_ROWS = [
    ("scenario", "scenario", "{}"),
    ("controller", "controller", "{}"),
    ("seed", "seed", "{}"),
    ("status", "status", "{}"),
    ("duration_s", "simulated time (s)", "{:.0f}"),
    ("zones", "zones (a row per pass through each)", "{}"),
    ("vehicles_entered", "vehicles entered CZ", "{}"),
    ("vehicles_exited", "vehicles exited CZ", "{}"),
    ("throughput_veh_per_h", "throughput (veh/h)", "{:.0f}"),
    ("mean_travel_time_s", "mean CZ travel time (s)", "{:.2f}"),
    ("mean_delay_s", "mean delay vs free flow (s)", "{:.2f}"),
    ("mean_entry_delay_s", "mean entry delay (s)", "{:.2f}"),
    ("mean_energy", "mean energy ∫½u²dt (m²/s³)", "{:.3f}"),
    ("mean_fuel_mg", "mean fuel (mg)", "{:.0f}"),
    ("collisions", "collisions (SUMO, everywhere)", "{}"),
    ("collisions_cz_cav", "  in the CZ, a CAV involved", "{}"),
    ("collisions_cz_hdv", "  in the CZ, HDVs only", "{}"),
    ("collisions_outside_cz", "  outside the CZ", "{}"),
    ("min_rear_end_margin_m", "min rear-end margin (m)", "{:.3f}"),
    ("min_lateral_margin_m", "min lateral margin, whole CZ (m)", "{:.3f}"),
    ("min_lateral_margin_at_cp_m", "min lateral margin at CP (m)", "{:.3f}"),
    ("min_rear_end_margin_again_m", "  passes back into a zone (SUMO): rear-end (m)", "{:.3f}"),
    ("min_lateral_margin_at_cp_again_m", "  passes back into a zone (SUMO): at CP (m)",
     "{:.3f}"),
    ("ssm_conflicts", "SSM conflicts in the CZ (any measure)", "{}"),
    ("ssm_ttc_per_1000_veh", "  TTC below threshold, per 1000 veh", "{:.1f}"),
    ("ssm_ttc_1_5_per_1000_veh", "  TTC < 1.5 s, per 1000 veh", "{:.1f}"),
    ("ssm_drac_per_1000_veh", "  DRAC above threshold, per 1000 veh", "{:.1f}"),
    ("ssm_pet_per_1000_veh", "  PET below threshold, per 1000 veh", "{:.1f}"),
    ("ssm_min_ttc_s", "  min TTC in the CZ (s)", "{:.2f}"),
    ("ssm_min_pet_s", "  min PET in the CZ (s)", "{:.2f}"),
    ("infeasible_qp_steps", "infeasible QP steps", "{}"),
    ("infeasible_fraction", "infeasible fraction", "{:.4%}"),
    ("lateral_capped_fraction", "lateral rows capped at the hardest braking", "{:.4%}"),
    ("order_physics_overrides", "order gave way to physics (times)", "{}"),
    ("order_cycles_broken", "circles of waits broken (times)", "{}"),
    ("stuck_at_end", "stuck in the CZ at the end", "{}"),
    ("max_standstill_s", "longest standstill in the CZ (s)", "{:.1f}"),
    ("vehicle_steps", "vehicle-steps in CZ", "{}"),
    ("wall_time_s", "wall time (s)", "{:.1f}"),
    ("vehicle_steps_per_s", "vehicle-steps per wall second", "{:.0f}"),
]


def number(fmt: str, value: Any) -> str:
    """``fmt.format(value)``, but a negative zero prints as zero: ``-0.00`` (a value that
    rounds to zero from below, or ``-0.0`` itself) becomes ``0.00``."""
    text = fmt.format(value)
    digits = [c for c in text if c.isdigit()]
    if text.startswith("-") and digits and set(digits) == {"0"}:
        return text[1:]
    return text


def print_summary(summary: dict[str, Any], out: Path | None = None) -> None:
    """Print one run's summary as a two-column table."""
    table = Table(title="run summary", show_header=False)
    table.add_column("metric")
    table.add_column("value", justify="right")
    for key, label, fmt in SUMMARY_ROWS:
        value = summary.get(key)
        if key in summary and not (key.endswith("_again_m") and value != value) and not (
                key == "zones" and value == 1):  # (passes back: if any; zones: if several)
            table.add_row(label, number(fmt, value))
    console = Console()
    console.print(table)
    zones = out / "zones.parquet" if out is not None else None
    if zones is not None and zones.is_file():
        z = pd.read_parquet(zones)
        if len(z) > 1:
            console.print(zones_table(z))
    if out is not None:
        tables = "steps, vehicles, zones, summary" + (
            ", conflicts" if "ssm_conflicts" in summary else "")
        console.print(f"outputs in {out}/ ({tables} .parquet; run.json)")


#: The per-zone table of a run with several zones (zones.parquet): column, header, format.
ZONE_COLUMNS = [
    ("vehicles_entered", "passes", "{}"), ("mean_delay_s", "delay s", "{:.1f}"),
    ("collisions_cz_cav", "CAV pairs", "{}"),
    ("min_rear_end_margin_m_cav", "rear m", "{:.2f}"),
    ("min_lateral_margin_at_cp_m_cav", "CP m", "{:.2f}"),
    ("infeasible_steps", "infeas.", "{}"),
    ("max_standstill_s", "stand s", "{:.0f}"),
]


def zones_table(zones: pd.DataFrame) -> Table:
    """zones.parquet as a table, a row per zone (labels cut to 24 characters): passes,
    delay, colliding pairs with a CAV, the CAVs' smallest rear-end margin and lateral
    margin at a CP, infeasible QP steps, the longest standstill."""
    table = Table(title="per zone (zones.parquet)")
    table.add_column("zone")
    cols = [c for c in ZONE_COLUMNS if c[0] in zones]
    for _, header, _ in cols:
        table.add_column(header, justify="right")
    for _, r in zones.iterrows():
        label = r["zone"] if len(r["zone"]) <= 24 else r["zone"][:23] + "…"
        table.add_row(label, *(number(fmt, r[k]) for k, _, fmt in cols))
    return table


def markdown_table(header: list[str], rows: list[list[str]]) -> str:
    """A GitHub-flavoured Markdown table."""
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(str(c).replace("|", "\\|") for c in r) + " |" for r in rows]
    return "\n".join(lines)


def mean_ci(values: Any, level: float = 0.95) -> tuple[float, float, float, int]:
    """Mean and Student-t confidence interval (lo, hi) of the finite values; n used."""
    from scipy import stats

    x = np.asarray(values, dtype=float)
    x = x[np.isfinite(x)]
    n = len(x)
    if n == 0:
        return math.nan, math.nan, math.nan, 0
    m = float(x.mean())
    if n == 1:
        return m, math.nan, math.nan, 1
    half = float(stats.t.ppf(0.5 + level / 2, n - 1)) * float(x.std(ddof=1)) / math.sqrt(n)
    return m, m - half, m + half, n
