"""Dynamic resequencing (control/sequencing.py): its cost against independent derivations
and its stated rules on random junction states (hypothesis), with a reference search
written here from the rules, not from the kernel."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ocbf_traffic.control.coordinator import new_commits
from ocbf_traffic.control.optimal import beta_from_alpha, fixed_cost, unconstrained
from ocbf_traffic.control.sequencing import forget, lags, resequence, resequencing
from ocbf_traffic.sim.traffic import ConflictPoints, Junctions, one_junction

BETA = float(beta_from_alpha(0.2, -3.0, 3.0))
PHI, DELTA = 1.8, 7.5  # the QP's safe distance phi v + delta
BRAKE = 1.5
V_NOMINAL = 15.0
ENTRY = 300.0  # every path enters the junction here, 300 m after its CZ entry


@pytest.mark.parametrize("vf", [math.nan, 4.0, 12.0])
@pytest.mark.parametrize(("d", "v0", "tf"), [(100.0, 10.0, 12.0), (40.0, 14.0, 2.5),
                                             (300.0, 0.0, 30.0)])
def test_fixed_cost_is_the_least_energy_of_a_discretised_double_integrator(d, v0, tf, vf):
    """Minimum of sum u_k^2 dt / 2 over piecewise-constant controls that reach ``d`` at
    ``tf`` (and ``vf``, if given): a least-norm problem solved by numpy, not by the closed
    form. Its cost converges on fixed_cost's."""
    n = 4000
    dt = tf / n
    # x(tf) = v0 tf + sum_k u_k dt (tf - (k + 1/2) dt), v(tf) = v0 + sum_k u_k dt
    rows = [dt * (tf - (np.arange(n) + 0.5) * dt)]
    rhs = [d - v0 * tf]
    if not math.isnan(vf):
        rows.append(np.full(n, dt))
        rhs.append(vf - v0)
    u = np.linalg.lstsq(np.array(rows), np.array(rhs), rcond=None)[0]
    energy = 0.5 * float(np.sum(u * u) * dt)
    assert fixed_cost(d, v0, tf, vf, BETA) == pytest.approx(BETA * tf + energy, rel=1e-4)


def test_the_free_time_optimum_is_the_cheapest_arrival():
    """The unconstrained travel time and terminal speed minimise fixed_cost over ``tf``
    (a scan): arriving later than the unconstrained optimum only costs more."""
    d, v0 = 250.0, 11.0
    free = unconstrained(d, v0, BETA)
    ts = np.linspace(0.5 * float(free.tf), 3.0 * float(free.tf), 2001)
    costs = [fixed_cost(d, v0, t, math.nan, BETA) for t in ts]
    assert ts[int(np.argmin(costs))] == pytest.approx(float(free.tf), rel=2e-3)
    later = [fixed_cost(d, v0, t, float(free.v_final), BETA) for t in ts if t > free.tf]
    assert np.all(np.diff(later) > 0)
    assert fixed_cost(d, v0, float(free.tf), float(free.v_final), BETA) == pytest.approx(
        float(free.cost), rel=1e-9)


def _tables(n_paths, foes, offsets):
    """One junction entered at :data:`ENTRY` by every path, each path its own link; a CP
    per pair of paths whose links are foes, ``offsets[p, q]`` after p's junction entry."""
    cps = [(p, q) for p in range(n_paths) for q in range(p + 1, n_paths) if foes[p, q]]
    count = np.zeros(n_paths, dtype=np.int64)
    width = max(1, n_paths - 1)
    index = np.full((n_paths, width), -1, dtype=np.int64)
    dist = np.zeros((n_paths, width))
    for c, (p, q) in enumerate(cps):
        for a, b in ((p, q), (q, p)):
            index[a, count[a]] = c
            dist[a, count[a]] = ENTRY + offsets[a, b]
            count[a] += 1
    return one_junction(count, index, dist, ENTRY, foes.astype(np.int8) * 2)


@st.composite
def junction_states(draw):
    """A junction of 2-4 approaches with random foes and CP offsets; CAVs in the CZ by
    entry time, the last one just entered (x = 0); lane leaders on each path; some CAVs
    committed."""
    n_paths = draw(st.integers(2, 4))
    foes = np.zeros((n_paths, n_paths), dtype=bool)
    offsets = np.zeros((n_paths, n_paths))
    for p in range(n_paths):
        for q in range(p + 1, n_paths):
            foes[p, q] = foes[q, p] = draw(st.booleans())
            offsets[p, q] = draw(st.floats(0, 20))
            offsets[q, p] = draw(st.floats(0, 20))
    n = draw(st.integers(2, 9))
    path = np.array(draw(st.lists(st.integers(0, n_paths - 1), min_size=n, max_size=n)),
                    dtype=np.int64)
    # earlier entries are further in; the last CAV has just entered
    x = np.sort(np.array(draw(st.lists(st.floats(1, 320), min_size=n - 1,
                                       max_size=n - 1))))[::-1]
    x = np.append(x, 0.0)
    v = np.array(draw(st.lists(st.floats(0, 15), min_size=n, max_size=n)))
    gaps = np.array(draw(st.lists(st.floats(0.5, 8), min_size=n, max_size=n)))
    t = float(np.sum(gaps))
    entry_t = np.cumsum(gaps) - gaps[0]
    entry_t[-1] = t
    committed = draw(st.lists(st.booleans(), min_size=n, max_size=n))
    depth = draw(st.integers(1, 6))
    gain = draw(st.sampled_from([0.0, 1.0, 5.0]))
    return n_paths, foes, offsets, path, x, v, entry_t, t, committed, depth, gain


def _leads(path, x):
    """Per vehicle the nearest one ahead on its path (its lane leader), -1 none."""
    lead = np.full(path.shape[0], -1, dtype=np.int64)
    for i in range(path.shape[0]):
        ahead = [k for k in range(path.shape[0]) if path[k] == path[i] and x[k] > x[i]]
        if ahead:
            lead[i] = min(ahead, key=lambda k: x[k])
    return lead


def _reference_search(state, lead):
    """The rules of the module, written out: candidates by key, the entering CAV moved up
    one place at a time until a vehicle it may not pass, each order's cost by a plain
    recursion over fixed_cost; the cheapest strictly below FIFO less the gain."""
    n_paths, foes, offsets, path, x, v, entry_t, t, committed, depth, gain = state
    n = path.shape[0]
    inside = [k for k in range(n) if x[k] < ENTRY + 30.0]
    key = {k: entry_t[k] + ENTRY / V_NOMINAL + 1e-9 * k for k in inside}
    cand = sorted(inside, key=lambda k: key[k])
    i = n - 1
    free = {}
    for k in cand:
        d = ENTRY - x[k]
        tr = unconstrained(max(d, 1e-3), max(v[k], 0.0), BETA)
        free[k] = (t + float(tr.tf) if d > 0 else t, float(tr.v_final), d)

    def speed(k):  # crossing the junction at its unconstrained arrival speed
        return min(max(free[k][1], 1.0), V_NOMINAL)

    def lag(e, p):
        gap = (PHI * speed(p) + DELTA) / speed(e)
        if path[e] == path[p]:
            return gap
        if not foes[path[e], path[p]]:
            return -math.inf
        return offsets[path[e], path[p]] / speed(e) - offsets[path[p], path[e]] / speed(p) + gap

    def cost(order):
        T, total = {}, 0.0
        for a, p in enumerate(order):
            T[p] = max([free[p][0]] + [T[e] + lag(e, p) for e in order[:a]])
            if free[p][2] > 0:
                total += fixed_cost(free[p][2], v[p], T[p] - t, free[p][1], BETA)
        return total, T

    f = cand.index(i)
    ahead = set()
    k = lead[i]
    while k >= 0:
        ahead.add(k)
        k = lead[k]
    fifo, _ = cost(cand)
    best, place = fifo, f
    for m in range(1, depth + 1):
        p = f - m
        if p < 0:
            break
        k = cand[p]
        d = ENTRY - x[k]
        if (d <= 0 or d < v[k] ** 2 / (2 * BRAKE) or k in ahead or path[k] == path[i]
                or committed[k]):
            break
        order = cand[:p] + [i] + cand[p:f] + cand[f + 1:]
        c, _ = cost(order)
        if c < best - 1e-9 * (1 + abs(fifo)) and c < fifo - gain * BETA:
            best, place = c, p
    return cand, f, place


@settings(max_examples=300, deadline=None)
@given(junction_states())
def test_the_entering_cav_takes_the_cheapest_place_it_may_take(state):
    n_paths, foes, offsets, path, x, v, entry_t, t, committed, depth, gain = state
    n = path.shape[0]
    cps, junctions = _tables(n_paths, foes, offsets)
    commits = new_commits()
    for k in range(n):
        if committed[k]:
            commits[k * 1 + 0] = float(k)
    s = resequencing(n, depth=depth, beta=BETA, phi=PHI, delta=DELTA, brake=BRAKE,
                     v_nominal=V_NOMINAL, gain=gain * BETA)
    lead = _leads(path, x)
    veh = np.arange(n, dtype=np.int64)
    resequence(t, np.array([n - 1]), veh, path, x, v, lead, entry_t, np.ones(n, np.int8),
               np.ones(n, np.bool_), junctions, cps, commits, s)
    cand, f, place = _reference_search(state, lead)
    i = n - 1
    # the kernel's order: the keys with the shift
    key = {k: entry_t[k] + s.shift[k] + ENTRY / V_NOMINAL + 1e-9 * k for k in cand}
    order = sorted(cand, key=lambda k: key[k])
    assert order.index(i) == place
    assert [k for k in order if k != i] == [k for k in cand if k != i]  # nobody else moves
    assert s.moved[i] == f - place <= depth
    passed = cand[place:f]
    assert all(s.passed[k] == 1 for k in passed)
    assert all(s.passed[k] == 0 and s.delay[k] == 0 for k in cand if k not in passed)
    for k in passed:  # only vehicles that can still yield, never its own lane's
        d = ENTRY - x[k]
        assert d >= v[k] ** 2 / (2 * BRAKE) and not committed[k] and path[k] != path[i]
    assert s.tally[1] == (1 if place < f else 0)
    forget(s, np.array([i]))
    assert s.shift[i] == 0 and s.moved[i] == 0


def test_a_fast_cav_goes_before_a_slow_one_that_entered_just_before_it():
    """Two crossing approaches: a CAV at 10 m/s entered 1 s before one at 15 m/s; FIFO
    would hold the fast one a safe distance behind it at the junction (about 4 s late).
    DR puts the fast one first, and the slow one's predicted delay is what the order
    costs it: the fast one's arrival plus the safe distance, less its own."""
    foes = np.array([[False, True], [True, False]])
    cps, junctions = _tables(2, foes, np.zeros((2, 2)))
    path = np.array([0, 1], dtype=np.int64)
    x, v = np.array([14.0, 0.0]), np.array([10.0, 15.0])
    s = resequencing(2, depth=4, beta=BETA, phi=PHI, delta=DELTA, brake=BRAKE,
                     v_nominal=V_NOMINAL)
    resequence(10.0, np.array([1]), np.arange(2, dtype=np.int64), path, x, v,
               np.full(2, -1, dtype=np.int64), np.array([9.0, 10.0]), np.ones(2, np.int8),
               np.ones(2, np.bool_), junctions, cps, new_commits(), s)
    assert s.moved[1] == 1 and s.passed[0] == 1
    assert s.shift[1] < -1.0  # its keys now before the slow one's
    slow, fast = unconstrained(286.0, 10.0, BETA), unconstrained(300.0, 15.0, BETA)
    gap = (PHI * min(float(slow.v_final), V_NOMINAL) + DELTA) / min(float(fast.v_final),
                                                                    V_NOMINAL)
    assert s.delay[0] == pytest.approx(float(fast.tf) + gap - float(slow.tf), rel=1e-9)
    assert s.delay[0] > 0
    # the same state with the slow one committed at the junction: FIFO
    commits = new_commits()
    commits[0] = 0.0
    s2 = resequencing(2, depth=4, beta=BETA, phi=PHI, delta=DELTA, brake=BRAKE,
                      v_nominal=V_NOMINAL)
    resequence(10.0, np.array([1]), np.arange(2, dtype=np.int64), path, x, v,
               np.full(2, -1, dtype=np.int64), np.array([9.0, 10.0]), np.ones(2, np.int8),
               np.ones(2, np.bool_), junctions, cps, commits, s2)
    assert s2.moved[1] == 0 and s2.shift[1] == 0.0


def test_the_lags_follow_the_conflict_points():
    """A later CP on the first vehicle's path than on the second's delays the second by
    the difference at their speeds; no CP, no lag; one lane, the safe distance."""
    foes = np.array([[False, True, False], [True, False, False], [False, False, False]])
    offsets = np.zeros((3, 3))
    offsets[0, 1], offsets[1, 0] = 15.0, 0.0
    cps, junctions = _tables(3, foes, offsets)
    path = np.array([0, 1, 2, 0], dtype=np.int64)
    speed = np.array([15.0, 10.0, 12.0, 5.0])
    lag = lags(np.arange(4, dtype=np.int64), path, 0, junctions.entry_m,
               junctions.link[path, 0], cps, speed, PHI, DELTA)
    assert lag[0, 1] == pytest.approx(15.0 / 15.0 + (PHI * 10.0 + DELTA) / 15.0)
    assert lag[1, 0] == pytest.approx(-15.0 / 15.0 + (PHI * 15.0 + DELTA) / 10.0)
    assert lag[0, 2] == -math.inf and lag[2, 1] == -math.inf
    assert lag[0, 3] == pytest.approx((PHI * 5.0 + DELTA) / 15.0)


def _two_junctions(x2, v2, entry_t2, committed):
    """Paths 0 and 1 cross at junction 0 (a CP 300 m in); path 0 goes on to junction 1
    (400 m in), where path 2 (450 m in) crosses it. The slow CAV on path 1 entered 1 s
    before the fast one on path 0 (as in the test above); a third CAV on path 2 at ``x2``
    and ``v2``, ``committed`` at junction 1 or not."""
    nan = math.nan
    count = np.array([2, 1, 1], dtype=np.int64)
    index = np.array([[0, 1], [0, -1], [1, -1]], dtype=np.int64)
    dist = np.array([[300.0, 400.0], [300.0, 0.0], [450.0, 0.0]])
    cps = ConflictPoints(count, index, dist, index.copy(), np.zeros(3), np.zeros(3),
                         np.array([0, 1, 0], dtype=np.int64))
    entry = np.array([[300.0, 400.0], [300.0, nan], [nan, 450.0]])
    junctions = Junctions(entry, entry + 30.0, np.array([[0, 0], [1, -1], [-1, 1]]),
                          np.zeros((2, 2, 2), dtype=np.bool_),
                          np.full((2, 2, 2), 2, dtype=np.int8), np.full((3, 2), nan))
    commits = new_commits()
    if committed:
        commits[2 * 2 + 1] = 2.0
    s = resequencing(3, depth=4, beta=BETA, phi=PHI, delta=DELTA, brake=BRAKE,
                     v_nominal=V_NOMINAL)
    resequence(10.0, np.array([1]), np.arange(3, dtype=np.int64), np.array([1, 0, 2]),
               np.array([14.0, 0.0, x2]), np.array([10.0, 15.0, v2]), np.full(3, -1),
               np.array([9.0, 10.0, entry_t2]), np.ones(3, np.int8), np.ones(3, np.bool_),
               junctions, cps, commits, s)
    return s


def test_the_keys_move_at_every_junction_so_every_junction_must_let_them():
    """DR's shift moves the CAV's keys at every junction of its path: a CAV it would pass
    at a later junction must be able to yield there too, as at the first (rule 2), and is
    counted as passed."""
    # the third CAV's key at junction 1 just before the fast CAV's FIFO key there
    # (10 + 400/15), so the move (about 1 s earlier at every junction) passes it
    entry_t2 = 10.0 + 400.0 / V_NOMINAL - 450.0 / V_NOMINAL - 0.5
    far = _two_junctions(100.0, 10.0, entry_t2, committed=False)  # can still yield
    assert far.moved[1] == 1 and far.shift[1] < -1.0
    assert far.passed[0] == 1 and far.passed[2] == 1
    for x2, committed in ((100.0, True), (440.0, False)):  # committed; cannot stop
        s = _two_junctions(x2, 10.0, entry_t2, committed)
        assert s.moved[1] == 0 and s.shift[1] == 0.0 and s.passed.sum() == 0
    # a CAV whose key is not between the new and old keys there is not passed
    later = _two_junctions(440.0, 10.0, entry_t2 + 1.0, committed=True)
    assert later.moved[1] == 1 and later.passed[2] == 0
