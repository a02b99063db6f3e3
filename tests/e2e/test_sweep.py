"""Sweeps: real SUMO runs in worker processes; local vs dask, resume after SIGKILL,
failures, a worker's runs against fresh processes (sweep files, seeds and the report
table: tests/study/test_sweep.py)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest

from ocbf_traffic.study.results import diff_runs
from ocbf_traffic.study.sweep import (
    CRASH_ENV,
    WALL_COLUMNS,
    RunSpec,
    _Workers,
    config_hash,
    execute,
)
from tests.conftest import ROOT, cli


def write_sweep(path: Path, body: str) -> Path:
    path.write_text(body)
    return path


def summary(out: Path) -> pd.DataFrame:
    """The sweep summary without the machine-dependent columns, in a canonical order."""
    df = pd.read_parquet(out / "summary.parquet")
    return df.drop(columns=[c for c in WALL_COLUMNS if c in df]).sort_values(
        "run_id").reset_index(drop=True)


def executed(out: Path, since_pid: int | None = None) -> list[str]:
    """Run ids that sweep.log says were queued for execution (optionally by one process)."""
    ids = []
    for line in (out / "sweep.log").read_text().splitlines():
        parts = line.split()
        if len(parts) >= 4 and parts[2] == "queued":
            if since_pid is None or parts[1] == f"pid={since_pid}":
                ids.append(parts[3])
    return ids


GRID_2X2X2 = """
scenario = "merging"
duration = 30
seeds = [1, 2]
[grid]
controller = ["ocbf", "sumo"]
"demand.scale" = [1.0, 2.0]
"""


def test_local_and_dask_give_the_same_summary(tmp_path: Path) -> None:
    pytest.importorskip("dask.distributed")
    sw = write_sweep(tmp_path / "s.toml", GRID_2X2X2)
    r1 = cli("sweep", str(sw), "--out", str(tmp_path / "local"), "--workers", "2")
    assert r1.returncode == 0, r1.stderr
    r2 = cli("sweep", str(sw), "--out", str(tmp_path / "dask"), "--executor", "dask",
             "--workers", "2")
    assert r2.returncode == 0, r2.stderr
    a, b = summary(tmp_path / "local"), summary(tmp_path / "dask")
    assert len(a) == 8 and (a["status"] == "completed").all()
    assert set(a["controller"]) == {"ocbf", "sumo"} and set(a["demand.scale"]) == {1.0, 2.0}
    assert set(a["seed"]) == {1, 2} and a["run_id"].is_unique
    # The grid really changes the runs: more demand, more vehicles, for each seed.
    sumo = a[a["controller"] == "sumo"].set_index(["seed", "demand.scale"])
    for seed in (1, 2):
        assert sumo.loc[(seed, 2.0), "vehicles_scheduled"] > sumo.loc[(seed, 1.0),
                                                                     "vehicles_scheduled"]
    assert a["infeasible_fraction"].notna().sum() == 4  # only the OCBF arm has QPs
    pd.testing.assert_frame_equal(a, b)
    # The report: one table row per grid point (seed means) and the figure.
    report = (tmp_path / "local" / "sweep.md").read_text()
    assert report.count("\n| ocbf |") == 2 and report.count("\n| sumo |") == 2
    assert "![sweep](sweep.png)" in report and (tmp_path / "local" / "sweep.png").stat().st_size
    # The folder name is the hash of the resolved configuration recorded in run.json.
    for rid in a["run_id"]:
        meta = json.loads((tmp_path / "local" / "runs" / rid / "run.json").read_text())
        assert config_hash(meta["config"]) == rid and meta["status"] == "completed"


def test_killed_sweep_resumes_only_the_missing_runs(tmp_path: Path) -> None:
    sw = write_sweep(tmp_path / "s.toml", """
scenario = "merging"
duration = 60
seeds = [1, 2, 3]
[grid]
controller = ["sumo"]
"demand.scale" = [0.5, 1.0, 1.5, 2.0]
""")
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "ocbf_traffic.cli", "sweep", str(sw),
                             "--out", str(out), "--workers", "2"], cwd=ROOT,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)

    def completed() -> dict[str, int]:
        done = {}
        for rj in (out / "runs").glob("*/run.json") if (out / "runs").exists() else []:
            try:
                if json.loads(rj.read_text())["status"] == "completed":
                    done[rj.parent.name] = rj.stat().st_mtime_ns
            except (OSError, ValueError):
                pass
        return done

    deadline = time.monotonic() + 120
    while len(completed()) < 3 and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)  # the CLI and its run subprocesses
    proc.wait()
    time.sleep(0.2)
    before = completed()
    assert 3 <= len(before) < 12, "the sweep should have been stopped partway"

    r = cli("sweep", str(sw), "--out", str(out), "--workers", "2")
    assert r.returncode == 0, r.stderr
    pids = [ln.split()[1] for ln in (out / "sweep.log").read_text().splitlines()
            if "sweep start" in ln]
    second = executed(out, int(pids[-1].removeprefix("pid=")))
    final = summary(out)
    assert len(final) == 12 and (final["status"] == "completed").all()
    assert set(second) == set(final["run_id"]) - set(before)  # only the missing ones ran
    after = completed()
    for rid, mtime in before.items():  # and the completed ones were left untouched
        assert after[rid] == mtime

    r = cli("sweep", str(sw), "--out", str(tmp_path / "ref"), "--workers", "2")
    assert r.returncode == 0, r.stderr
    pd.testing.assert_frame_equal(final, summary(tmp_path / "ref"))


def test_invalid_grid_value_fails_only_its_run(tmp_path: Path) -> None:
    sw = write_sweep(tmp_path / "s.toml", """
scenario = "merging"
duration = 60
seeds = [1, 2]
[grid]
controller = ["sumo"]
"ocbf.phi" = [1.8, -1]
""")
    r = cli("sweep", str(sw), "--out", str(tmp_path / "out"))
    assert r.returncode == 1  # some run failed; the sweep itself went through
    df = pd.read_parquet(tmp_path / "out" / "summary.parquet")
    assert len(df) == 4
    bad = df[df["ocbf.phi"] == -1]
    good = df[df["ocbf.phi"] == 1.8]
    assert (bad["status"] == "failed").all() and (good["status"] == "completed").all()
    assert bad["error"].str.contains("ocbf.phi = -1 is not allowed").all()
    assert good["error"].isna().all() and good["mean_travel_time_s"].notna().all()
    assert "ocbf.phi = -1 is not allowed" in r.stdout


def test_killed_worker_is_recorded_and_the_rest_complete(tmp_path: Path) -> None:
    sw = write_sweep(tmp_path / "s.toml", """
scenario = "merging"
duration = 60
seeds = [1, 2, 3]
[grid]
controller = ["sumo"]
""")
    out = tmp_path / "out"
    # Planned in a fresh interpreter, like the CLI does: the config code may have changed
    # on disk since this test process imported it, and the run id hashes its output.
    victim = subprocess.run(
        [sys.executable, "-c", "import sys; from pathlib import Path; "
         "from ocbf_traffic.study.sweep import load_sweep; "
         "print(load_sweep(sys.argv[1]).specs(Path(sys.argv[2]))[1].run_id)",
         str(sw), str(out / "runs")], cwd=ROOT, capture_output=True, text=True,
        check=True).stdout.strip()
    env = dict(os.environ, **{CRASH_ENV: f"{victim}:200"})  # SIGKILL itself at step 200
    r = subprocess.run([sys.executable, "-m", "ocbf_traffic.cli", "sweep", str(sw), "--out",
                        str(out)], cwd=ROOT, capture_output=True, text=True, env=env,
                       timeout=300)
    assert r.returncode == 1, r.stderr
    df = pd.read_parquet(out / "summary.parquet").set_index("run_id")
    assert df.loc[victim, "status"] == "failed"
    assert df.loc[victim, "error"] == "worker process killed by SIGKILL"
    others = df.drop(index=victim)
    assert len(others) == 2 and (others["status"] == "completed").all()
    # It died mid-run: SUMO had started (run.json written) but never finished.
    assert json.loads((out / "runs" / victim / "run.json").read_text())["status"] == "running"
    # Without the hook, a rerun executes just that run.
    r = cli("sweep", str(sw), "--out", str(out))
    assert r.returncode == 0, r.stderr
    pids = [ln.split()[1] for ln in (out / "sweep.log").read_text().splitlines()
            if "sweep start" in ln]
    assert executed(out, int(pids[-1].removeprefix("pid="))) == [victim]
    assert (pd.read_parquet(out / "summary.parquet")["status"] == "completed").all()


def test_a_worker_runs_one_run_after_another_with_a_fresh_process_s_outputs(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Runs reuse their worker process; nothing that ran before in it changes an output bit
    of a run (against the same run in a fresh ``ocbf-traffic run``), in either arm."""
    workers = _Workers()
    monkeypatch.setattr("ocbf_traffic.study.sweep._WORKERS", workers)
    jobs = [("intersection", "ocbf"), ("merging", "sumo"), ("roundabout", "ocbf"),
            ("merging", "ocbf"), ("intersection", "sumo")]
    specs = [RunSpec.resolve(name, ["duration=60"], runs_dir=tmp_path / "runs",
                             controller=ctl, seed=2) for name, ctl in jobs]
    try:
        for s in specs:
            assert execute(vars(s).copy())["status"] == "completed"
        assert len(workers._all) == 1 and workers._all[0].runs == len(jobs)  # one process
    finally:
        workers.close()
    for (name, ctl), s in list(zip(jobs, specs, strict=True))[3:]:  # after 3 and 4 others
        fresh = tmp_path / f"fresh-{name}-{ctl}"
        r = cli("run", name, "--controller", ctl, "--seed", "2", "--duration", "60",
                "--no-progress", "--out", str(fresh))
        assert r.returncode == 0, r.stderr
        assert diff_runs(fresh, s.out_dir).empty


def test_a_failed_run_retires_its_worker(tmp_path: Path, monkeypatch: pytest.MonkeyPatch
                                         ) -> None:
    """A run that fails in the worker ends that process; the next run gets a fresh one."""
    workers = _Workers()
    monkeypatch.setattr("ocbf_traffic.study.sweep._WORKERS", workers)
    good = RunSpec.resolve("merging", ["duration=20"], runs_dir=tmp_path / "runs",
                           controller="sumo", seed=1)
    bad = RunSpec.resolve("merging", ["duration=20"], runs_dir=tmp_path / "runs",
                          controller="sumo", seed=2)
    bad.scenario = str(tmp_path / "missing.toml")  # fails when the worker loads it
    try:
        res = execute(vars(bad).copy())
        assert res["status"] == "failed" and "missing.toml" in res["error"]
        assert workers._all[0].proc.poll() is not None  # that worker has exited
        assert execute(vars(good).copy())["status"] == "completed"
        assert len(workers._all) == 2
    finally:
        workers.close()


def docs_example(marker: str) -> str:
    """The Python block of docs/outputs.md that contains ``marker``."""
    text = (ROOT / "docs" / "outputs.md").read_text()
    blocks = [b.split("```", 1)[0] for b in text.split("```python\n")[1:]]
    return next(b for b in blocks if marker in b)


def test_a_sweep_reads_back_as_one_dataset(tmp_path: Path, capsys) -> None:
    """2 controllers x 3 seeds: pandas, pyarrow and DuckDB read each table of the study in one
    call, and the mean travel time per controller from the pooled vehicles is the mean of the
    runs' own summaries; the docs' example runs as written."""
    import duckdb
    import pyarrow.dataset as ds

    # scenarios/sweeps/controllers-merging.toml, 60 s
    sw = write_sweep(tmp_path / "s.toml", """
scenario = "merging"
duration = 60
seeds = "1-3"
[grid]
controller = ["ocbf", "sumo"]
""")
    out = tmp_path / "pool"
    r = cli("sweep", str(sw), "--out", str(out), "--workers", "2")
    assert r.returncode == 0, r.stderr
    metas = [json.loads(f.read_text()) for f in (out / "runs").glob("*/run.json")]
    assert len(metas) == 6
    expected = pd.DataFrame([{"controller": m["config"]["controller"],
                              "t": m["summary"]["mean_travel_time_s"]} for m in metas]
                            ).groupby("controller")["t"].mean()

    vehicles = pd.read_parquet(out / "vehicles")
    assert list(vehicles.columns[:3]) == ["run_id", "controller", "seed"]
    assert vehicles["run_id"].nunique() == 6
    assert vehicles.groupby("run_id")[["controller", "seed"]].nunique().eq(1).all().all()
    assert vehicles["veh_id"].duplicated().any()  # the same traffic in both arms
    assert not vehicles.duplicated(["run_id", "veh_id"]).any()
    by_pandas = vehicles.groupby(["controller", "run_id"])["travel_time_s"].mean() \
        .groupby("controller").mean()
    by_duckdb = duckdb.sql(f"""
        SELECT controller, avg(t) AS t FROM (
          SELECT controller, run_id, avg(travel_time_s) AS t
          FROM read_parquet('{out}/vehicles/*.parquet') GROUP BY controller, run_id)
        GROUP BY controller ORDER BY controller""").df().set_index("controller")["t"]
    for got in (by_pandas, by_duckdb):
        pd.testing.assert_series_equal(got.rename("t"), expected.rename("t"), rtol=1e-12,
                                       check_names=False, check_index_type=False)

    def canonical(df: pd.DataFrame, order: list[str]) -> pd.DataFrame:
        """Rows in one order (categories as their strings: DuckDB reads them as text)."""
        df = df.astype({c: str for c in df.select_dtypes("category")})
        return df.sort_values(order, ignore_index=True)

    # every table: the same frame from pandas, pyarrow's hive reader and DuckDB
    for table, order in (("steps", ["run_id", "veh_id", "time_s"]),
                         ("summary", ["run_id"])):
        a = canonical(pd.read_parquet(out / table), order)
        b = canonical(ds.dataset(out / table, partitioning="hive").to_table().to_pandas(),
                      order)
        c = canonical(duckdb.sql(f"SELECT * FROM read_parquet('{out}/{table}/*.parquet')")
                      .df(), order)
        assert len(a) and set(a["run_id"]) == {d.name for d in (out / "runs").iterdir()}
        pd.testing.assert_frame_equal(a, b)
        pd.testing.assert_frame_equal(a, c, check_dtype=False)
    steps = pd.read_parquet(out / "steps")
    assert steps.loc[steps["controller"] == "sumo", "qp_status"].isna().all()
    assert steps.loc[steps["controller"] == "ocbf", "qp_status"].notna().all()

    code = docs_example("duckdb.sql").replace('"results/pool"', repr(str(out)))
    exec(compile(code, "docs/outputs.md", "exec"), {})
    printed = capsys.readouterr().out
    for ctl, t in expected.items():
        assert printed.count(f"{t:.6f}"[:7]) >= 2, (ctl, printed)  # pandas' and DuckDB's
