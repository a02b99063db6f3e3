"""A run's outputs read back, and two runs compared value for value.

:func:`read_run` gives the DataFrames a researcher works with; :func:`diff_runs` answers
"did these two runs give the same results?" (a rerun, another machine, a code change), to
the last bit or within a tolerance, column by column.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from ocbf_traffic.errors import UserError
from ocbf_traffic.scenario.config import Scenario, scenario_from_dict

#: The Parquet tables of a run folder, in the order :func:`diff_runs` reports them.
TABLES = ("steps", "vehicles", "summary", "collisions", "zones", "conflicts", "trips")
#: The tables a run writes only when configured to (``conflicts``: ``ssm.enabled``) or on a
#: route file (``trips``: every scheduled vehicle's trip, sim/tripinfo.py), and those that
#: runs before them did not write (``zones``).
OPTIONAL_TABLES = ("zones", "conflicts", "trips")

#: Columns that measure the machine, not the traffic (left out of comparisons).
TIMING_COLUMNS = ("wall_time_s", "vehicle_steps_per_s")


@dataclass(frozen=True)
class RunResult:
    """The outputs of one run (docs/outputs.md has every column)."""

    path: Path
    steps: pd.DataFrame       #: one row per vehicle and step inside the CZ
    vehicles: pd.DataFrame    #: one row per vehicle that entered the CZ
    summary: pd.Series        #: the run's figures
    collisions: pd.DataFrame  #: SUMO's collision records
    meta: dict[str, Any]      #: run.json: status, resolved configuration, seed, versions
    #: SUMO's SSM conflicts (``ssm.enabled``; empty without the device)
    conflicts: pd.DataFrame = field(default_factory=pd.DataFrame)
    #: every scheduled vehicle's trip over the whole map (a route file's runs; else empty)
    trips: pd.DataFrame = field(default_factory=pd.DataFrame)
    #: one row per zone of the CZ (empty for a run folder written before zones)
    zones: pd.DataFrame = field(default_factory=pd.DataFrame)

    @property
    def config(self) -> dict[str, Any]:
        """The fully resolved scenario configuration the run used."""
        return self.meta.get("config", {})

    def scenario(self) -> Scenario:
        """The run's :class:`Scenario`, rebuilt (and validated) from its configuration."""
        cfg = dict(self.config)
        if not cfg:
            raise UserError(f"{str(self.path / 'run.json')!r} holds no configuration")
        name = cfg.pop("name", self.path.name)
        return scenario_from_dict(cfg, name, str(self.path / "run.json"))


def _folder(path: str | Path) -> Path:
    path = Path(path)
    if not path.is_dir():
        raise UserError(f"run folder {str(path)!r} does not exist")
    return path


def _read(path: Path, name: str) -> pd.DataFrame:
    f = path / f"{name}.parquet"
    if not f.is_file() and name in OPTIONAL_TABLES:
        return pd.DataFrame()
    if not f.is_file():
        raise UserError(f"{str(path)!r} is not a complete run folder: {f.name} is missing")
    return pd.read_parquet(f)


def read_run(path: str | Path) -> RunResult:
    """Read the run folder ``path`` (what ``ocbf-traffic run --out`` or
    :func:`ocbf_traffic.run` wrote)."""
    path = _folder(path)
    meta_file = path / "run.json"
    meta = json.loads(meta_file.read_text()) if meta_file.is_file() else {}
    summary = _read(path, "summary")
    return RunResult(path, _read(path, "steps"), _read(path, "vehicles"),
                     summary.iloc[0] if len(summary) else pd.Series(dtype=object),
                     _read(path, "collisions"), meta, _read(path, "conflicts"),
                     _read(path, "trips"), _read(path, "zones"))


def _text(s: pd.Series) -> np.ndarray:
    return s.astype(str).where(s.notna(), "\0missing").to_numpy(dtype=object)


def diff_runs(a: str | Path, b: str | Path, *, rtol: float = 0.0,
              atol: float = 0.0) -> pd.DataFrame:
    """Compare every table and column of two run folders (timing columns left out).

    One row per (table, column) that differs: ``max_abs`` (largest absolute difference of
    a numeric column, NaN in the same places counted equal), ``differing`` (how many
    values differ beyond ``atol + rtol * |b|``), or a ``note`` when the shapes, the column
    sets or non-numeric values differ. An empty frame: the runs are equal (to the last bit
    with the default tolerances).
    """
    a, b = _folder(a), _folder(b)
    rows: list[dict[str, Any]] = []
    for name in TABLES:
        if name in OPTIONAL_TABLES:
            here = [(p / f"{name}.parquet").is_file() for p in (a, b)]
            if not any(here):
                continue
            if not all(here):
                rows.append({"table": name, "column": "", "note": "table in one run only"})
                continue
        x, y = _read(a, name), _read(b, name)
        x = x.drop(columns=[c for c in TIMING_COLUMNS if c in x])
        y = y.drop(columns=[c for c in TIMING_COLUMNS if c in y])
        if set(x.columns) != set(y.columns):
            only = sorted(set(x.columns) ^ set(y.columns))
            rows.append({"table": name, "column": ", ".join(only),
                         "note": "columns in one run only"})
        if len(x) != len(y):
            rows.append({"table": name, "column": "", "note": f"{len(x)} rows vs {len(y)}"})
            continue
        for col in [c for c in x.columns if c in y.columns]:
            u, v = x[col].to_numpy(), y[col].to_numpy()
            if u.dtype.kind in "fiub" and v.dtype.kind in "fiub":
                u, v = u.astype(float), v.astype(float)
                both_nan = np.isnan(u) & np.isnan(v)
                with np.errstate(invalid="ignore"):
                    d = np.where(both_nan, 0.0, np.abs(u - v))
                d = np.where(np.isnan(d), math.inf, d)  # NaN on one side only
                bad = d > atol + rtol * np.abs(np.nan_to_num(v))
                if bad.any():
                    rows.append({"table": name, "column": col, "max_abs": float(d.max()),
                                 "differing": int(bad.sum())})
            else:
                # as text, a missing value as one marker (pd.NA compares to nothing)
                bad = _text(x[col]) != _text(y[col])
                if bad.any():
                    rows.append({"table": name, "column": col, "differing": int(bad.sum()),
                                 "note": "values differ"})
    return pd.DataFrame(rows, columns=["table", "column", "max_abs", "differing", "note"])
