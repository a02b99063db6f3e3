"""A study's runs as one Parquet dataset per table, with the run's keys in every row.

``compare``, ``sweep`` and ``suite`` keep each run in its own folder (``OUT/runs/<name>/``,
what ``read_run``, ``diff`` and resume work on) and publish, for every table of a run
(:data:`~ocbf_traffic.study.results.TABLES`), one file of a dataset folder per table::

    OUT/steps/<name>.parquet      OUT/vehicles/<name>.parquet
    OUT/summary/<name>.parquet    OUT/collisions/<name>.parquet

Rules, each what a reader of the whole folder relies on:

- **Keys in every row.** Each file starts with the study's key columns: ``run_id`` (the
  hash of the run's resolved configuration), ``controller``, ``seed`` and every swept key
  under its dotted name (``demand.scale``), with the resolved configuration's value
  (``1`` and ``1.0`` in a sweep file are one type). Parquet dictionary-encodes these
  constant columns, so they cost a few bytes per row group. A table's own column of the
  same name (the summary's ``controller`` and ``seed``) gives way to the key.
- **One schema per table across the study.** Every file of a folder has the same columns
  in the same order and types: the union over the study's runs, keys first, a column that
  one run does not record (the SUMO arm has no ``qp_status``) null in its rows. So
  ``pd.read_parquet(OUT / "steps")``, ``pyarrow.dataset.dataset(OUT / "steps")`` and
  DuckDB's ``read_parquet('OUT/steps/*.parquet')`` read the same frame whatever file
  comes first.
- **Completed runs only.** A folder holds exactly the study's completed runs: a failed run
  has no file, a file whose run is no longer part of the study is removed, and a file is
  rewritten only when its run's table or the study's schema changed (``_manifest.json``,
  which the readers skip, as they skip the hidden files that atomic writes leave).
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

from ocbf_traffic.atomic import write_json_atomic, write_parquet_atomic
from ocbf_traffic.study.results import TABLES

MANIFEST = "_manifest.json"


@dataclass(frozen=True)
class StudyRun:
    """A completed run of a study: its folder's name, the folder, its key values."""

    name: str
    folder: Path
    keys: Mapping[str, Any]


def config_value(config: Mapping[str, Any], key: str) -> Any:
    """The value of a dotted key (``demand.scale``) in a resolved configuration, or None."""
    node: Any = config
    for part in key.split("."):
        if not isinstance(node, Mapping) or part not in node:
            return None
        node = node[part]
    return node


def run_keys(run_id: str, config: Mapping[str, Any], swept: Sequence[str],
             labels: Mapping[str, Any]) -> dict[str, Any]:
    """A run's key columns: run_id, controller, seed, then the swept keys (the configuration's
    value where the key names one, else the label's)."""
    keys: dict[str, Any] = {"run_id": run_id, "controller": config.get("controller"),
                            "seed": config.get("seed")}
    for k in swept:
        if k not in keys:
            v = config_value(config, k)
            keys[k] = labels.get(k) if v is None or isinstance(v, Mapping) else v
    return keys


def _key_fields(runs: Sequence[StudyRun]) -> list[pa.Field]:
    names = list(dict.fromkeys(k for r in runs for k in r.keys))
    fields = []
    for k in names:
        values = [r.keys.get(k) for r in runs]
        if any(isinstance(v, (list, tuple, dict)) for v in values):
            values = [json.dumps(v) for v in values]  # a list-valued key, as its TOML/JSON text
        typ = pa.array(values).type
        fields.append(pa.field(k, pa.string() if pa.types.is_null(typ) else typ))
    return fields


def _table_schema(key_fields: list[pa.Field], files: Sequence[Path]) -> pa.Schema:
    keys = {f.name for f in key_fields}
    own = pa.unify_schemas([pq.read_schema(f).remove_metadata() for f in files],
                           promote_options="permissive")
    return pa.schema([*key_fields, *(f for f in own if f.name not in keys)])


def _with_schema(table: pa.Table, schema: pa.Schema, keys: Mapping[str, Any]) -> pa.Table:
    n = table.num_rows
    cols = []
    for f in schema:
        if f.name in keys:
            v = keys[f.name]
            v = json.dumps(v) if isinstance(v, (list, tuple, dict)) else v
            cols.append(pa.array([v] * n, f.type))
        elif f.name in table.column_names:
            cols.append(table[f.name].cast(f.type))
        else:
            cols.append(pa.nulls(n, f.type))
    return pa.Table.from_arrays(cols, schema=schema)


def _stamp(source: Path, schema: pa.Schema, keys: Mapping[str, Any]) -> str:
    st = source.stat()
    text = json.dumps([st.st_size, st.st_mtime_ns, schema.to_string(), dict(keys)],
                      default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def publish(out: Path, runs: Sequence[StudyRun]) -> None:
    """Make ``out/<table>/`` hold one file per run of ``runs`` (the study's completed runs)
    under one schema, as the module's rules say."""
    key_fields = _key_fields(runs)
    for table in TABLES:
        have = [r for r in runs if (r.folder / f"{table}.parquet").is_file()]
        folder = out / table
        if not have and not folder.exists():
            continue
        folder.mkdir(parents=True, exist_ok=True)
        try:
            manifest = json.loads((folder / MANIFEST).read_text())
        except (OSError, ValueError):
            manifest = {}
        schema = _table_schema(key_fields, [r.folder / f"{table}.parquet" for r in have]) \
            if have else None
        written: dict[str, str] = {}
        for r in have:
            source, target = r.folder / f"{table}.parquet", folder / f"{r.name}.parquet"
            stamp = _stamp(source, schema, r.keys)
            if manifest.get(r.name) != stamp or not target.is_file():
                write_parquet_atomic(_with_schema(pq.read_table(source), schema, r.keys),
                                     target)
            written[r.name] = stamp
        for f in folder.glob("*.parquet"):
            if f.stem not in written:
                f.unlink()
        write_json_atomic(written, folder / MANIFEST)
