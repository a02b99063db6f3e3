"""``ocbf-traffic compare``: OCBF vs SUMO's default on identical traffic, over seeds.

Both arms of a seed share one scenario and one seed, hence one route file (same vehicles,
departure times, lanes and speeds). Runs go to ``OUT/runs/<controller>-s<seed>/`` through
the sweep machinery (worker processes in parallel, each running one run after another;
complete runs of the same configuration are reused). Outputs: ``comparison.parquet`` (a
row per run plus a row per controller with the mean and the 95 % Student-t confidence
interval of the key metrics), the plots of :mod:`ocbf_traffic.study.plots` and
``report.md``.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from ocbf_traffic.atomic import write_parquet_atomic
from ocbf_traffic.errors import UserError
from ocbf_traffic.scenario.config import load_scenario
from ocbf_traffic.sim import tripinfo
from ocbf_traffic.study.report import markdown_table, mean_ci, number
from ocbf_traffic.study.sweep import RunSpec, execute_all, parse_seeds, publish_study

ARMS = ("ocbf", "sumo")

#: (summary key, label, format) of the metrics aggregated with confidence intervals.
METRICS = [
    ("mean_travel_time_s", "mean CZ travel time (s)", "{:.2f}"),
    ("mean_delay_s", "mean delay vs free flow (s)", "{:.2f}"),
    ("mean_energy", "mean energy ∫½u²dt (m²/s³)", "{:.3f}"),
    ("mean_fuel_mg", "mean fuel (mg)", "{:.0f}"),
    ("throughput_veh_per_h", "throughput (veh/h)", "{:.0f}"),
    ("min_rear_end_margin_m", "min rear-end margin (m)", "{:.3f}"),
    ("min_lateral_margin_m", "min lateral margin, whole CZ (m)", "{:.3f}"),
    ("min_lateral_margin_at_cp_m", "min lateral margin at CP (m)", "{:.3f}"),
    ("collisions", "collisions (SUMO, everywhere)", "{:.1f}"),
    ("collisions_cz_cav", "collisions in the CZ, a CAV involved", "{:.1f}"),
    ("collisions_cz_hdv", "collisions in the CZ, HDVs only", "{:.1f}"),
    ("collisions_outside_cz", "collisions outside the CZ", "{:.1f}"),
    ("infeasible_fraction", "infeasible QP fraction", "{:.4%}"),
    ("lateral_capped_fraction", "lateral rows capped at the hardest braking", "{:.4%}"),
    ("ssm_conflicts", "SSM conflicts in the CZ (any measure)", "{:.1f}"),
    ("ssm_ttc_per_1000_veh", "SSM: TTC below threshold, per 1000 veh", "{:.1f}"),
    ("ssm_ttc_1_5_per_1000_veh", "SSM: TTC < 1.5 s, per 1000 veh", "{:.1f}"),
    ("ssm_drac_per_1000_veh", "SSM: DRAC above threshold, per 1000 veh", "{:.1f}"),
    ("ssm_pet_per_1000_veh", "SSM: PET below threshold, per 1000 veh", "{:.1f}"),
    ("ssm_min_ttc_s", "SSM: min TTC in the CZ (s)", "{:.2f}"),
    ("ssm_min_pet_s", "SSM: min PET in the CZ (s)", "{:.2f}"),
    ("trip_delay_s", "RESCO delay per trip, whole map (s)", "{:.2f}"),
    ("trip_time_loss_s", "time loss per trip, whole map (s)", "{:.2f}"),
    ("depart_delay_s", "depart delay per trip (s)", "{:.2f}"),
    ("waiting_time_s", "waiting time per trip (s)", "{:.2f}"),
    ("trip_duration_s", "trip duration (s)", "{:.2f}"),
]

#: Metrics that only some runs have, aggregated and shown only when the runs have them:
#: SUMO's SSM device's (``ssm.enabled``) and the trips of a route file's runs
#: (:mod:`ocbf_traffic.sim.tripinfo`).
OPTIONAL_METRICS = {key for key, *_ in METRICS
                    if key.startswith("ssm_") or key in tripinfo.SUMMARY_KEYS}

#: The counts among them: whole numbers when there is one seed (their mean over seeds is not).
COUNTS = {key for key, *_ in METRICS if key.startswith("collisions") or key == "ssm_conflicts"}


def comparison_frame(runs: pd.DataFrame) -> pd.DataFrame:
    """Per-run rows (``row = "run"``) plus one ``row = "mean"`` per controller.

    The mean rows hold the mean of each metric in its own column and the interval in
    ``<metric>_ci95_lo`` / ``<metric>_ci95_hi``; ``n_seeds`` counts the completed runs.
    """
    runs = runs.copy()
    runs.insert(0, "row", "run")
    aggs = []
    for arm in ARMS:
        sub = runs[(runs["controller"] == arm) & (runs["status"] == "completed")]
        row: dict[str, Any] = {"row": "mean", "controller": arm, "status": "aggregate",
                               "n_seeds": len(sub)}
        if "scenario" in runs:
            row["scenario"] = runs["scenario"].dropna().iloc[0] if runs["scenario"].notna().any() \
                else None
        for key, *_ in METRICS:
            if key in OPTIONAL_METRICS and key not in runs:
                continue
            m, lo, hi, n = mean_ci(sub[key] if key in sub else [])
            row[key], row[f"{key}_ci95_lo"], row[f"{key}_ci95_hi"] = m, lo, hi
            row[f"{key}_n"] = n
        aggs.append(row)
    comp = pd.concat([runs, pd.DataFrame(aggs)], ignore_index=True)
    comp["seed"] = comp["seed"].astype("Int64")  # stays an integer next to the NaN of means
    return comp


# -- tables ----------------------------------------------------------------------------------
def _fmt(fmt: str, v: float) -> str:
    return "–" if v is None or not np.isfinite(v) else number(fmt, v)


def _cell(agg: pd.Series, key: str, fmt: str) -> str:
    m, lo, hi = agg.get(key), agg.get(f"{key}_ci95_lo"), agg.get(f"{key}_ci95_hi")
    if m is None or not np.isfinite(m):
        return "–"
    if lo is None or not np.isfinite(lo):
        return _fmt(fmt, m)
    return f"{_fmt(fmt, m)} [{_fmt(fmt, lo)}, {_fmt(fmt, hi)}]"


def _one_seed(comp: pd.DataFrame) -> bool:
    return len(comp[comp["row"] == "run"]["seed"].unique()) == 1


def metric_header(comp: pd.DataFrame) -> str:
    """The first column's title: what the cells are (one seed has no interval)."""
    return "metric" if _one_seed(comp) else "metric (mean [95 % CI])"


def table_rows(comp: pd.DataFrame) -> list[tuple[str, str, str]]:
    """(metric label, ocbf cell, sumo cell): mean [95 % CI] per arm (one seed: its value)."""
    aggs = {r["controller"]: r for _, r in comp[comp["row"] == "mean"].iterrows()}
    one = _one_seed(comp)
    rows = [("completed seeds", *(str(int(aggs[a]["n_seeds"])) for a in ARMS))]
    for key, label, fmt in METRICS:
        if key in OPTIONAL_METRICS and key not in comp:
            continue
        fmt = "{:.0f}" if one and key in COUNTS else fmt
        rows.append((label, *(_cell(aggs[a], key, fmt) for a in ARMS)))
    return rows


def print_table(comp: pd.DataFrame, title: str) -> None:
    """The side-by-side table on the terminal."""
    from rich.console import Console
    from rich.table import Table

    t = Table(title=title)
    t.add_column(metric_header(comp))
    for arm in ARMS:
        t.add_column("OCBF" if arm == "ocbf" else "SUMO default (Krauss)", justify="right")
    for row in table_rows(comp):
        t.add_row(*row)
    Console().print(t)


def write_report(out: Path, comp: pd.DataFrame, plots: list[tuple[str, str]], sc_name: str,
                 duration: float, seeds: list[int], overrides: list[str]) -> Path:
    """``report.md``: the setup, the aggregate table, the per-run table and every plot."""
    runs = comp[comp["row"] == "run"]
    lines = [f"# OCBF vs SUMO default: {sc_name}", "",
             f"Scenario `{sc_name}`, {duration:g} s simulated per run, seeds "
             f"{', '.join(map(str, seeds))}" + (f", overrides `{' '.join(overrides)}`"
                                                 if overrides else "") + ".",
             "Both arms of a seed run the same route file (same vehicles, departure times, "
             "lanes and entry speeds). Intervals are 95 % Student-t over seeds.", "",
             "## Summary", "",
             markdown_table([metric_header(comp), "OCBF", "SUMO default"],
                            [list(r) for r in table_rows(comp)]), ""]
    cols = ["controller", "seed", "status", *(k for k, *_ in METRICS if k in runs)]
    per = []
    for _, r in runs.iterrows():
        cells = []
        for c in cols:
            fmt = next((f for k, _, f in METRICS if k == c), "{}")
            v = r[c]
            if (c == "seed" or c.startswith("collisions")) and pd.notna(v):
                cells.append(str(int(v)))
            elif isinstance(v, float | np.floating):
                cells.append(_fmt(fmt, v))
            else:
                cells.append(str(v))
        per.append(cells)
    lines += ["## Runs", "", markdown_table(cols, per), ""]
    failed = runs[runs["status"] != "completed"]
    for _, r in failed.iterrows():
        lines.append(f"- run {r['controller']}-s{r['seed']} failed: {r.get('error')}")
    lines += ["## Plots", ""]
    for name, title in plots:
        lines += [f"### {title}", "", f"![{title}]({name})", ""]
    path = out / "report.md"
    path.write_text("\n".join(lines))
    return path


# -- the command -----------------------------------------------------------------------------
def run_compare(scenario: str, seeds: list[int], out: str | Path, *,
                duration: float | None = None, overrides: list[str] | None = None,
                workers: int | None = None, progress: bool = False,
                plots: bool = True) -> pd.DataFrame:
    """Run both arms (OCBF, SUMO's default) for every seed into ``out`` on identical traffic,
    one process per run (``workers`` at a time, default the CPU count); write
    ``comparison.parquet``, the plots and ``report.md``. Returns the comparison frame: a row
    per run, then per controller the mean and 95 % CI rows (column ``row``)."""
    out = Path(out)
    workers = workers or os.cpu_count()
    from ocbf_traffic.cosim.runner import prepare_out
    from ocbf_traffic.study import plots as plotting

    overrides = list(overrides or [])
    if any(o.split("=", 1)[0].strip() in ("controller", "seed") for o in overrides):
        raise UserError("compare runs both controllers over --seeds; do not --set controller "
                        "or seed")
    # Validate once up front: a bad --set is the user's error, not a failed run.
    sc = load_scenario(scenario, overrides, duration=duration)
    prepare_out(out)
    specs = [RunSpec.resolve(scenario, overrides, out_dir=out / "runs" / f"{arm}-s{seed}",
                             labels={"controller": arm, "seed": seed}, controller=arm,
                             seed=seed, duration=duration)
             for seed in seeds for arm in ARMS]
    for s in specs:
        if s.error:
            raise UserError(s.error)
    results = execute_all(specs, workers=workers, progress=progress, log=out / "compare.log")
    publish_study(out, specs, ())
    rows = []
    for s in specs:
        res = results[s.run_id]
        row: dict[str, Any] = {"controller": s.labels["controller"], "seed": s.labels["seed"],
                               "status": res["status"], "error": res.get("error"),
                               "run_dir": str(Path(s.out_dir).relative_to(out.resolve()))}
        for k, v in (res.get("summary") or {}).items():
            row.setdefault(k, v)
        rows.append(row)
    runs = pd.DataFrame(rows)
    runs["error"] = runs["error"].astype("string")
    comp = comparison_frame(runs)
    write_parquet_atomic(comp, out / "comparison.parquet")
    made: list[tuple[str, str]] = []
    if plots:
        done = {(s.labels["controller"], s.labels["seed"]): Path(s.out_dir) for s in specs
                if results[s.run_id]["status"] == "completed"}
        made = plotting.comparison_plots(out, done, sc)
    write_report(out, comp, made, sc.name, sc.duration, seeds, overrides)
    return comp


def cmd_compare(args: argparse.Namespace) -> int:
    """``ocbf-traffic compare``: exit 1 if any run failed (outputs are still written)."""
    seeds = parse_seeds(args.seeds)
    if args.workers is not None and args.workers < 1:
        raise UserError(f"--workers {args.workers}: must be at least 1")
    sc = load_scenario(args.scenario, args.set, duration=args.duration)
    out = Path(args.out) if args.out else Path("results") / f"compare-{sc.name}"
    comp = run_compare(args.scenario, seeds, out, duration=args.duration, overrides=args.set,
                       workers=args.workers, progress=sys.stderr.isatty() and not args.no_progress)
    which = f"seed {seeds[0]}" if len(seeds) == 1 else f"seeds {args.seeds}"
    print_table(comp, f"{sc.name}: OCBF vs SUMO default on the same traffic, "
                f"{sc.duration:g} s, {which}")
    runs = comp[comp["row"] == "run"]
    failed = runs[runs["status"] != "completed"]
    for _, r in failed.iterrows():
        print(f"failed {r['controller']}-s{r['seed']}: {r['error']}")
    print(f"outputs in {out}/ (comparison.parquet, report.md, *.png, runs/; the study as one "
          "dataset per table: steps/, vehicles/, summary/, ...)")
    return 1 if len(failed) else 0


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Options of ``ocbf-traffic compare``."""
    p.add_argument("scenario", help="scenario name (see `ocbf-traffic scenarios`) or .toml path")
    p.add_argument("--seeds", default="1-10", help="seeds: 1-10 (default), 1,3,5 or 7")
    p.add_argument("--duration", type=float, help="simulated seconds (default: the scenario's)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override any scenario key except controller and seed (repeatable)")
    p.add_argument("--workers", type=int, help="parallel runs (default: CPU count)")
    p.add_argument("--out", help="output folder (default: results/compare-<scenario>)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
