"""The physical part of the crossing order (coordinator.commit_order): its stated invariants
on random states (hypothesis), over several steps of the same vehicles."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from ocbf_traffic.control.coordinator import COMMIT_BASE, commit_order, new_commits

DECEL = 3.0
N_CP, N_J = 6, 2
#: per CP: its junction and how far before it two cars touch
CP_JUNCTION = np.array([0, 0, 0, 1, 1, 1, 0])
CP_TOUCH = np.array([2.0, 2.6, 0.9, 5.0, 2.2, np.nan, 0.0])


def _state(draw):
    n = draw(st.integers(1, 8))
    veh = np.arange(n, dtype=np.int64) * 3 + 1  # demand indices, not positions
    rows = []
    for i in range(n):
        cps = draw(st.lists(st.integers(0, N_CP - 1), min_size=1, max_size=4, unique=True))
        rows += [(i, c) for c in cps]
    r_veh = np.array([r[0] for r in rows], dtype=np.int64)
    r_cp = np.array([r[1] for r in rows], dtype=np.int64)
    x = np.array(draw(st.lists(st.floats(0, 100), min_size=n, max_size=n)))
    v = np.array(draw(st.lists(st.floats(0, 15), min_size=n, max_size=n)))
    r_d = np.array(draw(st.lists(st.floats(-10, 80), min_size=len(rows), max_size=len(rows))))
    key = np.array(draw(st.lists(st.floats(0, 1000), min_size=len(rows), max_size=len(rows))))
    # a lane chain: vehicle i may follow some vehicle before it (no cycles)
    leader = np.array([draw(st.integers(-1, i - 1)) if i else -1 for i in range(n)],
                      dtype=np.int64)
    return veh, r_veh, r_cp, r_d, key, x, v, leader


def _committed_by_physics(r_d, r_cp, v, r_veh):
    c = np.nan_to_num(CP_TOUCH[r_cp], nan=0.0)
    return (r_d <= 0.0) | (r_d - c < v[r_veh] ** 2 / (2 * DECEL))


@st.composite
def states(draw):
    first = _state(draw)
    # a second step of the same vehicles: they moved on (d down by up to 5 m), their keys
    # were re-drawn (a late change of keys), speeds changed
    veh, r_veh, r_cp, r_d, key, x, v, leader = first
    dd = np.array(draw(st.lists(st.floats(0, 5), min_size=len(r_d), max_size=len(r_d))))
    key2 = np.array(draw(st.lists(st.floats(0, 1000), min_size=len(key), max_size=len(key))))
    v2 = np.array(draw(st.lists(st.floats(0, 15), min_size=len(v), max_size=len(v))))
    return first, (r_d - dd, key2, x + 5.0, v2)


def _run(commits, veh, r_veh, r_cp, r_d, key, x, v, leader):
    k = key.copy()
    followers = np.arange(x.shape[0], dtype=np.int64)
    is_cav = np.ones(veh.max() + 1, dtype=np.bool_)
    commit_order(k, r_veh, r_cp, r_d, veh, is_cav, x, v, followers, leader, CP_TOUCH,
                 CP_JUNCTION, N_J, DECEL, commits, np.zeros(N_CP + 1, dtype=np.bool_))
    return k


def _check(k, key, veh, r_veh, r_cp, r_d, v, leader):
    committed = k < COMMIT_BASE / 2
    # every vehicle that cannot stop before one of a junction's CPs is committed there
    phys = _committed_by_physics(r_d, r_cp, v, r_veh)
    for r in np.flatnonzero(phys):
        same = (r_veh == r_veh[r]) & (CP_JUNCTION[r_cp] == CP_JUNCTION[r_cp[r]])
        assert committed[same].all()
    # one place per vehicle and junction: the order is the same at every CP of a junction
    for r in range(k.shape[0]):
        same = (r_veh == r_veh[r]) & (CP_JUNCTION[r_cp] == CP_JUNCTION[r_cp[r]])
        assert (committed[same] == committed[r]).all()
        if committed[r]:
            assert (k[same] == k[r]).all()
    # committed rows before the others at every CP; the others keep their keys
    for c in range(N_CP):
        at = r_cp == c
        if committed[at].any() and (~committed[at]).any():
            assert k[at][committed[at]].max() < k[at][~committed[at]].min()
    assert (k[~committed] == key[~committed]).all()
    # a committed vehicle's lane leaders are committed before it at that junction
    for r in np.flatnonzero(committed):
        i, j = r_veh[r], CP_JUNCTION[r_cp[r]]
        ld = leader[i]
        while ld >= 0:
            lr = np.flatnonzero((r_veh == ld) & (CP_JUNCTION[r_cp] == j))
            if lr.shape[0]:
                assert k[lr[0]] < k[r]
            ld = leader[ld]
    return committed


@settings(max_examples=300, deadline=None)
@given(states())
def test_commit_order_invariants_over_two_steps(s):
    (veh, r_veh, r_cp, r_d, key, x, v, leader), (r_d2, key2, x2, v2) = s
    commits = new_commits()
    k1 = _run(commits, veh, r_veh, r_cp, r_d, key, x, v, leader)
    c1 = _check(k1, key, veh, r_veh, r_cp, r_d, v, leader)
    k2 = _run(commits, veh, r_veh, r_cp, r_d2, key2, x2, v2, leader)
    c2 = _check(k2, key2, veh, r_veh, r_cp, r_d2, v2, leader)
    # once committed, always committed, at the same place, whatever the new keys say
    assert c2[c1].all()
    assert (k2[c1] == k1[c1]).all()
    # the rows that committed in the second step come after those of the first
    new = c2 & ~c1
    if new.any() and c1.any():
        for c in range(N_CP):
            a, b = c1 & (r_cp == c), new & (r_cp == c)
            if a.any() and b.any():
                assert k2[a].max() < k2[b].min()


def test_a_vehicle_that_comes_back_is_not_committed_any_more():
    """A route that brings a vehicle back to a junction: further back on its path than where
    it committed, it can stop again, and its old place is dropped."""
    commits = new_commits()
    veh, r_veh, r_cp = np.array([5]), np.array([0]), np.array([0])
    lead = np.array([-1])
    k = _run(commits, veh, r_veh, r_cp, np.array([1.0]), np.array([10.0]), np.array([90.0]),
             np.array([10.0]), lead)
    assert k[0] < COMMIT_BASE / 2
    k = _run(commits, veh, r_veh, r_cp, np.array([60.0]), np.array([10.0]), np.array([3.0]),
             np.array([5.0]), lead)
    assert k[0] == 10.0
