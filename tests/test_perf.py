"""Performance work must not change results: the vectorised kernels against their loops."""

from __future__ import annotations

import numpy as np
import pytest

from ocbf_traffic.geometry import load_geometry
from ocbf_traffic.traffic import (
    PathTable,
    conflict_predecessors,
    conflict_predecessors_reference,
    cp_rows,
    rear_end_leaders,
    rear_end_leaders_loop,
)

#: Rerun by `make test` with numpy's SIMD dispatch reduced (see the Makefile).
pytestmark = pytest.mark.numerics

SCENARIOS = {"merging": (384.64, 50.0), "intersection": (300.0, 50.0),
             "roundabout": (250.0, 50.0)}


@pytest.fixture(scope="module", params=sorted(SCENARIOS))
def table(request) -> PathTable:
    cz, exit_m = SCENARIOS[request.param]
    return PathTable.from_geometry(load_geometry(request.param, cz, exit_m))


def _random_state(table: PathTable, rng: np.random.Generator, n: int):
    """Vehicles on random paths and lanes of their path; some off path, some tied."""
    n_lanes = table.offsets.shape[1] - 1
    path = rng.integers(0, len(table.names), n)
    lane = np.empty(n, dtype=np.int64)
    for i, p in enumerate(path):
        on = np.flatnonzero(np.isfinite(table.offsets[p, :n_lanes]))
        lane[i] = rng.choice(on) if rng.random() > 0.05 else rng.integers(0, n_lanes + 1)
    lane_pos = rng.uniform(0.0, 120.0, n)
    if n > 4:  # exact ties in position
        lane_pos[1], lane[1], path[1] = lane_pos[0], lane[0], path[0]
        lane_pos[3] = lane_pos[2]
    x = table.locate(path, lane, lane_pos)  # also on another lane of a path's edge
    if rng.random() < 0.5:  # as the controller computes it: NaN off the path's own lanes
        lane_pos = np.where(np.isfinite(table.offsets[path, lane]), lane_pos, np.nan)
    return path, lane, lane_pos, x


@pytest.mark.parametrize("n", [0, 1, 2, 7, 40, 150])
def test_rear_end_leaders_match_the_loop(table: PathTable, n: int):
    rng = np.random.default_rng(n)
    for _ in range(20):
        path, lane, lane_pos, x = _random_state(table, rng, n)
        followers = np.flatnonzero(np.isfinite(x) & (rng.random(n) < 0.8))
        got = rear_end_leaders(table, path, lane, lane_pos, x, followers)
        want = rear_end_leaders_loop(table, path, lane, lane_pos, x, followers)
        np.testing.assert_array_equal(got[0], want[0])
        np.testing.assert_array_equal(got[1], want[1])


@pytest.mark.parametrize("n", [0, 1, 3, 40, 150])
def test_conflict_predecessors_match_the_numpy_reference(table: PathTable, n: int):
    """The compiled predecessors against the numpy lexsort version: distance-to-go keys,
    tied keys and NaN keys (vehicles located upstream that have not entered yet)."""
    rng = np.random.default_rng(50 + n)
    for trial in range(30):
        path, lane, lane_pos, x = _random_state(table, rng, n)
        rows = cp_rows(table, path, x, np.flatnonzero(np.isfinite(x)))
        key = rows.d.copy()
        if trial % 3 == 0:
            key = rng.choice([0.0, 1.0, 2.0, np.nan], len(key))
        elif trial % 3 == 1 and len(key):
            key[rng.random(len(key)) < 0.2] = np.nan
        np.testing.assert_array_equal(conflict_predecessors(rows, key),
                                      conflict_predecessors_reference(rows, key))


def _kappas(rng: np.random.Generator, n: int) -> np.ndarray:
    """Scaled quartic parameters across the range a run meets (cruising to standstill)."""
    k = 10.0 ** rng.uniform(-8, 12, n)
    k[rng.random(n) < 0.1] = 0.0
    return k


#: Largest difference, in units in the last place, allowed between a compiled formula with
#: ``**`` and its numpy twin. numpy dispatches ``power`` to SIMD code (on AVX-512: SVML,
#: specified to 4 ULP) where numba calls libm (correctly rounded); the planner chains two
#: such powers (``v**4`` into kappa, ``t**3`` into the cost) through well-conditioned steps
#: (condition numbers <= 1), so 2 x 4 ULP bounds it. Measured on an Intel Xeon with
#: AVX-512: at most 2 ULP; with numpy's dispatch reduced (NPY_DISABLE_CPU_FEATURES) 0.
POW_ULP = 8


@pytest.mark.parametrize("n", [1, 2, 5, 13, 48, 200])
def test_compiled_plan_matches_unconstrained(n: int):
    """The coordinator's compiled planner (kernel.plan) against optimal.unconstrained, from
    cruising to standstill (the unscaled branch) and for pure energy (beta -> 0), to
    :data:`POW_ULP` units in the last place."""
    from ocbf_traffic import kernel, optimal

    rng = np.random.default_rng(7 + n)
    for _ in range(60):
        L = rng.uniform(1e-3, 500.0, n)
        v0 = np.where(rng.random(n) < 0.2, rng.uniform(0, 1e-3, n), rng.uniform(0, 20.0, n))
        v0[rng.random(n) < 0.05] = 0.0  # standstill: the unscaled branch
        beta = float(rng.choice([1e-6, 0.5, 3.0, 40.0]))
        want = optimal.unconstrained(L, v0, beta)
        a, b, tf, vf, cost, ok = kernel.plan(L, v0, beta)
        assert ok
        for name, got in (("a", a), ("b", b), ("tf", tf), ("v_final", vf), ("cost", cost)):
            np.testing.assert_array_max_ulp(got, getattr(want, name), maxulp=POW_ULP)


def test_compiled_plan_rejects_what_unconstrained_rejects():
    from ocbf_traffic import kernel

    for L, v0, beta in (([1.0], [0.0], 0.0), ([0.0], [1.0], 1.0), ([np.nan], [1.0], 1.0),
                        ([1.0], [-1.0], 1.0), ([1.0], [1.0], -1.0)):
        assert not kernel.plan(np.array(L), np.array(v0), beta)[-1]


def test_compiled_reference_matches_the_trajectory():
    """kernel.reference (the coordinator's u*, v*, x*) against Trajectory.u/v/x (``u`` and
    ``v`` use only IEEE-rounded operations: bit-equal; ``x`` has ``tc**3``: :data:`POW_ULP`)."""
    from ocbf_traffic import kernel, optimal

    rng = np.random.default_rng(3)
    n = 40
    traj = optimal.unconstrained(rng.uniform(10, 400, n), rng.uniform(0, 20, n), 0.8)
    t0, x0 = rng.uniform(0, 50, n), rng.uniform(0, 100, n)
    vi = rng.permutation(n)[:25]
    for t in (60.0, 70.0, 200.0):
        u, v, x = kernel.reference(t, vi, t0, traj.tf, traj.a, traj.b, traj.v0, traj.v_final,
                                   x0)
        tau = t - t0[vi]
        sub = optimal.Trajectory(*(getattr(traj, f)[vi] for f in (
            "a", "b", "v0", "tf", "v_final", "x_final", "beta", "cost")))
        np.testing.assert_array_equal(u, sub.u(tau))
        np.testing.assert_array_equal(v, sub.v(tau))
        np.testing.assert_array_max_ulp(x, x0[vi] + sub.x(tau), maxulp=POW_ULP)


@pytest.mark.parametrize("n", [1, 4, 30, 120])
def test_lean_exact_qp_matches_the_general_path(n: int):
    from ocbf_traffic import qp

    rng = np.random.default_rng(n)
    for _ in range(100):
        m = int(rng.integers(1, 9))
        A = rng.normal(0, 1, (n, m))
        A[rng.random((n, m)) < 0.25] = 0.0  # padding and zero-coefficient rows
        B = rng.normal(0, 3, (n, m))
        B[(A == 0) & (rng.random((n, m)) < 0.7)] = np.inf
        u_ref, c_u, c_b = rng.normal(0, 2, n), rng.normal(0, 2, n), rng.normal(0, 2, n)
        lean = qp.solve_ocbf_batch(u_ref, A, B, c_u, c_b, 0.1, -3.0, 3.0)
        general = qp.solve_ocbf_batch(u_ref, A, B, c_u, c_b, np.full(n, 0.1),
                                      np.full(n, -3.0), np.full(n, 3.0))
        assert lean.n_infeasible == general.n_infeasible
        for f in ("u", "s", "status", "active", "unfixable", "violation"):
            got, want = getattr(lean, f), getattr(general, f)
            assert got.dtype == want.dtype, f
            np.testing.assert_array_equal(got, want, err_msg=f)


@pytest.mark.parametrize("scenario,scale", [("intersection", 20.0), ("roundabout", 4.0),
                                            ("merging", 11.0)])
def test_compiled_step_matches_the_numpy_formulation_in_sumo(scenario: str, scale: float,
                                                             tmp_path, monkeypatch):
    """The compiled rows and QPs (ocbf_traffic.kernel.ocbf_step) give the same bits as the
    rows written with ocbf_traffic.barriers and solved by qp.solve_ocbf_batch, over a real
    high-demand run (queues, merges, curves, infeasible steps): every step column, every
    vehicle and the summary."""
    import pandas as pd

    from ocbf_traffic import controller
    from ocbf_traffic.config import load_scenario
    from ocbf_traffic.runner import run

    frames = []
    for compiled in (False, True):
        monkeypatch.setattr(controller.OCBFController, "compiled", compiled)
        sc = load_scenario(scenario, [f"demand.scale={scale}"], controller="ocbf",
                           duration=25.0, seed=3)
        out = tmp_path / str(compiled)
        run(sc, out)
        frames.append({f: pd.read_parquet(out / f"{f}.parquet")
                       for f in ("steps", "vehicles", "summary")})
    assert frames[0]["steps"]["u"].notna().sum() > 500  # CAVs were controlled
    for f in ("steps", "vehicles"):
        pd.testing.assert_frame_equal(frames[0][f], frames[1][f])
    timing = [c for c in frames[0]["summary"] if "wall" in c or c.endswith("_per_s")]
    pd.testing.assert_frame_equal(frames[0]["summary"].drop(columns=timing),
                                  frames[1]["summary"].drop(columns=timing))


def test_each_kernel_is_compiled_for_one_signature_only(tmp_path):
    """A second signature (a read-only or differently typed argument) would compile inside
    the timed step loop: after runs of both arms every kernel has the warm-up's signature."""
    import subprocess
    import sys

    from tests.conftest import ROOT

    code = f"""
from pathlib import Path
from ocbf_traffic import kernel
from ocbf_traffic.config import load_scenario
from ocbf_traffic.runner import run
for name, ctrl in (("intersection", "ocbf"), ("roundabout", "sumo"), ("merging", "ocbf")):
    sc = load_scenario(name, ["demand.scale=4", "noise.position_std_m=0.1"], controller=ctrl,
                       duration=20.0, seed=2)
    run(sc, Path({str(tmp_path)!r}) / (name + ctrl))
many = {{n: len(f.signatures) for n, f in vars(kernel).items()
         if hasattr(f, "signatures") and len(f.signatures) > 1}}
print("MANY", many)
"""
    proc = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True,
                          text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "MANY {}" in proc.stdout, proc.stdout


def test_a_leader_that_took_another_branch_counts_until_it_clears_the_split():
    """At a roundabout split the vehicle ahead leaves the follower's lanes with its front;
    its rear is still at the split: it stays the follower's leader (gap measured as if the
    branches went straight on) until its front is diverge_clear_m past the split, and both
    implementations agree."""
    geom = load_geometry("roundabout", *SCENARIOS["roundabout"])
    table = PathTable.from_geometry(geom, diverge_clear_m=7.0)
    p, q, k = (int(i) for i in np.argwhere(np.isfinite(table.div_end_q))[0])
    e_p, e_q = table.div_end_p[p, q, k], table.div_end_q[p, q, k]

    def lane_at(path: int, x: float) -> tuple[int, float]:
        offs = {ln: off for ln, off in geom.paths[table.names[path]].lane_offsets.items()}
        ln = max((ln for ln, off in offs.items() if off <= x), key=offs.get)
        return table.lane_code[ln], x - offs[ln]

    for past, expect in ((3.0, True), (6.9, True), (7.5, False)):
        xf, xj = e_p - 10.0, e_q + past
        (lf, pf), (lj, pj) = lane_at(p, xf), lane_at(q, xj)
        path, lane = np.array([p, q]), np.array([lf, lj])
        lane_pos, x = np.array([pf, pj]), np.array([xf, xj])
        assert np.isnan(table.offsets[p, lj])  # the leader is on a lane of its own branch
        for impl in (rear_end_leaders, rear_end_leaders_loop):
            leader, gap = impl(table, path, lane, lane_pos, x, np.array([0]))
            if expect:
                assert leader[0] == 1 and gap[0] == pytest.approx(10.0 + past), impl
            else:
                assert leader[0] == -1, impl
