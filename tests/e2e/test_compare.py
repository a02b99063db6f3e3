"""compare end to end: both arms on identical traffic, the comparison table with CIs, plots,
report, complete runs reused."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from ocbf_traffic.study.compare import METRICS, OPTIONAL_METRICS
from tests.conftest import cli, same_vehicles


@pytest.fixture(scope="module")
def compared(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, object]:
    out = tmp_path_factory.mktemp("compare")
    r = cli("compare", "merging", "--seeds", "1-2", "--duration", "60", "--out", str(out),
            "--workers", "2")
    return out, r


def test_compare_writes_table_plots_and_report(compared) -> None:
    out, r = compared
    assert r.returncode == 0, r.stderr
    assert "OCBF" in r.stdout and "SUMO default" in r.stdout and "mean CZ travel" in r.stdout
    comp = pd.read_parquet(out / "comparison.parquet")
    runs = comp[comp["row"] == "run"]
    means = comp[comp["row"] == "mean"].set_index("controller")
    assert sorted(zip(runs["controller"], runs["seed"], strict=True)) == [
        ("ocbf", 1), ("ocbf", 2), ("sumo", 1), ("sumo", 2)]
    assert (runs["status"] == "completed").all()
    assert set(means.index) == {"ocbf", "sumo"} and (means["n_seeds"] == 2).all()
    for key, *_ in METRICS:
        if key in OPTIONAL_METRICS:  # SSM and trip figures only where the runs had them
            assert key not in comp and f"{key}_ci95_lo" not in comp
        else:
            assert {f"{key}_ci95_lo", f"{key}_ci95_hi"} <= set(comp.columns)
    for arm in ("ocbf", "sumo"):
        sub = runs[runs["controller"] == arm]
        for key in ("mean_travel_time_s", "mean_energy", "throughput_veh_per_h"):
            m, lo, hi = (means.loc[arm, k] for k in (key, f"{key}_ci95_lo", f"{key}_ci95_hi"))
            assert m == pytest.approx(sub[key].mean())
            half = 12.7062 * sub[key].std(ddof=1) / np.sqrt(2)  # t(0.975, df=1)
            assert lo == pytest.approx(m - half, rel=1e-4, abs=1e-9)
            assert hi == pytest.approx(m + half, rel=1e-4, abs=1e-9)
    assert np.isfinite(means.loc["ocbf", "infeasible_fraction"])
    assert np.isnan(means.loc["sumo", "infeasible_fraction"])  # no QPs in SUMO's arm

    pngs = {p.name for p in out.glob("*.png")}
    expected = {"timespace_main.png", "timespace_ramp.png", "speed_profiles.png",
                "travel_time.png", "energy.png", "margins.png", "qp_infeasibility.png"}
    assert expected <= pngs
    for name in pngs:
        assert (out / name).stat().st_size > 10_000  # a real figure, not an empty canvas
    report = (out / "report.md").read_text()
    referenced = set(re.findall(r"!\[[^\]]*\]\(([^)]+)\)", report))
    assert referenced == pngs
    assert "| mean CZ travel time (s) |" in report


def test_compare_publishes_one_dataset_per_table(compared) -> None:
    """The comparison's runs pooled (study/dataset.py): the summary rows are the runs'."""
    out, _ = compared
    pooled = pd.read_parquet(out / "summary").set_index(["controller", "seed"]).sort_index()
    comp = pd.read_parquet(out / "comparison.parquet")
    runs = comp[comp["row"] == "run"].set_index(["controller", "seed"]).sort_index()
    assert list(pooled.index) == list(runs.index)
    for key in ("mean_travel_time_s", "vehicles_entered", "min_rear_end_margin_m"):
        assert (pooled[key].to_numpy() == runs[key].to_numpy()).all(), key
    for table in ("steps", "vehicles", "collisions"):
        assert sorted(p.stem for p in (out / table).glob("*.parquet")) == [
            "ocbf-s1", "ocbf-s2", "sumo-s1", "sumo-s2"]


def test_both_arms_run_identical_traffic(compared) -> None:
    out, _ = compared
    routes = {d.name: same_vehicles((d / "routes.rou.xml").read_text())
              for d in (out / "runs").iterdir()}
    assert set(routes) == {"ocbf-s1", "sumo-s1", "ocbf-s2", "sumo-s2"}
    assert routes["ocbf-s1"] == routes["sumo-s1"]
    assert routes["ocbf-s2"] == routes["sumo-s2"]
    assert routes["ocbf-s1"] != routes["ocbf-s2"]  # and the seed does change the traffic
    v = {n: pd.read_parquet(out / "runs" / n / "vehicles.parquet") for n in routes}
    assert list(v["ocbf-s1"]["veh_id"])[:3] == list(v["sumo-s1"]["veh_id"])[:3]


def test_compare_reuses_complete_runs(compared, tmp_path: Path) -> None:
    out, _ = compared
    before = {d.name: (d / "run.json").stat().st_mtime_ns for d in (out / "runs").iterdir()}
    r = cli("compare", "merging", "--seeds", "1-2", "--duration", "60", "--out", str(out))
    assert r.returncode == 0, r.stderr
    after = {d.name: (d / "run.json").stat().st_mtime_ns for d in (out / "runs").iterdir()}
    assert before == after
