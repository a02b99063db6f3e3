"""A user's SUMO route file as the demand of both arms.

SUMO's own ``duarouter`` (from the eclipse-sumo wheel) expands the file once per run: trips
are routed, flows and route distributions become individual vehicles, ``demand.begin_s`` /
``demand.end_s`` pick the departures and ``demand.scale`` scales them (duarouter's
``--scale``). Its messages, such as an unknown edge, are SUMO's own. The expanded vehicles
are written into the run's route file with the scenario's vehicle type (every vehicle of
the OCBF arm is a CAV; both arms drive the same vehicle), keeping their ids, departure
times, routes and depart attributes as given.
"""

from __future__ import annotations

import os
import subprocess
import tempfile
import xml.etree.ElementTree as ET
from pathlib import Path

import pandas as pd

from ocbf_traffic.errors import UserError
from ocbf_traffic.scenario.config import Scenario

#: The departure attributes kept as written in the user's file.
DEPART_ATTRS = ("departLane", "departPos", "departSpeed", "arrivalLane", "arrivalPos",
                "arrivalSpeed")


def window(sc: Scenario) -> tuple[float, float]:
    """``(begin, end)`` of the departures taken (end: ``begin_s + duration`` for 0)."""
    d = sc.demand
    return float(d.begin_s), float(d.end_s or d.begin_s + sc.duration)


def duarouter_binary() -> Path:
    """The duarouter executable shipped in the ``eclipse-sumo`` package."""
    import sumo

    exe = Path(sumo.SUMO_HOME) / "bin" / "duarouter"
    if not exe.exists():
        raise UserError(f"duarouter not found at {exe}; install the 'eclipse-sumo' package")
    return exe


def expand(sc: Scenario, net_file: Path) -> pd.DataFrame:
    """The vehicles of ``demand.routes`` in the scenario's window, one row each, sorted by
    departure: ``veh_id``, ``depart_s``, ``route`` (a tuple of edge ids) and the depart
    attributes of :data:`DEPART_ATTRS` (``""`` where not given)."""
    import sumo

    begin, end = window(sc)
    src = Path(sc.demand.routes)
    with tempfile.TemporaryDirectory(prefix="ocbf-routes-") as tmp:
        out = Path(tmp) / "expanded.rou.xml"
        cmd = [str(duarouter_binary()), "-n", str(net_file), "-r", str(src), "-o", str(out),
               "--begin", f"{begin:g}", "--end", f"{end:g}", "--scale",
               f"{sc.demand.scale:g}", "--seed", str(sc.seed), "--no-step-log", "true",
               "--write-license", "false", "--no-warnings", "true"]
        env = dict(os.environ, SUMO_HOME=sumo.SUMO_HOME)
        proc = subprocess.run(cmd, env=env, capture_output=True, text=True, check=False)
        if proc.returncode != 0 or not out.exists():
            errors = [ln.strip() for ln in (proc.stderr + proc.stdout).splitlines()
                      if ln.startswith("Error")]
            first = errors[0] if errors else f"duarouter exit code {proc.returncode}"
            raise UserError(f"demand.routes = {str(src)!r}: {first}")
        rows = _vehicles(out)
    df = pd.DataFrame(rows, columns=["veh_id", "depart_s", "route", *DEPART_ATTRS])
    df = df[(df["depart_s"] >= begin) & (df["depart_s"] < end)]
    if df.empty:
        raise UserError(f"demand.routes = {str(src)!r}: no vehicle departs in "
                        f"[{begin:g}, {end:g}) s")
    return df.sort_values(["depart_s"], kind="stable").reset_index(drop=True)


def _vehicles(path: Path) -> list[tuple]:
    """(id, depart, route edges, depart attributes) of every vehicle duarouter wrote."""
    named: dict[str, tuple[str, ...]] = {}
    rows = []
    for _ev, el in ET.iterparse(path, events=("end",)):
        if el.tag == "route" and el.get("id"):
            named[el.get("id")] = tuple(el.get("edges", "").split())
        elif el.tag == "vehicle":
            inline = el.find("route")
            if inline is not None:
                edges = tuple(inline.get("edges", "").split())
            else:
                edges = named.get(el.get("route", ""), ())
            depart = el.get("depart", "0")
            try:
                t = float(depart)
            except ValueError:  # "triggered" and the like: not a timed departure
                continue
            rows.append((el.get("id"), t, edges, *(el.get(a, "") for a in DEPART_ATTRS)))
            el.clear()
    return rows
