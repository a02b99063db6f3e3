"""Demand: a seeded generator of explicit vehicles, written once to a SUMO route file.

Both arms (OCBF and SUMO's default) read the same file, so they see identical traffic:
the same vehicles with the same departure times, lanes, positions (the CZ entry) and speeds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from xml.sax.saxutils import quoteattr

import numpy as np
import pandas as pd
from numba import njit

from ocbf_traffic.atomic import write_text_atomic
from ocbf_traffic.errors import UserError
from ocbf_traffic.scenario.config import Scenario
from ocbf_traffic.sim.geometry import Geometry

VTYPE = "cav"
#: The SUMO vehicle type of the human-driven vehicles (and of every vehicle in the SUMO arm).
HDV_VTYPE = "hdv"


def vehicle_classes(sc: Scenario, n: int) -> np.ndarray:
    """Per vehicle of the demand table (in its order): True for a CAV. One uniform draw per
    vehicle from the seed (a stream of its own, so the traffic is the same at every share);
    a vehicle is a CAV where its draw is below ``demand.cav_share``, so a higher share only
    turns HDVs into CAVs."""
    share = sc.demand.cav_share
    if share >= 1.0:
        return np.ones(n, dtype=bool)
    draws = np.random.default_rng([sc.seed, 0xCAF]).random(n)
    return draws < share


@dataclass(frozen=True)
class DemandTable:
    """The vehicles of one run, sorted by departure; one row per vehicle."""

    #: veh_id, path, depart_s, poisson_s, depart_lane, depart_pos_m, depart_speed_mps;
    #: from a route file (``source == "routes"``): veh_id, path ("": found when the vehicle
    #: reaches the CZ), depart_s, route (edge ids) and the depart attributes as written
    vehicles: pd.DataFrame
    shifted: int            # arrivals delayed to keep the entry headway
    source: str = "flows"   # "flows" (generated at the CZ entries) or "routes"

    def __len__(self) -> int:
        return len(self.vehicles)


def _lane_index(lane_id: str) -> int:
    return int(lane_id.rsplit("_", 1)[1])


@njit(cache=True)
def entry_gap(v_leader, v_new, phi, delta, k, u_min, buffer_m):
    """Smallest front-to-front gap that puts a new CAV inside the rear-end safe set at entry.

    The safe distance ``phi*v_new + delta``, plus what it takes for the rear-end CBF to stay
    feasible with maximal braking when the new CAV is faster (``phi*u <= v_l - v + k*b``
    needs ``b >= (v - v_l + phi*u_min)/k``), plus ``buffer_m``. The generator spaces the
    departures with it; the OCBF arm's admission check holds a CAV back until it holds.
    """
    closing = max(0.0, (v_new - v_leader + phi * u_min) / k)
    return phi * v_new + delta + buffer_m + closing


def entry_headway_s(v_leader: float, v_new: float, sc: Scenario) -> float:
    """Entry headway giving :func:`entry_gap` (plus the buffer) with the leader at its
    entry speed (the generator's prediction; the OCBF arm's admission checks the real gap)."""
    o = sc.ocbf
    # one number for the whole road (a u_min profile: its weakest braking, the gap that is
    # safe wherever the pair ends up)
    return entry_gap(float(v_leader), float(v_new), float(o.phi), float(o.delta), float(o.k),
                     float(sc.vehicle.u_min_weakest), float(sc.demand.entry_buffer_m)) / v_leader


def path_flows(sc: Scenario, geometry: Geometry) -> dict[str, float]:
    """``demand.flows`` by path (veh/h); the key ``"*"`` gives every path not named."""
    flows = dict(sc.demand.flows)
    unknown = sorted(set(flows) - set(geometry.paths) - {"*"})
    if unknown:
        raise UserError(f"scenario {sc.name!r}: demand.flows.{unknown[0]} names no path of network "
                        f"{sc.network!r}; paths: {', '.join(sorted(geometry.paths))}")
    every = flows.pop("*", None)
    if every is not None:
        flows = {p: flows.get(p, every) for p in geometry.paths}
    return flows


def generate(sc: Scenario, geometry: Geometry) -> DemandTable:
    """Poisson arrivals per path, entry speeds uniform, headways kept per entry lane."""
    flows = path_flows(sc, geometry)
    rng = np.random.default_rng(sc.seed)
    d = sc.demand
    # Departures until demand.end_s (0: the run's end). The draws depend on this horizon
    # only: a run that goes on past it (the drain) has the same vehicles as one that ends
    # there.
    horizon = min(d.end_s or sc.duration, sc.duration)
    rows: list[tuple[str, float, float]] = []  # (path, time, speed)
    for path in sorted(flows):  # sorted: the draw order must not depend on dict order
        rate = flows[path] * d.scale / 3600.0
        if rate <= 0:
            continue
        # Enough draws to cover the horizon with overwhelming probability, then cut.
        n = int(rate * horizon + 10 * math.sqrt(rate * horizon + 1) + 10)
        times = np.cumsum(rng.exponential(1.0 / rate, size=n))
        times = times[times < horizon]
        speeds = rng.uniform(d.speed_min_mps, d.speed_max_mps, size=len(times))
        rows.extend(zip([path] * len(times), times.tolist(), speeds.tolist(), strict=True))

    by_lane: dict[str, list[tuple[str, float, float]]] = {}
    for row in rows:
        by_lane.setdefault(geometry.paths[row[0]].entry_lane, []).append(row)

    out = []
    shifted = 0
    dt = sc.dt
    for lane in sorted(by_lane):
        prev_t, prev_v = -math.inf, 0.0
        for path, t, v in sorted(by_lane[lane], key=lambda r: (r[1], r[0])):
            earliest = prev_t + entry_headway_s(prev_v, v, sc) if prev_v > 0 else -math.inf
            t_dep = max(t, earliest)
            # Departures on the step grid, strictly after t = 0 so SUMO inserts them.
            t_dep = max(1, math.ceil(t_dep / dt - 1e-9)) * dt
            if t_dep > t + dt:
                shifted += 1
            if t_dep >= horizon:
                continue
            out.append((path, round(t_dep, 6), t, v))
            prev_t, prev_v = t_dep, v

    df = pd.DataFrame(out, columns=["path", "depart_s", "poisson_s", "depart_speed_mps"])
    df = df.sort_values(["depart_s", "path"], kind="stable").reset_index(drop=True)
    counters: dict[str, int] = {}
    ids = []
    for p in df["path"]:
        counters[p] = counters.get(p, 0) + 1
        ids.append(f"{p}.{counters[p] - 1}")
    df.insert(0, "veh_id", ids)
    df["depart_lane"] = [_lane_index(geometry.paths[p].entry_lane) for p in df["path"]]
    df["depart_pos_m"] = [geometry.paths[p].entry_pos_m for p in df["path"]]
    df["depart_speed_mps"] = df["depart_speed_mps"].round(3)
    return DemandTable(df, shifted)


def from_routes(sc: Scenario, net_file: Path) -> DemandTable:
    """The vehicles of the scenario's route file (:func:`ocbf_traffic.scenario.routes.expand`)."""
    from ocbf_traffic.scenario.routes import expand

    df = expand(sc, net_file)
    df.insert(1, "path", "")
    df["poisson_s"] = df["depart_s"]
    df["depart_speed_mps"] = np.nan
    return DemandTable(df, 0, "routes")


def demand_of(sc: Scenario, geometry: Geometry) -> DemandTable:
    """The scenario's demand: its route file, or Poisson arrivals per path."""
    return from_routes(sc, geometry.net_file) if sc.demand.routes else generate(sc, geometry)


def explicit(geometry: Geometry, vehicles: list[tuple[str, float, float]]) -> DemandTable:
    """A demand of explicit vehicles: (path, departure time s, entry speed m/s) each."""
    for path, t, v in vehicles:
        if path not in geometry.paths:
            raise UserError(f"explicit demand: path {path!r} is not one of "
                            f"{', '.join(sorted(geometry.paths))}")
        if t <= 0 or v <= 0:
            raise UserError(f"explicit demand: departure {t!r} s and speed {v!r} m/s must be > 0")
    df = pd.DataFrame(sorted(vehicles, key=lambda r: r[1]),
                      columns=["path", "depart_s", "depart_speed_mps"])
    df.insert(0, "veh_id", [f"{p}.{i}" for i, p in enumerate(df["path"])])
    df["poisson_s"] = df["depart_s"]
    df["depart_lane"] = [_lane_index(geometry.paths[p].entry_lane) for p in df["path"]]
    df["depart_pos_m"] = [geometry.paths[p].entry_pos_m for p in df["path"]]
    return DemandTable(df, 0)


def _arrival_lanes(geometry: Geometry) -> dict[str, str]:
    """``arrivalLane`` attributes for the paths that share their entry lane and edges with
    another (a lane with two connections into the same edge): SUMO then takes the
    connection to the path's exit lane (its strategic lane choice aims at the arrival
    lane), so a generated vehicle drives the lanes of its path."""
    groups: dict[tuple, list[str]] = {}
    for name, p in geometry.paths.items():
        groups.setdefault((p.entry_lane, p.route_edges), []).append(name)
    return {n: f' arrivalLane="{_lane_index(geometry.paths[n].exit_lane)}"'
            for names in groups.values() if len(names) > 1 for n in names}


def write_routes(sc: Scenario, geometry: Geometry, demand: DemandTable, path: Path,
                 is_cav: np.ndarray | None = None) -> Path:
    """Write the route file (vehicle types, one route per path, explicit vehicles)
    atomically. ``is_cav`` per vehicle (default all): the others get the HDV type; the SUMO
    arm passes all False (its drivers are all human)."""
    veh = sc.vehicle
    h = sc.hdv
    kind = (np.ones(len(demand), dtype=bool) if is_cav is None else np.asarray(is_cav))
    types = [VTYPE if k else HDV_VTYPE for k in kind]
    u_brake = veh.u_min_weakest
    lines = ['<?xml version="1.0" encoding="UTF-8"?>',
             "<!-- generated by ocbf-traffic from scenario "
             f"{sc.name}, seed {sc.seed}; both arms get these vehicles (types: who drives) -->",
             "<routes>",
             # speedDev 0: the lanes' speed limit (= v_max) is every vehicle's desired speed,
             # in both arms. decel = -u_min so Krauss brakes within the CAVs' limit (a vType
             # has one decel: a u_min profile gives its weakest braking, within every
             # stretch's limit).
             f'    <vType id="{VTYPE}" length="{veh.length_m:g}" minGap="{veh.min_gap_m:g}" '
             f'accel="{veh.u_max:g}" decel="{-u_brake:g}" '
             f'emergencyDecel="{max(9.0, -u_brake):g}" maxSpeed="{veh.v_max:g}" '
             f'sigma="{veh.sigma:g}" tau="{veh.tau_s:g}" speedFactor="1" speedDev="0" '
             'carFollowModel="Krauss" laneChangeModel="LC2013"/>',
             # The human drivers: SUMO's, with the same length and limits.
             f'    <vType id="{HDV_VTYPE}" length="{veh.length_m:g}" '
             f'minGap="{veh.min_gap_m:g}" accel="{veh.u_max:g}" decel="{-u_brake:g}" '
             f'emergencyDecel="{max(9.0, -u_brake):g}" maxSpeed="{veh.v_max:g}" '
             f'sigma="{h.sigma:g}" tau="{h.tau_s:g}" speedFactor="1" '
             f'speedDev="{h.speed_factor_dev:g}" carFollowModel="{h.model}" '
             'laneChangeModel="LC2013"/>']
    for name in sorted(geometry.paths):
        edges = " ".join(geometry.paths[name].route_edges)
        lines.append(f"    <route id={quoteattr(name)} edges={quoteattr(edges)}/>")
    if demand.source == "routes":
        from ocbf_traffic.scenario.routes import DEPART_ATTRS

        for r, typ in zip(demand.vehicles.itertuples(index=False), types, strict=True):
            attrs = "".join(f" {a}={quoteattr(getattr(r, a))}" for a in DEPART_ATTRS
                            if getattr(r, a))
            lines.append(f'    <vehicle id={quoteattr(r.veh_id)} type="{typ}" '
                         f'depart="{r.depart_s:.2f}"{attrs}>')
            lines.append(f'        <route edges={quoteattr(" ".join(r.route))}/>')
            lines.append("    </vehicle>")
        lines.append("</routes>")
        write_text_atomic("\n".join(lines) + "\n", path)
        return path
    arrival = _arrival_lanes(geometry)
    for r, typ in zip(demand.vehicles.itertuples(index=False), types, strict=True):
        lines.append(
            f'    <vehicle id={quoteattr(r.veh_id)} type="{typ}" route={quoteattr(r.path)} '
            f'depart="{r.depart_s:.2f}" departLane="{r.depart_lane}" '
            f'departPos="{r.depart_pos_m:.3f}" departSpeed="{r.depart_speed_mps:.3f}"'
            f'{arrival.get(r.path, "")}/>')
    lines.append("</routes>")
    write_text_atomic("\n".join(lines) + "\n", path)
    return path
