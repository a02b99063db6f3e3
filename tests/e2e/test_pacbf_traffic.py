"""PACBF on real SUMO runs (``ocbf.cbf = "pacbf"``): tight braking and a wet stretch, 600 s
each; the exact and piqp solvers on the same runs."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from ocbf_traffic.cosim.runner import run
from ocbf_traffic.scenario.config import load_scenario

#: Rerun by `make test` with numpy's SIMD dispatch reduced (see the Makefile).
pytestmark = pytest.mark.numerics


@pytest.fixture(scope="module")
def tight_runs(tmp_path_factory) -> dict[str, dict]:
    """merging-tight-braking, 600 s, seed 1, with both CBF forms."""
    out = {}
    for cbf in ("hocbf", "pacbf"):
        path = tmp_path_factory.mktemp(cbf)
        summ = run(load_scenario("merging-tight-braking", [f"ocbf.cbf={cbf}"]), path)
        out[cbf] = {"summary": summ, "steps": pd.read_parquet(path / "steps.parquet")}
    return out


def test_pacbf_run_on_sumo_relaxes_rows_and_stays_safe(tight_runs) -> None:
    hoc, pac = tight_runs["hocbf"]["summary"], tight_runs["pacbf"]["summary"]
    assert hoc["status"] == pac["status"] == "completed"
    assert "pacbf_relaxed_steps" not in hoc  # hocbf summaries unchanged
    assert pac["pacbf_relaxed_steps"] > 0
    sc = load_scenario("merging-tight-braking")
    assert sc.ocbf.k < pac["pacbf_p_max_applied"] <= sc.ocbf.pacbf_p_max
    # measured: 96 -> 13 (the rest: lateral feasibility rows at p_max or with psi <= 0)
    assert pac["infeasible_qp_steps"] < hoc["infeasible_qp_steps"] / 2
    steps = tight_runs["pacbf"]["steps"]
    assert pac["collisions"] == 0
    assert steps["ocbf_rear_end_margin_m"].min() >= -0.05
    assert steps["u"].dropna().between(sc.vehicle.u_min - 1e-9, sc.vehicle.u_max + 1e-9).all()


@pytest.mark.parametrize("cbf", ["hocbf", "pacbf"])
def test_exact_and_piqp_solvers_give_the_same_controls_on_sumo_runs(cbf, tight_runs,
                                                                     tmp_path) -> None:
    """ocbf.qp_solver = piqp solves the same rows as one batch per step: over a whole
    600 s run with infeasible steps, every vehicle-step's control within 1e-6 of the exact
    solver's, the same QP status and active bits (measured: |du| <= 6e-7), the same
    infeasible counts."""
    summ = run(load_scenario("merging-tight-braking", [f"ocbf.cbf={cbf}",
                                                       "ocbf.qp_solver=piqp"]), tmp_path)
    ex = tight_runs[cbf]
    # The two solvers agree to ~1e-7 in u, not to the bit (piqp's interior point against a
    # closed form), and SUMO carries that into the states: a verdict or an active bit taken
    # at a tolerance (FEAS_TOL 1e-9, ACTIVE_TOL 1e-7) may flip on a vehicle-step where the
    # row sits within that of its bound. Measured here: no flip at all.
    n_ex = ex["summary"]["infeasible_qp_steps"]
    assert n_ex > 0 and abs(summ["infeasible_qp_steps"] - n_ex) <= max(2, 0.02 * n_ex)
    assert summ["collisions"] == ex["summary"]["collisions"]
    if cbf == "pacbf":  # p > p* + 1e-9 is decided on u's last digits: 6032 vs 6177 steps
        assert summ["pacbf_relaxed_steps"] == pytest.approx(
            ex["summary"]["pacbf_relaxed_steps"], rel=0.05)
    pq = pd.read_parquet(tmp_path / "steps.parquet")
    both = ex["steps"].merge(pq, on=["time_s", "veh_id"], suffixes=("_e", "_p"))
    assert len(both) == len(pq) == len(ex["steps"])
    ctl = both["u_e"].notna()
    assert ctl.sum() > 10_000 and both["u_p"].notna().equals(ctl)
    assert np.max(np.abs(both["u_e"][ctl] - both["u_p"][ctl])) <= 1e-6
    assert (both["qp_status_e"] != both["qp_status_p"]).sum() <= max(2, 0.02 * n_ex)
    assert (both["active_constraints_e"] != both["active_constraints_p"]).mean() <= 1e-3


@pytest.fixture(scope="module")
def wet_run(tmp_path_factory) -> tuple[dict, pd.DataFrame]:
    """merging-wet at 1.5x demand, 600 s, seed 1 (pacbf): CAVs brake on and off the wet
    stretch."""
    path = tmp_path_factory.mktemp("wet")
    summ = run(load_scenario("merging-wet", ["ocbf.cbf=pacbf", "demand.scale=1.5"]), path)
    return summ, pd.read_parquet(path / "steps.parquet")


def test_merging_wet_keeps_each_cav_within_its_local_braking_limit(wet_run) -> None:
    summ, steps = wet_run
    sc = load_scenario("merging-wet")
    prof = sc.vehicle.u_min_profile
    assert prof(275.0) == -1.0 and prof(0.0) == prof(400.0) == -3.0
    assert summ["status"] == "completed" and summ["collisions"] == 0
    assert summ["u_min_profile"] == sc.vehicle.u_min
    assert summ["u_min_weakest_mps2"] == -1.0 and summ["u_min_strongest_mps2"] == -3.0
    ctl = steps[steps["u"].notna()]
    assert len(ctl) > 10_000
    bound = prof(ctl["x_m"].to_numpy())
    assert np.all(ctl["u"].to_numpy() >= bound - 1e-9)  # the local bound, every step
    wet = (ctl["x_m"] >= 250.0) & (ctl["x_m"] <= 300.0)
    assert wet.sum() > 1000 and ctl["u"][wet].min() >= -1.0 - 1e-9
    # off the wet stretch CAVs brake harder than the weakest limit: the bound is local
    assert ctl["u"][~wet].min() < -1.2
