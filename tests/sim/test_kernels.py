"""The traffic kernels (sim.traffic) against independent oracles (tests/oracles.py) on random
states: rear-end leaders, conflict predecessors, leaders past a split or off their path. The
controller's step: tests/control/test_step_oracle.py; the loop's compilation:
tests/cosim/test_compiled.py."""

from __future__ import annotations

import numpy as np
import pytest

from ocbf_traffic.sim.traffic import PathTable, conflict_predecessors, cp_rows, rear_end_leaders
from tests.oracles import (
    builtin_geometry,
    conflict_predecessors_reference,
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
    n_lanes = table.lanes.offsets.shape[1] - 1
    path = rng.integers(0, len(table.names), n)
    lane = np.empty(n, dtype=np.int64)
    for i, p in enumerate(path):
        on = np.flatnonzero(np.isfinite(table.lanes.offsets[p, :n_lanes]))
        lane[i] = rng.choice(on) if rng.random() > 0.05 else rng.integers(0, n_lanes + 1)
    lane_pos = rng.uniform(0.0, 120.0, n)
    if n > 4:  # exact ties in position
        lane_pos[1], lane[1], path[1] = lane_pos[0], lane[0], path[0]
        lane_pos[3] = lane_pos[2]
    x = table.locate(path, lane, lane_pos)  # also on another lane of a path's edge
    if rng.random() < 0.5:  # as the controller computes it: NaN off the path's own lanes
        lane_pos = np.where(np.isfinite(table.lanes.offsets[path, lane]), lane_pos, np.nan)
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


def test_a_leader_that_took_another_branch_counts_until_it_clears_the_split():
    """At a roundabout split the vehicle ahead leaves the follower's lanes with its front;
    its rear is still at the split: it stays the follower's leader (gap measured as if the
    branches went straight on) until its front is diverge_clear_m past where the branches
    are a car's width apart, and both implementations agree."""
    geom = builtin_geometry("roundabout", *SCENARIOS["roundabout"])
    table = PathTable.from_geometry(geom, diverge_clear_m=7.0)
    p, q, k = (int(i) for i in np.argwhere(np.isfinite(table.shared.div_end_q))[0])
    e_p, e_q = table.shared.div_end_p[p, q, k], table.shared.div_end_q[p, q, k]
    # the exit and the ring lanes: 1.8 m apart 4-5 m past the split (sampled at 0.1 m)
    apart = table.shared.div_clear[p, q, k] - 7.0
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
        assert np.isnan(table.lanes.offsets[p, lj])  # the leader is on a lane of its own branch
        for impl in (rear_end_leaders, rear_end_leaders_loop):
            leader, gap = impl(table, path, lane, lane_pos, x, np.array([0]))
            if expect:
                assert leader[0] == 1 and gap[0] == pytest.approx(10.0 + past), impl
            else:
                assert leader[0] == -1, impl


def test_an_hdv_off_its_path_is_the_leader_on_the_lane_it_is_on() -> None:
    """An HDV standing on a CAV's lane that is not its own path's (SUMO moved it there, it
    waits to change back) is that CAV's rear-end leader; as a follower it has none."""
    from ocbf_traffic.sim.traffic import PathTable, rear_end_leaders
    from tests.oracles import builtin_geometry

    tb = PathTable.from_geometry(builtin_geometry("intersection", 300.0, 50.0))
    p, q = tb.code["Win_Eout"], tb.code["Win_Nout"]  # Win_1 straight, Win_2 left
    ln = tb.lane_code["Win_1"]
    assert np.isfinite(tb.lanes.offsets[p, ln]) and not np.isfinite(tb.lanes.offsets[q, ln])
    path, lane = np.array([p, q]), np.array([ln, ln])
    lane_pos = np.array([100.0, 150.0])
    x = tb.locate(path, lane, lane_pos)
    leader, gap = rear_end_leaders(tb, path, lane, lane_pos, x, np.array([0, 1]))
    assert leader[0] == 1 and gap[0] == pytest.approx(50.0)
    assert leader[1] == -1
