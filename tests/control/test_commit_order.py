"""The physical part of the crossing order (coordinator.commit_order): its stated invariants
on random states (hypothesis), over two steps of the same vehicles."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ocbf_traffic.control.coordinator import (
    COMMIT_BASE,
    PHYSICS_KEY,
    Vehicles,
    commit_order,
    new_commits,
    relations_args,
)
from ocbf_traffic.sim.traffic import CPRows, empty_tables

DECEL = 3.0
BRAKE = 6.0  # |u_min|: where the order gives way to physics
N_CP = 6
#: per CP: how far before it two cars touch (NaN: none given)
CP_TOUCH = np.array([2.0, 2.6, 0.9, 5.0, 2.2, np.nan, 0.0])
NO_ARRIVAL = np.zeros(N_CP + 1, dtype=np.bool_)
#: per CP: its junction (two junctions in the zone)
CP_JUNCTION = np.array([0, 0, 0, 1, 1, 1, 0])
#: the CP table of the kernels (one path: only the per-CP-code columns matter)
CPS = empty_tables()[2]._replace(touch=CP_TOUCH, junction=CP_JUNCTION)


def _step(r_veh, r_cp, d, veh, x, v) -> tuple[CPRows, Vehicles]:
    """A step's (vehicle, CP) rows (``d`` to go; slots, distances and branches unused) and
    its vehicles (demand indices ``veh``, at ``x`` and ``v``)."""
    zeros = np.zeros(r_veh.shape[0], dtype=np.int64)
    return (CPRows(r_veh, zeros, r_cp, np.full(d.shape[0], np.nan), d, zeros),
            Vehicles(veh, np.zeros(veh.shape[0], dtype=np.int64), x, v))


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
    rows, vs = _step(r_veh, r_cp, r_L - x[r_veh], veh, x, v)
    commit_order(k, rows, vs, np.arange(x.shape[0], dtype=np.int64), leader,
                 relations_args(is_cav.shape[0], 2, is_cav=is_cav, cps=CPS, commits=commits,
                                commit_decel=DECEL, decel=BRAKE, cp_arrival=NO_ARRIVAL))
    return k


def _chain(leader, a: int, b: int) -> bool:
    """Whether vehicle ``a`` is a lane leader (chain) of vehicle ``b``."""
    ld = leader[b]
    while ld >= 0:
        if ld == a:
            return True
        ld = leader[ld]
    return False


def _check(k, key, r_veh, r_cp, r_L, x, v, leader):
    """The invariants of one step; returns, per (vehicle, junction), whether it is
    committed there and its place."""
    n = x.shape[0]
    d = r_L - x[r_veh]
    touch = np.nan_to_num(CP_TOUCH[r_cp], nan=0.0)
    phys = (d <= 0.0) | (d - touch < v[r_veh] ** 2 / (2 * DECEL))
    r_j = CP_JUNCTION[r_cp]
    committed = np.zeros((n, 2), dtype=bool)
    committed[r_veh[k < COMMIT_BASE / 2], r_j[k < COMMIT_BASE / 2]] = True
    # whoever cannot stop before a point is committed at its junction ...
    assert committed[r_veh[phys], r_j[phys]].all()
    # ... at every CP of that junction, by one place; the others keep their keys
    place = np.full((n, 2), np.nan)
    for i, j in zip(*np.nonzero(committed), strict=True):
        ki = k[(r_veh == i) & (r_j == j)]
        assert (ki < COMMIT_BASE / 2).all() and (ki == ki[0]).all()
        place[i, j] = ki[0] - COMMIT_BASE
    rc = committed[r_veh, r_j]
    assert (k[~rc] == key[~rc]).all()
    for c in range(N_CP):  # committed rows before the others at every CP
        at = r_cp == c
        if rc[at].any() and (~rc[at]).any():
            assert k[at][rc[at]].max() < k[at][~rc[at]].min()
    # a committed CAV's lane leaders that cross that junction are committed there, before it
    for i, j in zip(*np.nonzero(committed), strict=True):
        ld = leader[i]
        while ld >= 0 and (r_j[r_veh == ld] == j).any():
            assert committed[ld, j] and place[ld, j] < place[i, j]
            ld = leader[ld]
    return committed, place


@pytest.mark.slow
@settings(max_examples=400, deadline=None)
@given(states())
def test_commit_order_invariants_over_two_steps(s):
    veh, r_veh, r_cp, r_L, leader, (x, v, key), (x2, v2, key2) = s
    commits = new_commits()
    k1 = _run(commits, veh, r_veh, r_cp, r_L, x, v, key, leader)
    c1, p1 = _check(k1, key, r_veh, r_cp, r_L, x, v, leader)
    k2 = _run(commits, veh, r_veh, r_cp, r_L, x2, v2, key2, leader)
    c2, p2 = _check(k2, key2, r_veh, r_cp, r_L, x2, v2, leader)
    # once committed, always; a place only moves earlier, whatever the new keys say
    assert c2[c1].all()
    assert (p2[c1] <= p1[c1]).all()
    # who committed in the second step unable to stop at BRAKE before one of its CPs there:
    # the physics exception
    d2 = r_L - x2[r_veh]
    touch = np.nan_to_num(CP_TOUCH[r_cp], nan=0.0)
    stops = (d2 > 0.0) & (d2 - touch >= v2[r_veh] ** 2 / (2 * BRAKE))
    r_j = CP_JUNCTION[r_cp]
    forced = np.zeros_like(c1)
    forced[r_veh[~stops], r_j[~stops]] = True
    forced &= c2 & ~c1

    def gave_way(i: int, j: int) -> bool:  # forced, or a lane leader of a forced CAV
        return forced[i, j] or any(_chain(leader, i, f) for f in np.flatnonzero(forced[:, j]))

    # a place that moved: physics, or a lane leader of one whose place moved before it
    for i, j in zip(*np.nonzero(c1 & (p2 != p1)), strict=True):
        assert gave_way(i, j)
    # the CAVs committed in the second step come after those of the first, but for a lane
    # leader of one of those, and for a CAV that gave way to physics (or its leaders)
    for i, j in zip(*np.nonzero(c2 & ~c1), strict=True):
        for q in np.flatnonzero(c1[:, j] & (p2[:, j] > p2[i, j])):
            assert _chain(leader, i, q) or gave_way(i, j)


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


def test_a_cav_committed_at_one_point_goes_by_its_place_at_every_point_of_the_junction():
    """Committed at a crossing, a CAV goes by its place at every CP of that junction, also at
    one 30 m further on (the order of cologne3's cluster and of ingolstadt21's 30503246
    held cycles when each point had its own, README); not at the next junction's CPs."""
    commits = new_commits()
    veh, r_veh = np.array([1, 2]), np.array([0, 0, 0, 0, 1])
    r_cp, r_L = np.array([0, 2, 6, 4, 6]), np.array([50.0, 54.0, 80.0, 120.0, 40.0])
    k = _run(commits, veh, r_veh, r_cp, r_L, np.array([47.0, 10.0]), np.array([6.0, 2.0]),
             np.array([1.0, 1.0, 1.0, 1.0, 0.5]), np.array([-1, -1]))
    assert (k[:3] == k[0]).all() and k[0] < COMMIT_BASE / 2
    assert k[3] == 1.0  # CP 4 is the next junction's
    assert k[4] == 0.5  # the other can still stop: it follows, by its key


def test_a_cav_that_appears_unable_to_stop_goes_before_committed_ones_that_can():
    """A CAV inserted 10 m before a merge at 13 m/s (a map's approach shorter than the
    zone) cannot stop even at BRAKE: it goes before a CAV committed there earlier that
    still can (12 m away at 6.8 m/s), after one that cannot either, and the order counts
    that it gave way to physics."""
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


def test_a_cav_that_commits_past_a_point_goes_before_those_still_coming():
    """On cologne8 a CAV 9 m past a merge and one 13 m before it committed in the same step
    (the steps before had HDVs, ordered by their own rule): the one past goes first, and
    the other keeps its lateral predecessor until it merges. One past the point that commits
    after another took its place there goes before it too (physics)."""
    veh, r_veh, r_cp = np.array([1, 2]), np.array([0, 1]), np.array([3, 3])
    r_L, none = np.array([100.0, 47.0]), np.array([-1, -1])
    x, v = np.array([109.0, 34.4]), np.array([8.3, 8.4])
    k = _run(new_commits(), veh, r_veh, r_cp, r_L, x, v, np.array([30.0, 20.0]), none)
    assert k[0] < k[1] < COMMIT_BASE / 2
    commits = new_commits()
    k1 = _run(commits, veh, r_veh, r_cp, r_L, np.array([-50.0, 34.4]), v,
              np.array([30.0, 20.0]), none)
    assert k1[1] < COMMIT_BASE / 2 < k1[0]  # only the second is committed
    k2 = _run(commits, veh, r_veh, r_cp, r_L, x, v, np.array([30.0, 20.0]), none)
    assert k2[0] < k2[1] and commits[PHYSICS_KEY] == 1.0


def test_a_circle_of_waits_across_junctions_is_broken_where_the_waiter_is_nearer():
    """cologne3's cluster (a zone of three junctions), as the order stood: A 0.4 m before a
    merge X (junction 0) waits for B, past it; B at Y (junction 1) for C; C at Z (junction
    1) for D, past it; D 8.6 m before a merge W (junction 2) for A, 53.8 m from it. All
    stand. D commits at W's junction, before A (which can stop before W and is further);
    the circle is counted. Not at a pure merge; no circle, one that moves or one within a
    single junction: nothing."""
    from ocbf_traffic.control.coordinator import CYCLE_KEY, break_wait_cycles

    veh = np.array([10, 11, 12, 13])  # demand indices of A, B, C, D
    # rows grouped by vehicle: (vehicle, CP code, d)
    rows = [(0, 0, 0.4), (0, 3, 53.8), (1, 0, -7.2), (1, 1, 34.3), (2, 1, 28.1),
            (2, 2, 34.0), (3, 2, -13.8), (3, 3, 8.6)]
    r_veh = np.array([r[0] for r in rows], dtype=np.int64)
    r_cp = np.array([r[1] for r in rows], dtype=np.int64)
    r_d = np.array([r[2] for r in rows])
    pred = np.full(len(rows), -1, dtype=np.int64)
    pred[0], pred[3], pred[5], pred[7] = 2, 4, 6, 1  # A<-B at X, B<-C at Y, C<-D at Z, D<-A at W
    touch = np.array([2.0, 3.0, 2.0, 5.0, 0.0])
    junction = np.array([0, 1, 1, 2, 0])
    is_cav = np.ones(20, dtype=np.bool_)
    merges = np.zeros(5, dtype=np.bool_)
    commits = new_commits()

    def broken(commits, junction=junction, v=None) -> int:  # (v None: all stand)
        rows, vs = _step(r_veh, r_cp, r_d, veh, np.zeros(4), np.zeros(4) if v is None else v)
        return break_wait_cycles(pred, rows, vs, np.full(4, -1, np.int64), relations_args(
            20, 3, is_cav=is_cav, cps=empty_tables()[2]._replace(touch=touch, junction=junction),
            cp_arrival=merges, commits=commits))

    assert broken(commits) == 1
    assert 13 * 3 + 2 in commits and commits[CYCLE_KEY] == 1.0
    assert len([k for k in commits if k >= 0]) == 1  # D at junction 2 only
    # at a pure merge the order is the arrival sequence: the next best point, B before C
    # at Y (C is still outside Y's area)
    merges[3] = True
    commits3 = new_commits()
    assert broken(commits3) == 1
    assert 11 * 3 + 1 in commits3
    # a circle within one junction is that junction's rules' business
    assert broken(new_commits(), junction=np.zeros(5, np.int64)) == 0
    # without D's wait for A there is no circle; nor while one of them moves
    merges[3] = False
    pred[7] = -1
    commits2 = new_commits()
    assert broken(commits2) == 0 and len(commits2) == 0
    pred[7] = 1
    assert broken(commits2, v=np.array([0.0, 0.0, 0.5, 0.0])) == 0


@settings(max_examples=200, deadline=None)
@given(s=states())
def test_no_vehicle_is_ordered_before_its_lane_leader_at_a_point(s):
    """keep_lane_order on random keys (as places may leave them): at every point the lane
    leader has still ahead, the follower's key is after the leader's, along whole chains;
    elsewhere, and wherever the order already held, the keys are as they were."""
    from ocbf_traffic.control.coordinator import keep_lane_order

    veh, r_veh, r_cp, r_L, leader, (x, v, key), _ = s
    d = r_L - x[r_veh]
    rows, _ = _step(r_veh, r_cp, d, veh, x, v)
    k = key.copy()
    keep_lane_order(k, rows, leader)
    for r in range(len(k)):
        i = r_veh[r]
        same = [q for q in range(len(k)) if r_veh[q] == leader[i] and r_cp[q] == r_cp[r]
                and d[q] > 0] if leader[i] >= 0 and d[r] > 0 else []
        if same:
            assert k[r] > k[same[0]]
            assert k[r] == key[r] or k[r] == k[same[0]] + 1e-6
        else:
            assert k[r] == key[r]


def test_a_circle_through_a_queue_is_broken_at_a_head_and_a_stale_place_given_up():
    """cologne3's cluster, as the order stood: A (a queue's head) waits at X (junction 0)
    for F, who stands behind B; B waits at Y (junction 1) for A. A circle only through F's
    lane leader: F's own wait at X, a point B has still ahead too, is B's and no place to
    break it. Broken at a head: A before F at X (F is further behind A there than B is
    behind A at Y). F's place at X from an earlier circle is given up (it stands outside
    the area); one it took otherwise stays, and B goes before A at Y instead."""
    from ocbf_traffic.control.coordinator import CYCLE_KEY, CYCLE_MARK, break_wait_cycles

    veh = np.array([10, 11, 12])  # demand indices of A, F, B
    # rows grouped by vehicle: (vehicle, CP code, d); X is CP 0, Y is CP 1
    rows = [(0, 0, 10.0), (0, 1, 8.0), (1, 0, 40.0), (2, 0, 30.0), (2, 1, 5.0)]
    r_veh = np.array([r[0] for r in rows], dtype=np.int64)
    r_cp = np.array([r[1] for r in rows], dtype=np.int64)
    r_d = np.array([r[2] for r in rows])
    pred = np.full(len(rows), -1, dtype=np.int64)
    pred[0], pred[4] = 2, 1  # A<-F at X, B<-A at Y
    pred[2] = 0  # F's own wait at X (for A; B's point too)
    lead = np.array([-1, 2, -1], dtype=np.int64)
    junction = np.array([0, 1, 0])
    args = dict(is_cav=np.ones(20, dtype=np.bool_),
                cps=empty_tables()[2]._replace(touch=np.array([2.0, 2.0, 0.0]),
                                               junction=junction),
                cp_arrival=np.zeros(3, dtype=np.bool_))

    def broken(commits, lead=lead) -> int:
        rv, vs = _step(r_veh, r_cp, r_d, veh, np.zeros(3), np.zeros(3))
        return break_wait_cycles(pred, rv, vs, lead, relations_args(20, 2, commits=commits,
                                                                    **args))

    commits = new_commits()
    assert broken(commits) == 1 and commits[CYCLE_KEY] == 1.0
    assert [k for k in commits if k >= 0] == [10 * 2 + 0]  # A at junction 0
    # without the lane leader there is no circle
    assert broken(new_commits(), lead=np.full(3, -1, np.int64)) == 0
    # F holding a place at X from an earlier circle: given up, A takes one
    stale = new_commits()
    stale[11 * 2 + 0], stale[CYCLE_MARK - (11 * 2 + 0)], stale[-1] = 0.0, 1.0, 1.0
    assert broken(stale) == 1
    assert 11 * 2 + 0 not in stale and 10 * 2 + 0 in stale
    # a place F took otherwise (physics: it could not stop) stays; the circle is broken at
    # the other head's wait: B before A at Y
    held = new_commits()
    held[11 * 2 + 0], held[-1] = 0.0, 1.0
    assert broken(held) == 1 and 11 * 2 + 0 in held and 12 * 2 + 1 in held
