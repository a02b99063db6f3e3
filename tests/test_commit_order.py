"""The physical part of the crossing order (coordinator.commit_order): its stated invariants
on random states (hypothesis), over two steps of the same vehicles."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from ocbf_traffic.control.coordinator import COMMIT_BASE, commit_order, new_commits

DECEL = 3.0
BRAKE = 6.0  # |u_min|: where the order gives way to physics
REACH = 7.0  # a car's length and 2 m
N_CP = 6
#: per CP: how far before it two cars touch (NaN: none given)
CP_TOUCH = np.array([2.0, 2.6, 0.9, 5.0, 2.2, np.nan, 0.0])
NO_ARRIVAL = np.zeros(N_CP + 1, dtype=np.bool_)


@st.composite
def states(draw):
    """Vehicles with rows at CPs along their paths (distances from their entries), a lane
    chain (each may follow one before it), and a second step: every vehicle moved on by
    up to 5 m, its speed and every key re-drawn (a late change of the keys)."""
    n = draw(st.integers(1, 8))
    veh = np.arange(n, dtype=np.int64) * 3 + 1  # demand indices, not positions
    rows = []
    for i in range(n):
        cps = draw(st.lists(st.integers(0, N_CP - 1), min_size=1, max_size=4, unique=True))
        Ls = draw(st.lists(st.floats(5, 120), min_size=len(cps), max_size=len(cps)))
        rows += [(i, c, L) for c, L in zip(cps, sorted(Ls), strict=True)]
    r_veh = np.array([r[0] for r in rows], dtype=np.int64)
    r_cp = np.array([r[1] for r in rows], dtype=np.int64)
    r_L = np.array([r[2] for r in rows])
    x = np.array(draw(st.lists(st.floats(0, 125), min_size=n, max_size=n)))
    v = np.array(draw(st.lists(st.floats(0, 15), min_size=n, max_size=n)))
    key = np.array(draw(st.lists(st.floats(0, 1000), min_size=len(rows), max_size=len(rows))))
    leader = np.array([draw(st.integers(-1, i - 1)) if i else -1 for i in range(n)],
                      dtype=np.int64)
    dx = np.array(draw(st.lists(st.floats(0, 5), min_size=n, max_size=n)))
    v2 = np.array(draw(st.lists(st.floats(0, 15), min_size=n, max_size=n)))
    key2 = np.array(draw(st.lists(st.floats(0, 1000), min_size=len(rows), max_size=len(rows))))
    return veh, r_veh, r_cp, r_L, leader, (x, v, key), (x + dx, v2, key2)


def _run(commits, veh, r_veh, r_cp, r_L, x, v, key, leader):
    k = key.copy()
    is_cav = np.ones(veh.max() + 1, dtype=np.bool_)
    commit_order(k, r_veh, r_cp, r_L, r_L - x[r_veh], veh, is_cav, v,
                 np.arange(x.shape[0], dtype=np.int64), leader, CP_TOUCH, N_CP + 1, DECEL,
                 BRAKE, REACH, commits, NO_ARRIVAL)
    return k


def _check(k, key, r_veh, r_cp, r_L, x, v, leader):
    committed = k < COMMIT_BASE / 2
    d = r_L - x[r_veh]
    touch = np.nan_to_num(CP_TOUCH[r_cp], nan=0.0)
    phys = (d <= 0.0) | (d - touch < v[r_veh] ** 2 / (2 * DECEL))
    assert committed[phys].all()  # whoever cannot stop before a point is committed there
    # ... and at the CPs just after it, where it could not wait clear of its area
    for r in np.flatnonzero(phys):
        after = ((r_veh == r_veh[r]) & (r_L > r_L[r])
                 & (r_L - r_L[r] < REACH + touch))
        assert committed[after].all()
    # committed rows before the others at every CP; the others keep their keys
    for c in range(N_CP):
        at = r_cp == c
        if committed[at].any() and (~committed[at]).any():
            assert k[at][committed[at]].max() < k[at][~committed[at]].min()
    assert (k[~committed] == key[~committed]).all()
    # a committed CAV's lane leaders are before it at every CP they share with it
    for r in np.flatnonzero(committed):
        ld = leader[r_veh[r]]
        while ld >= 0:
            lr = np.flatnonzero((r_veh == ld) & (r_cp == r_cp[r]))
            if not lr.shape[0]:
                break
            assert k[lr[0]] < k[r]
            ld = leader[ld]
    return committed


@settings(max_examples=400, deadline=None)
@given(states())
def test_commit_order_invariants_over_two_steps(s):
    veh, r_veh, r_cp, r_L, leader, (x, v, key), (x2, v2, key2) = s
    commits = new_commits()
    k1 = _run(commits, veh, r_veh, r_cp, r_L, x, v, key, leader)
    c1 = _check(k1, key, r_veh, r_cp, r_L, x, v, leader)
    k2 = _run(commits, veh, r_veh, r_cp, r_L, x2, v2, key2, leader)
    c2 = _check(k2, key2, r_veh, r_cp, r_L, x2, v2, leader)
    # once committed, always committed, at the same place (the lane chain is the same in
    # both steps, so no leader moved a place), whatever the new keys say
    assert c2[c1].all()
    d2 = r_L - x2[r_veh]
    touch = np.nan_to_num(CP_TOUCH[r_cp], nan=0.0)
    stops = (d2 > 0.0) & (d2 - touch >= v2[r_veh] ** 2 / (2 * BRAKE))  # even at BRAKE
    forced = c2 & ~c1 & ~stops & (d2 > 0.0)  # committed now, already unable to stop

    def chain(a: int, b: int) -> bool:  # vehicle a is a lane leader (chain) of vehicle b
        ld = leader[b]
        while ld >= 0:
            if ld == a:
                return True
            ld = leader[ld]
        return False

    # a place only moves earlier, and only for a lane leader of a CAV that gave way to
    # physics; the rows that committed in the second step come after those of the first at
    # each CP, but for a lane leader placed before its committed follower and for a CAV
    # that could no longer stop (before those that still could)
    assert (k2[c1] <= k1[c1]).all()
    for q in np.flatnonzero(c1 & (k2 != k1)):
        assert any(chain(r_veh[q], r_veh[r]) for r in np.flatnonzero(forced & (r_cp == r_cp[q])))
    for c in range(N_CP):
        a, b = c1 & (r_cp == c), c2 & ~c1 & (r_cp == c)
        if a.any() and b.any():
            for r in np.flatnonzero(b):
                for q in [q for q in np.flatnonzero(a) if k2[q] > k2[r]]:
                    gave_way = [f for f in np.flatnonzero(forced & (r_cp == c))
                                if f == r or chain(r_veh[r], r_veh[f])]
                    assert chain(r_veh[r], r_veh[q]) or (stops[q] and gave_way)


def test_a_cav_that_comes_in_ahead_of_a_committed_one_goes_just_before_it():
    """A CAV merged into the lane ahead of a committed one (cologne3, README): it now takes
    a place just before the follower, which keeps its own, ahead of the CAVs still free."""
    commits = new_commits()
    veh, r_veh, r_cp = np.array([1, 2, 3]), np.array([0, 1, 2]), np.array([0, 0, 0])
    r_L, key = np.array([92.0, 90.0, 135.0]), np.array([10.0, 5.0, 1.0])
    # step 1: vehicle 0 committed (2 m to go at 8 m/s), 1 and 2 can still stop
    k1 = _run(commits, veh, r_veh, r_cp, r_L, np.array([90.0, 60.0, 95.0]),
              np.array([8.0, 3.0, 3.0]), key, np.array([-1, -1, -1]))
    assert k1[0] < COMMIT_BASE / 2 and k1[1] == 5.0 and k1[2] == 1.0
    # step 2: vehicle 2 came in ahead of 0 in its lane
    k2 = _run(commits, veh, r_veh, r_cp, r_L, np.array([90.5, 61.0, 96.0]),
              np.array([8.0, 3.0, 3.0]), key, np.array([2, -1, -1]))
    assert k2[0] == k1[0]
    assert k2[2] < k2[0] < k2[1]
    assert k2[0] - k2[2] < 1.0  # before nobody who committed earlier


def test_a_vehicle_that_comes_back_is_not_committed_any_more():
    """A route that brings a vehicle back to a point: further from it than where it
    committed, it can stop again, and its old place is dropped."""
    commits = new_commits()
    veh, r_veh, r_cp, r_L = np.array([5]), np.array([0]), np.array([0]), np.array([91.0])
    lead = np.array([-1])
    k = _run(commits, veh, r_veh, r_cp, r_L, np.array([90.0]), np.array([10.0]),
             np.array([10.0]), lead)
    assert k[0] < COMMIT_BASE / 2
    k = _run(commits, veh, r_veh, r_cp, r_L, np.array([3.0]), np.array([5.0]),
             np.array([10.0]), lead)
    assert k[0] == 10.0


def test_a_point_just_past_a_committed_one_is_committed_too():
    """Committed at a crossing, a CAV also commits at a point 4 m further on (it could not
    wait there clear of the first area), not at one 30 m further on."""
    commits = new_commits()
    veh, r_veh = np.array([1]), np.array([0, 0, 0])
    r_cp, r_L = np.array([0, 2, 4]), np.array([50.0, 54.0, 80.0])
    k = _run(commits, veh, r_veh, r_cp, r_L, np.array([47.0]), np.array([6.0]),
             np.array([1.0, 1.0, 1.0]), np.array([-1]))
    assert (k[:2] < COMMIT_BASE / 2).all() and k[2] == 1.0


def test_a_cav_that_appears_unable_to_stop_goes_before_committed_ones_that_can():
    """A CAV inserted 10 m before a merge at 13 m/s (a map's approach shorter than the
    zone) cannot stop even at BRAKE: it goes before a CAV committed there earlier that
    still can (12 m away at 6.8 m/s), after one that cannot either, and the order counts
    that it gave way to physics."""
    from ocbf_traffic.control.coordinator import PHYSICS_KEY

    commits = new_commits()
    veh, r_veh, r_cp = np.array([1, 2, 3]), np.array([0, 1, 2]), np.array([3, 3, 3])
    r_L, key = np.array([40.0, 40.0, 40.0]), np.array([1.0, 2.0, 3.0])
    none = np.array([-1, -1, -1])
    # step 1: vehicles 0 and 1 commit (at DECEL), vehicle 2 is not there yet (far back)
    x1, v1 = np.array([37.5, 28.0, -200.0]), np.array([6.0, 6.8, 13.0])
    k1 = _run(commits, veh, r_veh, r_cp, r_L, x1, v1, key, none)
    assert k1[0] < k1[1] < COMMIT_BASE / 2 and k1[2] == 3.0
    assert PHYSICS_KEY not in commits
    # step 2: vehicle 2 appears 10 m before the point at 13 m/s
    x2 = np.array([38.1, 28.7, 30.0])
    v2 = np.array([6.0, 6.8, 13.0])
    k2 = _run(commits, veh, r_veh, r_cp, r_L, x2, v2, key, none)
    assert k2[0] < k2[2] < k2[1]   # after the one that cannot stop, before the one that can
    assert commits[PHYSICS_KEY] == 1.0
    # the next step keeps that order and counts nothing new
    k3 = _run(commits, veh, r_veh, r_cp, r_L, x2 + 0.5, v2, key, none)
    assert (k3 == k2).all() and commits[PHYSICS_KEY] == 1.0
