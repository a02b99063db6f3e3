"""Recording: per-step, per-vehicle and per-run traffic statistics as Parquet.

``steps.parquet`` is streamed in row groups so that memory stays bounded on long runs;
every file is written under a temporary name and renamed once complete, so a reader never
sees a half-written file. Margins use the same definitions for both arms (module
:mod:`ocbf_traffic.traffic`).
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from ocbf_traffic.config import Scenario
from ocbf_traffic.traffic import (
    PathTable,
    conflict_predecessors,
    lateral_margin,
    rear_end_margin,
    shared_cp_rows,
    shared_leaders,
)

#: Rows buffered before a row group is written (about 2 MB of columns).
ROW_GROUP_ROWS = 50_000


def _atomic_parquet(df: pd.DataFrame | pa.Table, path: Path) -> None:
    table = df if isinstance(df, pa.Table) else pa.Table.from_pandas(df, preserve_index=False)
    tmp = path.with_name(path.name + ".tmp")
    pq.write_table(table, tmp)
    os.replace(tmp, path)


def write_json_atomic(data: Mapping[str, Any], path: Path) -> None:
    """Write JSON under a temporary name, then rename."""
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(data, indent=2, sort_keys=False, default=str) + "\n")
    os.replace(tmp, path)


class StepWriter:
    """Stream of ``steps.parquet`` row groups; ``close`` renames it into place.

    String columns are dictionary-encoded with fixed dictionaries (vehicle ids, paths,
    lanes): the hot loop hands over integer codes only.
    """

    def __init__(self, path: Path, schema: pa.Schema, dictionaries: Mapping[str, list[str]]):
        self.path = path
        self.tmp = path.with_name(path.name + ".part")
        self.schema = schema
        self.dictionaries = {k: pa.array(v, type=pa.string()) for k, v in dictionaries.items()}
        self._writer = pq.ParquetWriter(self.tmp, schema)
        self._chunks: dict[str, list[np.ndarray]] = {f.name: [] for f in schema}
        self._rows = 0
        self.total_rows = 0

    def append(self, columns: Mapping[str, np.ndarray]) -> None:
        n = len(next(iter(columns.values())))
        if n == 0:
            return
        for name, chunk in self._chunks.items():
            chunk.append(columns[name])
        self._rows += n
        self.total_rows += n
        if self._rows >= ROW_GROUP_ROWS:
            self.flush()

    def flush(self) -> None:
        """Write the buffered rows as one row group."""
        if not self._rows:
            return
        arrays = []
        for field in self.schema:
            data = np.concatenate(self._chunks[field.name])
            if pa.types.is_dictionary(field.type):
                arrays.append(pa.DictionaryArray.from_arrays(
                    pa.array(data, type=field.type.index_type), self.dictionaries[field.name]))
            else:
                arrays.append(pa.array(data, type=field.type))
            self._chunks[field.name] = []
        self._writer.write_table(pa.Table.from_arrays(arrays, schema=self.schema))
        self._rows = 0

    def close(self) -> None:
        """Flush, close and rename the file into place (readable even after an interrupt)."""
        self.flush()
        self._writer.close()
        os.replace(self.tmp, self.path)


_DICT = pa.dictionary(pa.int32(), pa.string())


class Recorder:
    """Measures and records one run, both arms alike.

    Fed once per step with the state in path coordinates (positions in the step's arrays,
    vehicle indices into the demand table), it keeps per-vehicle accumulators and streams
    per-step rows for the vehicles inside the CZ.
    """

    def __init__(self, out_dir: Path, sc: Scenario, table: PathTable, demand: pd.DataFrame,
                 extra_step_columns: Mapping[str, str] | None = None):
        self.out = out_dir
        self.sc = sc
        self.table = table
        self.demand = demand
        n = len(demand)
        self.veh_path = np.array([table.code[p] for p in demand["path"]], dtype=np.int64)
        lanes = sorted(table.lane_code, key=table.lane_code.get) + ["(off path)"]
        self.extra = dict(extra_step_columns or {})
        fields = [
            pa.field("time_s", pa.float64()),
            pa.field("veh_id", _DICT),
            pa.field("path", _DICT),
            pa.field("lane", _DICT),
            pa.field("x_m", pa.float64()),
            pa.field("speed_mps", pa.float64()),
            pa.field("accel_mps2", pa.float64()),
            pa.field("fuel_mg_s", pa.float64()),
            pa.field("rear_end_margin_m", pa.float64()),
            pa.field("lateral_margin_m", pa.float64()),
        ] + [pa.field(k, pa.from_numpy_dtype(np.dtype(t))) for k, t in self.extra.items()]
        self.steps = StepWriter(out_dir / "steps.parquet", pa.schema(fields), {
            "veh_id": list(demand["veh_id"]), "path": list(table.names), "lane": lanes})

        # Per-vehicle accumulators, indexed like the demand table.
        self.entry_t = np.full(n, np.nan)
        self.entry_v = np.full(n, np.nan)
        self.exit_t = np.full(n, np.nan)
        self.energy = np.zeros(n)
        self.fuel = np.zeros(n)
        self.min_re = np.full(n, np.inf)
        self.min_lat = np.full(n, np.inf)
        self.min_lat_x = np.full(n, np.nan)
        self.lat_cp = np.full(n, np.inf)
        self.prev_t = np.full(n, np.nan)
        self.prev_x = np.full(n, np.nan)
        self.prev_v = np.full(n, np.nan)
        self.prev_d = np.full((n, table.max_cps), np.nan)
        self.prev_b = np.full((n, table.max_cps), np.nan)
        self.vehicle_steps = 0
        self.collisions: list[dict[str, Any]] = []

    def record(self, t: float, veh: np.ndarray, lane: np.ndarray, x: np.ndarray,
               v: np.ndarray, a: np.ndarray,
               fuel: np.ndarray | Callable[[np.ndarray], np.ndarray], arrived: np.ndarray,
               collisions: list[dict[str, Any]],
               extra: Mapping[str, np.ndarray] | None = None) -> None:
        """Record one step. Arrays are aligned (one entry per vehicle in the network).

        ``fuel`` may be a function of positions in the arrays returning their fuel (mg/s):
        then only the vehicles that need it are read from SUMO.
        """
        sc, tb, dt = self.sc, self.table, self.sc.dt
        o = sc.ocbf
        path = self.veh_path[veh]
        exit_m = tb.exit_m[path]
        known = np.isfinite(x)
        in_cz = known & (x >= -1e-6) & (x <= exit_m)

        new = in_cz & np.isnan(self.entry_t[veh])
        self.entry_t[veh[new]] = t
        self.entry_v[veh[new]] = v[new]

        # Integrals over the step that just ended, for vehicles in the CZ at its start.
        px = self.prev_x[veh]
        was_in = np.isfinite(px) & (px < exit_m)
        crossed = was_in & (x >= exit_m)
        frac = np.ones(len(veh))
        frac[crossed] = (exit_m[crossed] - px[crossed]) / np.maximum(x[crossed] - px[crossed],
                                                                     1e-12)
        w = np.where(was_in, frac, 0.0) * dt
        if callable(fuel):  # read on demand: only vehicles whose fuel is integrated or written
            need = np.flatnonzero(was_in | in_cz)
            fuel_all = np.zeros(len(veh))  # 0 * w = 0 where not read, as before
            fuel_all[need] = fuel(need)
            fuel = fuel_all
        np.add.at(self.energy, veh, 0.5 * a * a * w)
        np.add.at(self.fuel, veh, fuel * w)
        self.exit_t[veh[crossed]] = t - dt + frac[crossed] * dt

        # Vehicles that left the network during the step without being seen past the exit.
        if len(arrived):
            gone = arrived[np.isnan(self.exit_t[arrived]) & np.isfinite(self.prev_x[arrived])]
            if len(gone):
                pv = np.maximum(self.prev_v[gone], 1e-3)
                rem = (tb.exit_m[self.veh_path[gone]] - self.prev_x[gone]) / pv
                self.exit_t[gone] = self.prev_t[gone] + np.clip(rem, 0.0, dt)

        # Margins for the vehicles in the CZ.
        cz = np.flatnonzero(in_cz)
        # Reuses the coordinator's relations of this step when it saw the same state.
        leader, gap = shared_leaders(tb, path, lane, x - tb.offsets[path, lane], x, cz)
        b_re = rear_end_margin(gap, v[cz], o.phi, o.delta)
        rows = shared_cp_rows(tb, path, x, np.flatnonzero(known))
        pred = conflict_predecessors(rows, rows.d)
        b_lat = lateral_margin(rows, pred, x, v, o.phi, o.delta, o.scale_delta)
        rveh = veh[rows.veh]
        # At the CP: interpolate the margin to the instant the vehicle reaches it.
        pd_, pb = self.prev_d[rveh, rows.slot], self.prev_b[rveh, rows.slot]
        reach = (pd_ > 0) & (rows.d <= 0) & np.isfinite(pb) & np.isfinite(b_lat)
        if reach.any():
            s = pd_[reach] / (pd_[reach] - rows.d[reach])
            b_star = pb[reach] + s * (b_lat[reach] - pb[reach])
            np.minimum.at(self.lat_cp, rveh[reach], b_star)
        self.prev_d[rveh, rows.slot] = rows.d
        self.prev_b[rveh, rows.slot] = b_lat
        # Whole-CZ lateral margin: the smallest over the CPs not yet reached.
        active = (rows.d > 0) & in_cz[rows.veh] & np.isfinite(b_lat)
        lat_veh = np.full(len(veh), np.inf)
        np.minimum.at(lat_veh, rows.veh[active], b_lat[active])
        lat_cz = lat_veh[cz]

        vc = veh[cz]
        re_ok = np.isfinite(b_re)
        better = re_ok & (b_re < self.min_re[vc])
        self.min_re[vc[better]] = b_re[better]
        better = lat_cz < self.min_lat[vc]
        self.min_lat[vc[better]] = lat_cz[better]
        self.min_lat_x[vc[better]] = x[cz][better]

        cols = {
            "time_s": np.full(len(cz), t),
            "veh_id": vc,
            "path": path[cz],
            "lane": lane[cz],
            "x_m": x[cz],
            "speed_mps": v[cz],
            "accel_mps2": a[cz],
            "fuel_mg_s": fuel[cz],
            "rear_end_margin_m": b_re,
            "lateral_margin_m": np.where(np.isfinite(lat_cz), lat_cz, np.nan),
        }
        for k in self.extra:
            cols[k] = extra[k][cz] if extra is not None else np.full(len(cz), np.nan)
        self.steps.append(cols)
        self.vehicle_steps += len(cz)

        self.prev_t[veh] = t
        self.prev_x[veh] = x
        self.prev_v[veh] = v
        for c in collisions:
            self.collisions.append({"time_s": t, **c})

    # -- results -----------------------------------------------------------------------------
    def vehicles_frame(self, extra: Mapping[str, np.ndarray] | None = None) -> pd.DataFrame:
        """One row per vehicle that entered the CZ."""
        entered = np.flatnonzero(np.isfinite(self.entry_t))
        d = self.demand.iloc[entered]

        def fin(a: np.ndarray) -> np.ndarray:
            a = a[entered]
            return np.where(np.isfinite(a), a, np.nan)

        df = pd.DataFrame({
            "veh_id": d["veh_id"].to_numpy(),
            "path": d["path"].to_numpy(),
            "scheduled_depart_s": d["depart_s"].to_numpy(),
            "entry_time_s": self.entry_t[entered],
            # SUMO places a vehicle at its depart position one step after its depart time.
            "entry_delay_s": self.entry_t[entered] - d["depart_s"].to_numpy() - self.sc.dt,
            "entry_speed_mps": self.entry_v[entered],
            "exit_time_s": self.exit_t[entered],
            "travel_time_s": self.exit_t[entered] - self.entry_t[entered],
            "energy": self.energy[entered],
            "fuel_mg": self.fuel[entered],
            "min_rear_end_margin_m": fin(self.min_re),
            "min_lateral_margin_m": fin(self.min_lat),
            "min_lateral_margin_x_m": self.min_lat_x[entered],
            "lateral_margin_at_cp_m": fin(self.lat_cp),
        })
        for k, arr in (extra or {}).items():
            df[k] = arr[entered]
        return df

    def finish(self, status: str, wall_time_s: float, vehicles_extra=None,
               summary_extra: Mapping[str, Any] | None = None) -> dict[str, Any]:
        """Close the step stream, write vehicles/summary/collisions; return the summary row."""
        self.steps.close()
        veh = self.vehicles_frame(vehicles_extra)
        _atomic_parquet(veh, self.out / "vehicles.parquet")
        coll = pd.DataFrame(self.collisions, columns=[
            "time_s", "collider", "victim", "type", "lane", "pos_m", "collider_speed_mps",
            "victim_speed_mps"])
        _atomic_parquet(coll, self.out / "collisions.parquet")
        done = veh[np.isfinite(veh["exit_time_s"])]
        sc = self.sc

        def mean(s: pd.Series) -> float:
            return float(s.mean()) if len(s) else float("nan")

        def nanmin(s: pd.Series) -> float:
            s = s.dropna()
            return float(s.min()) if len(s) else float("nan")

        summary = {
            "scenario": sc.name,
            "network": sc.network,
            "controller": sc.controller,
            "seed": sc.seed,
            "status": status,
            "duration_s": sc.duration,
            "vehicles_scheduled": len(self.demand),
            "vehicles_entered": len(veh),
            "vehicles_exited": len(done),
            "mean_travel_time_s": mean(done["travel_time_s"]),
            "mean_entry_delay_s": mean(veh["entry_delay_s"]),
            "mean_energy": mean(done["energy"]),
            "mean_fuel_mg": mean(done["fuel_mg"]),
            "throughput_veh_per_h": len(done) / sc.duration * 3600.0,
            "collisions": len(self.collisions),
            "min_rear_end_margin_m": nanmin(veh["min_rear_end_margin_m"]),
            "min_lateral_margin_m": nanmin(veh["min_lateral_margin_m"]),
            "min_lateral_margin_at_cp_m": nanmin(veh["lateral_margin_at_cp_m"]),
            "vehicle_steps": self.vehicle_steps,
            "wall_time_s": wall_time_s,
            "vehicle_steps_per_s": self.vehicle_steps / wall_time_s if wall_time_s else 0.0,
        }
        summary.update(summary_extra or {})
        _atomic_parquet(pd.DataFrame([summary]), self.out / "summary.parquet")
        return summary
