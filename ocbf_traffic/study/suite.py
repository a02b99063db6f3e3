"""Every signalised junction of a real map as its own control zone: ``ocbf-traffic suite``.

A map (a SUMO net and its route file, e.g. one of the RESCO benchmark's) is turned into a
sweep: every junction of type ``traffic_light`` as a single-junction CZ (the rest of the
map under SUMO with its signals), both arms (OCBF signal-free; SUMO keeping the signals),
each CAV share, each seed. The sweep file and the map's scenario file are written into the
output folder, so ``ocbf-traffic sweep OUT/suite.toml --out OUT`` resumes or repeats it;
``suite.md`` is the table per junction with the floors each run meets.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pandas as pd

from ocbf_traffic.errors import UserError
from ocbf_traffic.scenario.config import override_pairs
from ocbf_traffic.sim.geometry import signalised_junctions
from ocbf_traffic.study.report import number

#: The floors a run of OCBF must meet on a real junction (issue 31): no collision in the CZ
#: with a CAV involved, nobody stuck in the CZ at the end, CAV rear-end and lateral margins
#: (cut-ins by HDVs apart) at least ``MARGIN_FLOOR_M``, infeasible QP steps below
#: ``INFEASIBLE_CEILING`` of the CAV vehicle-steps.
MARGIN_FLOOR_M = -0.05
INFEASIBLE_CEILING = 0.005


@dataclass(frozen=True)
class MapFiles:
    """A map's net and route file and its time window (from its ``.sumocfg``)."""

    net: Path
    routes: Path
    begin_s: float
    end_s: float


def map_files(folder: str | Path) -> MapFiles:
    """The net, route file and window of a map folder holding one ``.sumocfg``."""
    d = Path(folder)
    cfgs = sorted(d.glob("*.sumocfg")) if d.is_dir() else []
    if len(cfgs) != 1:
        raise UserError(f"map folder {str(folder)!r}: expected one .sumocfg in it, found "
                        f"{len(cfgs)}")
    root = ET.parse(cfgs[0]).getroot()

    def value(tag: str) -> str:
        el = root.find(f".//{tag}")
        if el is None or "value" not in el.attrib:
            raise UserError(f"{cfgs[0]}: no <{tag} value=...>")
        return el.attrib["value"]

    net, routes = d / value("net-file"), d / value("route-files").split(",")[0]
    for p in (net, routes):
        if not p.is_file():
            raise UserError(f"{cfgs[0]}: {p} does not exist")
    return MapFiles(net.resolve(), routes.resolve(), float(value("begin")), float(value("end")))


def write_suite(out: Path, m: MapFiles, *, window_s: float, drain_s: float,
                cz_length_m: float, shares: list[float], seeds: list[int],
                junctions: list[str], arms: tuple[str, ...] = ("ocbf", "sumo"),
                fixed: Sequence[tuple[str, Any]] = ()) -> Path:
    """Write ``out/map.toml`` (the scenario) and ``out/suite.toml`` (the sweep, ``fixed``
    its ``[set]``: ``--set`` pairs); return the sweep file's path."""
    out.mkdir(parents=True, exist_ok=True)
    (out / "map.toml").write_text(
        f'description = "every signalised junction of {m.net.name} as its own CZ"\n'
        f'network = "{m.net}"\nduration = {window_s + drain_s!r}\n'
        f'[cz]\nlength_m = {cz_length_m!r}\n'
        f'[demand]\nroutes = "{m.routes}"\nbegin_s = {m.begin_s!r}\n'
        f'end_s = {m.begin_s + window_s!r}\n')
    def toml_list(items) -> str:
        return "[" + ", ".join(json.dumps(x) for x in items) + "]"

    grid = (f'"cz.junctions" = {toml_list(junctions)}\n'
            f'controller = {toml_list(arms)}\n'
            f'"demand.cav_share" = [{", ".join(repr(s) for s in shares)}]\n')
    path = out / "suite.toml"
    path.write_text(f'# ocbf-traffic suite: {len(junctions)} junctions of {m.net.name}\n'
                    f'scenario = "map.toml"\nseeds = [{", ".join(map(str, seeds))}]\n'
                    f'[grid]\n{grid}'
                    + ("[set]\n" + "".join(f"{json.dumps(k)} = {json.dumps(v)}\n"
                                          for k, v in fixed) if fixed else ""))
    return path


def meets(row: pd.Series) -> bool:
    """Whether an OCBF run meets every floor (:data:`MARGIN_FLOOR_M`, ...)."""
    def at_least(key: str, floor: float) -> bool:
        v = row.get(key)
        return v is None or not isinstance(v, float) or math.isnan(v) or v >= floor

    return (row.get("status") == "completed" and row.get("collisions_cz_cav", 1) == 0
            and row.get("stuck_at_end", 1) == 0
            and at_least("min_rear_end_margin_m_cav", MARGIN_FLOOR_M)
            and at_least("min_lateral_margin_at_cp_m_cav", MARGIN_FLOOR_M)
            and row.get("infeasible_fraction", 1.0) < INFEASIBLE_CEILING)


def _f(v: Any, fmt: str) -> str:
    return "-" if v is None or (isinstance(v, float) and math.isnan(v)) else number(fmt, v)


def suite_table(df: pd.DataFrame) -> str:
    """``suite.md``: per junction, CAV share and seed, the OCBF run's figures next to the
    SUMO arm's (same junction, seed): the CZ's, and RESCO's delay over the whole map (what
    the one zone does to the map's traffic); and whether the OCBF run meets every floor."""
    header = ["junction", "share", "seed", "entered (OCBF / SUMO)", "mean delay s (OCBF / SUMO)",
              "map's RESCO delay s (OCBF / SUMO)", "stuck at end", "longest standstill s",
              "collisions in CZ (CAV / HDV only)", "min rear-end m (CAV)",
              "min lateral at CP m (CAV)", "infeasible (lateral capped)", "meets all"]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    ocbf = df[df["controller"] == "ocbf"]
    sumo = df[df["controller"] == "sumo"]
    n_meet = n_all = 0
    for _, r in ocbf.iterrows():
        j = r["cz.junctions"]
        s = sumo[(sumo["cz.junctions"] == j) & (sumo["seed"] == r["seed"])]
        if "," in j:  # --whole-map: every junction at once
            j = f"{j.count(',') + 1} junctions, {int(r.get('zones', 0))} zones"
        s = s.iloc[0] if len(s) else pd.Series(dtype=object)
        n_all += 1
        if r.get("status") != "completed":
            err = str(r.get("error") or r.get("status"))
            lines.append(f"| `{j}` | {r['demand.cav_share']:g} | {r['seed']} | refused: "
                         f"{err[:160].replace('|', '/')} |" + " |" * (len(header) - 4))
            continue
        ok = meets(r)
        n_meet += ok
        lines.append("| " + " | ".join([
            f"`{j}`", f"{r['demand.cav_share']:g}", str(r["seed"]),
            f"{int(r['vehicles_entered'])} / {_f(s.get('vehicles_entered'), '{:.0f}')}",
            f"{_f(r['mean_delay_s'], '{:.1f}')} / {_f(s.get('mean_delay_s'), '{:.1f}')}",
            f"{_f(r.get('trip_delay_s'), '{:.1f}')} / {_f(s.get('trip_delay_s'), '{:.1f}')}",
            str(int(r["stuck_at_end"])), _f(r["max_standstill_s"], "{:.0f}"),
            f"{int(r['collisions_cz_cav'])} / {int(r['collisions_cz_hdv'])}",
            _f(r.get("min_rear_end_margin_m_cav"), "{:.2f}"),
            _f(r.get("min_lateral_margin_at_cp_m_cav"), "{:.2f}"),
            f"{_f(r['infeasible_fraction'], '{:.2%}')} "
            f"({_f(r.get('lateral_capped_fraction'), '{:.2%}')})",
            "yes" if ok else "no"]) + " |")
    lines.append("")
    lines.append(f"{n_meet} of {n_all} OCBF runs meet every floor.")
    return "\n".join(lines) + "\n"


def zones_table(df: pd.DataFrame, out: Path) -> str:
    """``suite.md``'s zones (``--whole-map``): per OCBF run (share, seed) and zone, its
    zones.parquet figures next to the SUMO arm's (same seed): passes, mean delay, colliding
    pairs with a CAV, the CAVs' smallest margins, infeasible QP steps, the longest
    standstill; where on the map the delay and the failures arise."""
    def zones(row: pd.Series | None) -> pd.DataFrame:
        f = out / "runs" / str(row["run_id"]) / "zones.parquet" if row is not None else None
        return pd.read_parquet(f).set_index("zone") if f is not None and f.is_file() \
            else pd.DataFrame()

    header = ["share", "seed", "zone", "passes (OCBF / SUMO)", "mean delay s (OCBF / SUMO)",
              "CAV colliding pairs", "min rear-end m (CAV)", "min lateral at CP m (CAV)",
              "infeasible steps", "longest standstill s"]
    lines = ["", "Per zone:", "", "| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    sumo = df[df["controller"] == "sumo"]
    for _, r in df[(df["controller"] == "ocbf") & (df["status"] == "completed")].iterrows():
        s = sumo[sumo["seed"] == r["seed"]]
        zs, zb = zones(r), zones(s.iloc[0] if len(s) else None)
        for label, z in zs.iterrows():
            b = zb.loc[label] if label in zb.index else pd.Series(dtype=object)
            lines.append("| " + " | ".join([
                f"{r['demand.cav_share']:g}", str(r["seed"]),
                f"`{label if len(label) <= 24 else label[:23] + '…'}`",
                f"{int(z['vehicles_entered'])} / {_f(b.get('vehicles_entered'), '{:.0f}')}",
                f"{_f(z['mean_delay_s'], '{:.1f}')} / {_f(b.get('mean_delay_s'), '{:.1f}')}",
                str(int(z["collisions_cz_cav"])),
                _f(z["min_rear_end_margin_m_cav"], "{:.2f}"),
                _f(z["min_lateral_margin_at_cp_m_cav"], "{:.2f}"),
                _f(z.get("infeasible_steps"), "{:.0f}"),
                _f(z["max_standstill_s"], "{:.0f}")]) + " |")
    return "\n".join(lines) + "\n"


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The ``suite`` subcommand's arguments."""
    p.add_argument("map", help="a map folder with one .sumocfg (its net, route file, window)")
    p.add_argument("--out", required=True, help="output folder (resumed if it exists)")
    p.add_argument("--window", type=float, default=3600.0,
                   help="seconds of demand from the map's begin (default 3600)")
    p.add_argument("--drain", type=float, default=600.0,
                   help="seconds after the demand ends (default 600)")
    p.add_argument("--cz-length", type=float, default=150.0, help="cz.length_m (default 150)")
    p.add_argument("--shares", default="1,0.5", help="CAV shares (default 1,0.5)")
    p.add_argument("--seeds", default="3", help="seeds, e.g. 1-5 or 3 (default 3)")
    p.add_argument("--arms", default="ocbf,sumo",
                   help="the arms to run: ocbf, sumo or both (default ocbf,sumo)")
    p.add_argument("--junctions", default="", help="only these junction ids (comma-separated)")
    p.add_argument("--whole-map", action="store_true",
                   help="one run per arm, share and seed with every signalised junction (or "
                   "those of --junctions) at once, each its zone; suite.md adds the zones")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a scenario key in every run, e.g. --set "
                   "ocbf.sequencing=dr (repeatable)")
    p.add_argument("--workers", type=int, default=None, help="parallel runs (default: cores)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def _numbers(text: str, what: str, cast: type) -> list:
    try:
        out: list = []
        for part in text.split(","):
            if "-" in part.strip()[1:] and cast is int:
                a, b = part.split("-")
                out += list(range(int(a), int(b) + 1))
            else:
                out.append(cast(part))
        return out
    except ValueError:
        raise UserError(f"--{what} {text!r}: expected a comma-separated list of numbers"
                        + (" or a range like 1-5" if cast is int else "")) from None


def cmd_suite(args: argparse.Namespace) -> int:
    """Run the suite of a map and write ``suite.md``."""
    from ocbf_traffic.study.sweep import run_sweep

    m = map_files(args.map)
    junctions = signalised_junctions(m.net)
    if args.junctions:
        want = [j for j in args.junctions.split(",") if j]
        bad = [j for j in want if j not in junctions]
        if bad:
            raise UserError(f"--junctions: {bad[0]!r} is not a signalised junction of "
                            f"{m.net.name} (they are: {', '.join(junctions)})")
        junctions = want
    for name, v in (("window", args.window), ("drain", args.drain),
                    ("cz-length", args.cz_length)):
        if not v > 0:
            raise UserError(f"--{name} {v!r}: must be positive")
    arms = tuple(a for a in args.arms.split(",") if a)
    if not arms or any(a not in ("ocbf", "sumo") for a in arms):
        raise UserError(f"--arms {args.arms!r}: allowed are ocbf, sumo, or both (ocbf,sumo)")
    out = Path(args.out)
    path = write_suite(out, m, window_s=args.window, drain_s=args.drain,
                       cz_length_m=args.cz_length,
                       shares=_numbers(args.shares, "shares", float),
                       seeds=_numbers(args.seeds, "seeds", int),
                       junctions=[",".join(junctions)] if args.whole_map else junctions,
                       arms=arms, fixed=override_pairs(args.set))
    df = run_sweep(path, out, workers=args.workers,
                   progress=sys.stderr.isatty() and not args.no_progress)
    table = suite_table(df) + (zones_table(df, out) if args.whole_map else "")
    (out / "suite.md").write_text(table)
    print(table, end="")
    return 0
