"""A study's runs as one dataset per table (study/dataset.py), on run folders of real
Parquet files: the keys in every row, one schema per table, completed runs only."""

from __future__ import annotations

from pathlib import Path

import pandas as pd
import pyarrow.dataset as ds
import pyarrow.parquet as pq

from ocbf_traffic.study.dataset import StudyRun, config_value, publish, run_keys
from ocbf_traffic.study.results import TABLES


def run_folder(root: Path, name: str, steps: pd.DataFrame) -> Path:
    """A run folder with every table, ``steps`` as given."""
    d = root / "runs" / name
    d.mkdir(parents=True)
    steps.to_parquet(d / "steps.parquet")
    for t in TABLES:
        if t != "steps":
            pd.DataFrame({"n": [len(steps)], "controller": ["x"]}).to_parquet(d / f"{t}.parquet")
    return d


def two_arms(tmp_path: Path) -> list[StudyRun]:
    ocbf = run_folder(tmp_path, "a", pd.DataFrame({"t": [0.1, 0.2], "u": [0.5, -0.5]}))
    sumo = run_folder(tmp_path, "b", pd.DataFrame({"t": [0.1, 0.2, 0.3]}))
    cfg = {"controller": "ocbf", "seed": 1, "demand": {"scale": 1.0}}
    return [StudyRun("a", ocbf, run_keys("ra", cfg, ["demand.scale"], {"demand.scale": 1})),
            StudyRun("b", sumo, run_keys("rb", {**cfg, "controller": "sumo", "seed": 2,
                                                "demand": {"scale": 2.5}},
                                         ["demand.scale"], {"demand.scale": 2.5}))]


def test_keys_come_first_in_every_row_and_one_schema_spans_the_study(tmp_path: Path) -> None:
    runs = two_arms(tmp_path)
    # the SUMO arm's file is read first: its missing column must not drop the other's
    publish(tmp_path, runs[::-1])
    df = pd.read_parquet(tmp_path / "steps").sort_values(["run_id", "t"], ignore_index=True)
    assert list(df.columns) == ["run_id", "controller", "seed", "demand.scale", "t", "u"]
    assert df["run_id"].tolist() == ["ra", "ra", "rb", "rb", "rb"]
    assert df["controller"].tolist() == ["ocbf"] * 2 + ["sumo"] * 3
    assert df["demand.scale"].dtype == float  # the configuration's 1.0, not the label's 1
    assert df["u"].iloc[:2].tolist() == [0.5, -0.5] and df["u"].iloc[2:].isna().all()
    schemas = {str(pq.read_schema(f)) for f in (tmp_path / "steps").glob("*.parquet")}
    assert len(schemas) == 1
    arrow = ds.dataset(tmp_path / "steps", partitioning="hive").to_table().to_pandas()
    pd.testing.assert_frame_equal(df, arrow.sort_values(["run_id", "t"], ignore_index=True))
    # a table's own column of a key's name gives way to the key
    s = pd.read_parquet(tmp_path / "summary").sort_values("run_id")
    assert s["controller"].tolist() == ["ocbf", "sumo"]


def test_only_the_studys_runs_stay_and_unchanged_files_are_not_rewritten(tmp_path: Path) -> None:
    runs = two_arms(tmp_path)
    publish(tmp_path, runs)
    f = tmp_path / "steps" / "a.parquet"
    before = f.stat().st_mtime_ns
    publish(tmp_path, runs)  # a resume with nothing new
    assert f.stat().st_mtime_ns == before
    publish(tmp_path, runs[:1])  # run b failed on a rerun: its rows leave the dataset
    assert sorted(p.name for p in (tmp_path / "steps").glob("*.parquet")) == ["a.parquet"]
    df = pd.read_parquet(tmp_path / "steps")
    assert set(df["run_id"]) == {"ra"} and "u" in df  # the schema is the remaining runs'
    publish(tmp_path, [])
    assert not list((tmp_path / "steps").glob("*.parquet"))


def test_config_value_walks_dotted_keys() -> None:
    cfg = {"demand": {"scale": 1.5, "flows": {"a_b": 300.0}}, "seed": 3}
    assert config_value(cfg, "demand.scale") == 1.5
    assert config_value(cfg, "demand.flows.a_b") == 300.0
    assert config_value(cfg, "seed") == 3
    assert config_value(cfg, "ocbf.alpha") is None and config_value(cfg, "seed.x") is None
