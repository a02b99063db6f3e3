"""SUMO's SSM device end to end: an observer (the traffic is the same with and without it),
its conflicts read back as conflicts.parquet and counted in the summary, its TTC and DRAC
against the same quantities computed from the recorded steps, bad keys rejected."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from ocbf_traffic.study.results import diff_runs, read_run
from tests.conftest import cli

ARGS = ("merging", "--duration", "300", "--seed", "1", "--no-progress")


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    out = tmp_path_factory.mktemp("ssm")
    folders = {}
    for name, sets in (("sumo_ssm", ["controller=sumo", "ssm.enabled=true"]),
                       ("sumo", ["controller=sumo"]),
                       ("ocbf_ssm", ["ssm.enabled=true"])):
        folders[name] = out / name
        r = cli("run", *ARGS, *(a for s in sets for a in ("--set", s)), "--out",
                str(folders[name]))
        assert r.returncode == 0, r.stderr
    return folders


def test_the_device_only_observes(runs) -> None:
    """With and without the device: every table the same to the last bit; the device adds
    conflicts.parquet and the ssm_* summary columns, nothing else."""
    assert diff_runs(runs["sumo_ssm"], runs["sumo_ssm"]).empty  # NA in text columns too
    d = diff_runs(runs["sumo_ssm"], runs["sumo"])
    assert set(d["table"]) == {"summary", "conflicts"}, d
    only = d.loc[d["table"] == "summary", "column"].iloc[0].split(", ")
    assert only and all(c.startswith("ssm_") for c in only)
    assert not (runs["sumo"] / "conflicts.parquet").exists()
    assert read_run(runs["sumo"]).conflicts.empty


def test_conflicts_are_read_back_and_counted(runs) -> None:
    res = read_run(runs["sumo_ssm"])
    c, s = res.conflicts, res.summary
    assert len(c) and set(c["ego"]) | set(c["foe"]) <= set(res.vehicles["veh_id"])
    assert (c["ego"] != c["foe"]).all() and (c["ego_class"] == "hdv").all()
    # both vehicles carry a device: each conflict has the pair's two views
    assert (c.groupby("conflict_id")["ego"].nunique() == 2).all()
    # the counts, recomputed from the table: a pair's least TTC below 3 s, in the CZ
    pair = c.assign(a=c[["ego", "foe"]].min(axis=1), b=c[["ego", "foe"]].max(axis=1))
    least = pair[pair["in_cz"]].groupby(["a", "b"])["ttc_s"].min()
    assert s["ssm_ttc_per_1000_veh"] == pytest.approx(
        (least < 3.0).sum() * 1000 / s["vehicles_entered"])
    assert s["ssm_min_ttc_s"] == least.min()
    assert s["ssm_conflicts"] >= (least < 3.0).sum() > 0


def test_ttc_and_drac_agree_with_the_recorded_steps(runs) -> None:
    """A follower closing in on its leader on the same path: SUMO's TTC is the bumper gap
    over the closing speed and its DRAC the closing speed squared over twice the gap; the
    same from steps.parquet's positions and speeds at the measure's time, within a step's
    motion."""
    res = read_run(runs["sumo_ssm"])
    st = res.steps.set_index(["veh_id", "time_s"])
    length = res.config["vehicle"]["length_m"]
    checked = 0
    for _, r in res.conflicts[res.conflicts["ttc_type"] == "FOLLOWING_FOLLOWER"].iterrows():
        for m, value, fn in (("ttc", r["ttc_s"], lambda g, dv: g / dv),
                             ("drac", r["drac_mps2"], lambda g, dv: dv * dv / (2 * g))):
            t = round(r[f"{m}_time_s"], 1)
            if not np.isfinite(value) or (r["ego"], t) not in st.index \
                    or (r["foe"], t) not in st.index:
                continue
            e, f = st.loc[(r["ego"], t)], st.loc[(r["foe"], t)]
            if e["path"] != f["path"]:
                continue
            assert (e["lane"], e["x_m"]) == (r[f"{m}_lane"], r[f"{m}_ego_x_m"])
            gap, dv = f["x_m"] - e["x_m"] - length, e["speed_mps"] - f["speed_mps"]
            assert fn(gap, dv) == pytest.approx(value, rel=0.05, abs=0.05), (m, r["ego"], t)
            checked += 1
    assert checked >= 4


def test_ocbf_arm_counts_its_cavs(runs) -> None:
    res = read_run(runs["ocbf_ssm"])
    s = res.summary
    assert s["ssm_conflicts_with_cav"] == s["ssm_conflicts"]  # every vehicle is a CAV
    c = res.conflicts
    assert c.empty or (c["ego_class"] == "cav").all()


@pytest.mark.parametrize("bad, says", [
    ('ssm.measures=["TTC", "GAP"]', "a list of one or more of TTC, DRAC, PET"),
    ("ssm.thresholds.ttc_s=-1", "a number in (0, 100]"),
    ("ssm.range_m=0", "a number in (0, 1000]"),
    ("ssm.thresholds.gap=1", "unknown key 'ssm.thresholds.gap'"),
])
def test_bad_ssm_keys_get_one_line_and_exit_2(tmp_path: Path, bad: str, says: str) -> None:
    out = tmp_path / "run"
    r = cli("run", *ARGS, "--set", bad, "--out", str(out))
    assert r.returncode == 2 and says in r.stderr, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr
    assert not out.exists()


def test_compare_reports_ssm_with_intervals_and_a_ttc_plot(tmp_path: Path) -> None:
    out = tmp_path / "cmp"
    r = cli("compare", "merging", "--seeds", "1-2", "--duration", "200", "--set",
            "ssm.enabled=true", "--out", str(out), "--workers", "2")
    assert r.returncode == 0, r.stderr
    comp = pd.read_parquet(out / "comparison.parquet")
    runs, means = comp[comp["row"] == "run"], comp[comp["row"] == "mean"]
    for key in ("ssm_ttc_per_1000_veh", "ssm_ttc_1_5_per_1000_veh", "ssm_pet_per_1000_veh"):
        for arm, g in runs.groupby("controller"):
            assert means.loc[means["controller"] == arm, key].iloc[0] == \
                pytest.approx(g[key].mean())
        assert f"{key}_ci95_lo" in comp
    report = (out / "report.md").read_text()
    assert "SSM: TTC < 1.5 s, per 1000 veh" in report and "ttc.png" in report
    assert (out / "ttc.png").stat().st_size > 10_000
    pooled = pd.read_parquet(out / "conflicts")
    assert set(pooled["controller"]) <= {"ocbf", "sumo"} and "sumo" in set(pooled["controller"])


def test_ssm_against_the_margins_per_vehicle(runs) -> None:
    """study/safety.agreement: the vehicles SUMO's device flags against those whose margins
    went negative; on this run the device's following conflicts are Krauss drivers queueing
    at the ramp's end, inside the barrier functions' envelope."""
    import ocbf_traffic as ot

    a = ot.ssm_agreement([runs["sumo_ssm"], runs["ocbf_ssm"]]).set_index(["run", "kind"])
    assert ((a["both"] + a["ssm_only"]) == a["ssm"]).all()
    assert ((a["both"] + a["margin_only"]) == a["margin"]).all()
    sumo = a.loc[(str(runs["sumo_ssm"]), "rear_end")]
    c = read_run(runs["sumo_ssm"]).conflicts
    following = c[c["in_cz"] & c["ttc_type"].astype(str).str.startswith("FOLLOWING")
                  & (c["ttc_s"] < 3.0)]
    assert sumo["ssm"] == len(set(following["ego"]) | set(following["foe"])) > 0
    assert sumo["both"] > 0
    ocbf = a.loc[(str(runs["ocbf_ssm"]), "rear_end")]
    assert ocbf["margin"] == 0  # the OCBF arm keeps its rear-end margins
    with pytest.raises(ValueError, match="without the SSM device"):
        ot.ssm_agreement([runs["sumo"]])
