"""The compiled loops against independent oracles (tests/oracles.py), on random states and on
real SUMO steps; a rerun of a seed gives the same bits; each kernel has one signature."""

from __future__ import annotations

import numpy as np
import pytest

from ocbf_traffic.sim.traffic import PathTable, conflict_predecessors, cp_rows, rear_end_leaders
from tests.oracles import (
    builtin_geometry,
    conflict_predecessors_reference,
    ocbf_rows_np,
    ocbf_step_np,
    rear_end_leaders_loop,
)

#: Rerun by `make test` with numpy's SIMD dispatch reduced (see the Makefile).
pytestmark = pytest.mark.numerics

SCENARIOS = {"merging": (384.64, 50.0), "intersection": (300.0, 50.0),
             "roundabout": (250.0, 50.0)}


@pytest.fixture(scope="module", params=sorted(SCENARIOS))
def table(request) -> PathTable:
    cz, exit_m = SCENARIOS[request.param]
    return PathTable.from_geometry(builtin_geometry(request.param, cz, exit_m))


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


def test_the_planner_flags_what_unconstrained_rejects():
    """The coordinator relies on plan's ok flag to ask unconstrained for the message."""
    from ocbf_traffic.control.optimal import plan

    for L, v0, beta in (([1.0], [0.0], 0.0), ([0.0], [1.0], 1.0), ([np.nan], [1.0], 1.0),
                        ([1.0], [-1.0], 1.0), ([1.0], [1.0], -1.0)):
        assert not plan(np.array(L), np.array(v0), beta)[-1]


#: The rows are the same IEEE-rounded operations in the same order in numpy and in the
#: compiled loop (no ``**`` but squares and reciprocals, which numpy computes exactly), so
#: they agree to the last bit unless a compiler fuses a multiply-add (then by an ulp of the
#: operands, at most a few per row: a few 1e-13 for the metres and m/s here).
ROW_ATOL = 1e-12


def _recorded_steps(scenario: str, scale: float, tmp_path, monkeypatch, every: int = 5):
    """Run a real high-demand scenario and keep the arguments of every ``every``-th call of
    the controller's step kernel (queues, merges, curves and infeasible steps)."""
    from ocbf_traffic.control import controller
    from ocbf_traffic.control.barriers import Vehicles
    from ocbf_traffic.cosim.runner import run
    from ocbf_traffic.scenario.config import load_scenario

    calls, real = [], controller.ocbf_step

    def copy(a):  # an array or a named tuple of arrays (the step's tables), copied
        if isinstance(a, tuple):
            return type(a)(*(np.array(f, copy=True) for f in a))
        return np.array(a, copy=True) if isinstance(a, np.ndarray) else a

    def spy(*args):
        out = real(*args)
        if not len(args[1].pos):  # a step without CAVs (the oracle takes none)
            return out
        if len(calls) < 10_000 and (spy.n % every == 0):
            calls.append(([copy(a) for a in args], out))
        spy.n += 1
        return out

    def control_step(t, veh, cav, leader, gap, rows_i, rows_f, c):
        """The compiled control_step's composition in Python, with ocbf_step spied on."""
        rows = controller.conflict_rows(rows_i, rows_f)
        cavs, pairs, ok_ref = controller.step_inputs(t, veh, cav, leader, gap, rows, c)
        sol, margins, bits, p_top, groups, ok_qp = spy(veh, cavs, rows, pairs, c.limits,
                                                       c.params, c.weights)
        block, ints = controller.step_columns(len(veh.x), cavs, margins, veh.v, sol.u, sol.s,
                                              sol.status, bits)
        if ok_ref and ok_qp:
            controller.tally_step(cav, veh.veh, sol.status, groups, p_top, c.params,
                                  c.counts)
        return sol.u, block, ints, ok_ref, ok_qp

    def coordinate_control(t, x, v, a, path, veh, lane, rc, c):
        """The compiled coordinate_control's composition in Python, with the above."""
        from ocbf_traffic.control import coordinator

        idx, ne, nx, nc, rows_i, rows_f, gap = coordinator.relations_of(t, x, v, path, veh,
                                                                        lane, rc)
        if ne:
            e = idx[:ne]
            assert coordinator.store_plans(t, veh[e], x[e], v[e], c.exit_m[path[e]], c.beta,
                                           c.ref, True)
        k = ne + nx
        u, block, ints, ok_ref, ok_qp = control_step(
            t, Vehicles(x, v, a, path, veh), idx[k:k + nc], idx[k + nc:], gap, rows_i, rows_f,
            c)
        return idx, ne, nx, nc, u, block, ints, True, ok_ref, ok_qp, 0.5

    spy.n = 0
    monkeypatch.setattr(controller, "coordinate_control", coordinate_control)
    sc = load_scenario(scenario, [f"demand.scale={scale}"], controller="ocbf", duration=25.0,
                       seed=3)
    run(sc, tmp_path)
    return calls


@pytest.mark.parametrize("scenario,scale", [("intersection", 20.0), ("roundabout", 4.0),
                                            ("merging", 11.0)])
def test_compiled_step_matches_the_numpy_oracle_on_real_steps(scenario: str, scale: float,
                                                              tmp_path, monkeypatch):
    """Per recorded step: the rows of ocbf_rows against the numpy formulation (to
    :data:`ROW_ATOL`), and ocbf_step's control, status and active bits against the
    numpy CLF and the batch solver on those rows, and against piqp (to its 1e-6)."""
    from ocbf_traffic.control.barriers import ocbf_rows
    from ocbf_traffic.control.qp import QPStatus

    calls = _recorded_steps(scenario, scale, tmp_path, monkeypatch)
    # CAVs were controlled (every 5th step with CAVs: 297-306 CAV-steps in the roundabout's;
    # the warm-up's one-CAV call no longer passes the spy, which shifts the sample)
    assert sum(len(args[1].pos) for args, _ in calls) > 250
    lateral = 0
    for args, (sol, _, bits, _, groups, ok) in calls:
        assert ok
        got, want = ocbf_rows(*args[:6]), ocbf_rows_np(*args[:6])
        for g, w in zip(got, want, strict=True):
            np.testing.assert_allclose(g, w, rtol=0, atol=ROW_ATOL)
        ref = ocbf_step_np(*args)
        np.testing.assert_array_equal(sol.status, ref[2])
        np.testing.assert_allclose(sol.u, ref[0], rtol=0, atol=1e-12)
        np.testing.assert_allclose(sol.s, ref[1], rtol=1e-12, atol=1e-12)
        np.testing.assert_array_equal(bits, ref[3])
        np.testing.assert_array_equal(groups, ref[7])
        lateral += len(args[3].row)  # lateral rows in this step
        pq = ocbf_step_np(*args, "piqp")
        both = (sol.status == QPStatus.SOLVED) & (pq[2] == QPStatus.SOLVED)
        np.testing.assert_allclose(sol.u[both], pq[0][both], rtol=0, atol=1e-6)
    assert lateral > 0


def test_a_rerun_of_the_same_seed_gives_the_same_bits(tmp_path):
    """The OCBF arm is deterministic: the same seed twice, every Parquet column equal."""
    import pandas as pd

    from ocbf_traffic.cosim.runner import run
    from ocbf_traffic.scenario.config import load_scenario

    frames = []
    for k in range(2):
        sc = load_scenario("intersection", ["demand.scale=3"], controller="ocbf",
                           duration=40.0, seed=5)
        run(sc, tmp_path / str(k))
        frames.append({f: pd.read_parquet(tmp_path / str(k) / f"{f}.parquet")
                       for f in ("steps", "vehicles", "summary")})
    assert frames[0]["steps"]["u"].notna().sum() > 500
    for f in ("steps", "vehicles"):
        pd.testing.assert_frame_equal(frames[0][f], frames[1][f])
    timing = [c for c in frames[0]["summary"] if "wall" in c or c.endswith("_per_s")]
    pd.testing.assert_frame_equal(frames[0]["summary"].drop(columns=timing),
                                  frames[1]["summary"].drop(columns=timing))


def test_no_kernel_compiles_inside_the_step_loop(tmp_path):
    """A new signature (a read-only or differently typed argument) would compile inside the
    timed step loop: after runs of both arms, every compiled function of the package has
    only the signatures it had when the warm-ups (control's and the recorder's) ended."""
    import subprocess
    import sys

    from tests.conftest import ROOT

    code = f"""
import importlib, pkgutil
from pathlib import Path
import ocbf_traffic
from ocbf_traffic import control
from ocbf_traffic.scenario.config import load_scenario
from ocbf_traffic.cosim import recording, runner

def counts():
    out = {{}}
    for m in pkgutil.walk_packages(ocbf_traffic.__path__, "ocbf_traffic."):
        for n, f in vars(importlib.import_module(m.name)).items():
            if hasattr(f, "signatures") and getattr(f, "__module__", None) == m.name:
                out[m.name + "." + n] = len(f.signatures)
    return out

snap = {{}}
def after(warm):
    def wrapped(*a):
        warm(*a)
        snap.update(counts())
    return wrapped

control.warm_up = after(control.warm_up)
recording.Recorder._warm_up = after(recording.Recorder._warm_up)
new = {{}}
# merging-wet with piqp: a braking profile and the batch solver's kernels
for name, ctrl, extra in (("intersection", "ocbf", []), ("roundabout", "sumo", []),
                          ("merging", "ocbf", []),
                          ("merging-wet", "ocbf", ["ocbf.qp_solver=piqp", "ocbf.cbf=pacbf"])):
    sc = load_scenario(name, ["demand.scale=4", "noise.position_std_m=0.1", *extra],
                       controller=ctrl, duration=20.0, seed=2)
    runner.run(sc, Path({str(tmp_path)!r}) / (name + ctrl))
    new.update({{n: (snap.get(n, 0), c) for n, c in counts().items() if c > snap.get(n, 0)}})
print("SEEN", len(snap), "NEW", new)
"""
    proc = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True,
                          text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "NEW {}" in proc.stdout, proc.stdout
    assert int(proc.stdout.split("SEEN")[1].split()[0]) >= 20, proc.stdout


def test_a_fresh_process_compiles_nothing(tmp_path):
    """Every run is a fresh process (the CLI, each sweep and bench run): once the cache holds
    the kernels, a second process running both arms compiles nothing, not even the
    constructors numba does not cache itself (a StructRef's, ``Dict.empty`` from Python),
    which cost about 1 s of every run's start-up (:mod:`ocbf_traffic.kernel_args`)."""
    import subprocess
    import sys

    from tests.conftest import ROOT

    code = f"""
from pathlib import Path
from numba.core import event
from ocbf_traffic.scenario.config import load_scenario
from ocbf_traffic.cosim import runner

seen = event.RecordingListener()
event.register("numba:compile", seen)
for name, ctrl in (("merging", "ocbf"), ("roundabout", "sumo"), ("intersection", "ocbf")):
    sc = load_scenario(name, [], controller=ctrl, duration=10.0, seed=3)
    runner.run(sc, Path({str(tmp_path)!r}) / (name + ctrl))
print("COMPILED", sorted({{str(e.data["dispatcher"]) for _, e in seen.buffer if e.is_start}}))
"""
    runs = [subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True,
                           text=True, timeout=600) for _ in range(2)]  # the first fills the cache
    for proc in runs:
        assert proc.returncode == 0, proc.stderr[-2000:]
    assert "COMPILED []" in runs[1].stdout, runs[1].stdout


def test_a_leader_that_took_another_branch_counts_until_it_clears_the_split():
    """At a roundabout split the vehicle ahead leaves the follower's lanes with its front;
    its rear is still at the split: it stays the follower's leader (gap measured as if the
    branches went straight on) until its front is diverge_clear_m past where the branches
    are a car's width apart, and both implementations agree."""
    geom = builtin_geometry("roundabout", *SCENARIOS["roundabout"])
    table = PathTable.from_geometry(geom, diverge_clear_m=7.0)
    p, q, k = (int(i) for i in np.argwhere(np.isfinite(table.div_end_q))[0])
    e_p, e_q = table.div_end_p[p, q, k], table.div_end_q[p, q, k]
    # the exit and the ring lanes: 1.8 m apart 4-5 m past the split (sampled at 0.1 m)
    apart = table.div_clear[p, q, k] - 7.0
    assert 3.0 < apart < 6.0

    def lane_at(path: int, x: float) -> tuple[int, float]:
        offs = {ln: off for ln, off in geom.paths[table.names[path]].lane_offsets.items()}
        ln = max((ln for ln, off in offs.items() if off <= x), key=offs.get)
        return table.lane_code[ln], x - offs[ln]

    for past, expect in ((3.0, True), (apart + 6.9, True), (apart + 7.5, False)):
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


def test_the_warm_up_control_args_have_a_controllers_types():
    """controller.warm_up loads the step's kernels with a ControlArgs of one vehicle: its
    fields (arrays and the named tuples that group them) have the types of a real
    controller's, so the warm-up loads the signatures the runs use, on both QP paths."""
    import numba

    from ocbf_traffic.control import controller
    from ocbf_traffic.cosim.runner import demand_of, geometry_of, make_controller
    from ocbf_traffic.scenario.config import load_scenario

    for name, extra in (("intersection", []), ("merging-wet", ["ocbf.qp_solver=piqp"])):
        sc = load_scenario(name, extra, controller="ocbf", duration=10.0, seed=1)
        geom = geometry_of(sc)
        table = PathTable.from_geometry(geom, diverge_clear_m=sc.vehicle.length_m + 2.0)
        ctl = make_controller(sc, geom, table, demand_of(sc, geom))
        assert numba.typeof(ctl._control) == numba.typeof(controller._warm_control_args())
