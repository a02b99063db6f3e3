"""Mixed traffic in the coordinator and the controller: the order of CAVs among SUMO's human
drivers (who goes first, stream keys, yield points, standoffs), case by case without SUMO.
The whole runs are in tests/e2e/test_mixed.py."""

from __future__ import annotations

import numpy as np
import pytest

from ocbf_traffic.control.coordinator import Approach, Vehicles, hdv_goes_first, relations_args
from ocbf_traffic.sim.traffic import ConflictPoints, CPRows, Junctions, empty_tables


def _rows(veh, cp, branch, d) -> CPRows:
    """The (vehicle, CP) rows of a test step for the coordinator's kernels (slot 0 and
    ``L`` NaN: those kernels do not read them)."""
    m = len(d)
    return CPRows(np.asarray(veh, np.int64), np.zeros(m, np.int64), np.asarray(cp, np.int64),
                  np.full(m, np.nan), np.asarray(d, float), np.asarray(branch, np.int64))


def _vehicles(veh, path=None, x=None, v=None) -> Vehicles:
    """A test step's vehicles (path 0, at 0 m, standing where not given)."""
    n = len(veh)
    return Vehicles(np.asarray(veh, np.int64),
                    np.zeros(n, np.int64) if path is None else np.asarray(path, np.int64),
                    np.zeros(n) if x is None else np.asarray(x, float),
                    np.zeros(n) if v is None else np.asarray(v, float))


def _hdv_first(d_h, v_h, o_h, d_c, v_c, o_c, **rest) -> bool:
    """:func:`~ocbf_traffic.control.coordinator.hdv_goes_first` with the HDV's and the CAV's
    approach (``d``, ``v``, ``o``) by name."""
    return hdv_goes_first(hdv=Approach(d_h, v_h, o_h), cav=Approach(d_c, v_c, o_c), **rest)


def _cps(**columns) -> ConflictPoints:
    """The one-path CP table with the per-CP-code columns given (``touch``, ``clear``,
    ``junction``)."""
    return empty_tables()[2]._replace(**columns)


def _junctions(entry_m, exit_m=None, link=None, prohibits=None, foes=None,
               stop_m=None) -> Junctions:
    """A junction table: per path and junction its entry, exit (NaN), link (0) and internal
    stop (NaN), per junction the links' rules (none, where not given)."""
    entry_m = np.asarray(entry_m, float)
    nj = entry_m.shape[1]
    exit_m = np.full_like(entry_m, np.nan) if exit_m is None else np.asarray(exit_m, float)
    link = np.zeros(entry_m.shape, np.int64) if link is None else np.asarray(link, np.int64)
    return Junctions(entry_m, exit_m, link,
                     np.zeros((nj, 1, 1), np.bool_) if prohibits is None else prohibits,
                     np.zeros((nj, 1, 1), np.int8) if foes is None else foes,
                     np.full_like(entry_m, np.nan) if stop_m is None
                     else np.asarray(stop_m, float))


LATE_OFF = "ocbf.late_merge_relaxation=false"


def test_hdv_waiting_inside_the_junction_with_the_right_of_way_goes_first() -> None:
    """SUMO's left-turner waiting at its internal stop does not look at a minor-road CAV
    still approaching: where their links cross, the CAV yields to it, however slow it is."""
    # HDV 4 m into the junction, standing; CAV 60 m before it at 15 m/s (not committed)
    args = dict(t=0.0, d_h=-4.0, v_h=0.0, o_h=20.0, d_c=60.0, v_c=15.0, o_c=85.0,
                hdv_must_yield=False, decel=3.0, accel=1.5, v_top=15.0)
    assert _hdv_first(**args, hdv_has_priority=True, crossing=True)
    # where the CAV's link has the right of way: out of the junction first goes first (the
    # CAV, at 15 m/s against a standing HDV)
    assert not _hdv_first(**args, hdv_has_priority=False, crossing=True)
    # a CAV already in the junction is not held back by the rule
    inside = {**args, "d_c": -1.0, "o_c": 10.0}
    assert not _hdv_first(**inside, hdv_has_priority=True, crossing=True)


def test_an_hdv_moving_off_its_internal_stop_is_predicted_as_a_cav() -> None:
    """Both in the junction at a crossing: an HDV that moves is predicted accelerating as
    the CAV is (once it has left its internal stop it goes on), so the order flips to it
    while the CAV can still stop; a standing one keeps the 0.1 m/s floor."""
    from ocbf_traffic.control.coordinator import cav_arrival, predicted_arrival

    # HDV 1 m into the junction, 6 m from leaving it, at 1.5 m/s; CAV 5 m in, 11 m from
    # leaving it, at 3.8 m/s; accelerating at 1.5 m/s^2 up to 13.9 m/s
    args = dict(t=0.0, d_h=-1.0, o_h=6.0, d_c=-5.0, v_c=3.8, o_c=11.0,
                hdv_must_yield=True, hdv_has_priority=False, crossing=True, decel=3.0,
                accel=1.5, v_top=13.9)
    t_c = cav_arrival(0.0, 11.0, 3.8, 1.5, 13.9)
    assert cav_arrival(0.0, 6.0, 1.5, 1.5, 13.9) < t_c < predicted_arrival(0.0, 6.0, 1.5)
    assert _hdv_first(**args, v_h=1.5)          # accelerating, it is out first
    assert not _hdv_first(**args, v_h=0.05)     # standing: the floor, after the CAV


def test_an_hdv_in_the_junction_is_judged_at_the_area_it_shares_with_a_cav_coming() -> None:
    """Pair rule 1 where they cross, the HDV in the junction past its internal stop (or
    without one), the CAV still before the junction: the CAV goes first only if its body
    is clear of their area before the HDV, moving off now (standing too), reaches where
    the bodies touch. SUMO's driver past its line waits only for what is in its way there:
    on the built-in intersection one stood 4.7 m into the junction for the CAV ahead of
    this one and moved off as that one cleared; at the 0.1 m/s floor it came after this
    CAV, into its side. An HDV at its internal stop (a left turn's wait position) yields
    to its foes again there, and keeps the floor."""
    from ocbf_traffic.control.coordinator import stream_keys

    # HDV 4.7 m into the junction, standing; the CAV 3 m before it at 3.15 m/s
    args = dict(t=0.0, d_h=-4.7, v_h=0.0, o_h=25.3, d_c=3.0, v_c=3.15, o_c=33.0,
                hdv_must_yield=False, hdv_has_priority=False, crossing=True, decel=3.0,
                accel=0.75, v_top=10.0)
    assert not _hdv_first(**args)                         # out of the junction: the floor
    assert _hdv_first(**args, h_touch=4.3, c_clear=31.0)  # 3.4 s to touch, 5.8 s to clear
    assert not _hdv_first(**args, h_touch=4.3, c_clear=5.0)  # clear in 1.4 s: the CAV

    # the same through the keys: one junction, 100-130 m on both paths, the crossing point
    # 110 m along the HDV's path (0) and 120 m along the CAV's (1), touch and clear 1 m
    cps = _cps(touch=np.array([1.0, 0.0]), clear=np.array([1.0, np.nan]),
               junction=np.array([0, 0]))._replace(
        count=np.array([1, 1]), index=np.array([[0], [0]]),
        dist=np.array([[110.0], [120.0]]), branch=np.array([[0], [1]]))
    foes = np.array([[[0, 2], [2, 0]]], dtype=np.int8)

    def hdv_before_cav(stop_m: float) -> bool:
        junctions = _junctions([[100.0], [100.0]], [[130.0], [130.0]], [[0], [1]],
                               np.zeros((1, 2, 2), dtype=np.bool_), foes,
                               [[stop_m], [np.nan]])
        c = relations_args(2, is_cav=np.array([False, True]), cps=cps, junctions=junctions,
                           v_nominal=10.0, accel=0.75, decel=3.0)
        k = stream_keys(0.0, _vehicles([0, 1], [0, 1], [104.7, 97.0], [0.0, 3.15]),
                        np.array([0, 1]), np.array([-1, -1]), c)
        return bool(k[0, 0] < k[1, 0])

    assert hdv_before_cav(np.nan)     # no internal stop: judged at the area
    assert hdv_before_cav(104.0)      # past its internal stop
    assert not hdv_before_cav(105.0)  # at its internal stop: the floor, after the CAV


def test_the_area_two_paths_share_is_from_their_shared_crossing_points() -> None:
    """:func:`~ocbf_traffic.control.coordinator.crossing_area`: on the HDV's path the
    earliest crossing point the two paths share at the junction less its touch, on the
    CAV's the latest plus its clearance; merges, other junctions and the points the HDV's
    body has cleared (its front 7 m past the clearance) do not count."""
    from ocbf_traffic.control.coordinator import crossing_area

    # CP 0 at 10 m (HDV) / 33 m (CAV), touch 2, clear 4; CP 1 at 14 / 30 m, touch 3, clear
    # 5; CP 2 a merge at 20 / 40 m
    cps = _cps(touch=np.array([2.0, 3.0, 1.0, 0.0]), clear=np.array([4.0, 5.0, np.nan, 0.0]),
               junction=np.array([0, 0, 0, 0]))._replace(
        count=np.array([3, 3]), index=np.array([[0, 1, 2], [1, 0, 2]]),
        dist=np.array([[10.0, 14.0, 20.0], [30.0, 33.0, 40.0]]),
        branch=np.array([[0, 0, 0], [1, 1, 1]]))
    assert crossing_area(0, 1, 0, cps, 0.0, 7.0) == (8.0, 37.0)
    assert crossing_area(0, 1, 0, cps, 22.0, 7.0) == (11.0, 35.0)  # CP 0 cleared
    assert all(np.isnan(crossing_area(0, 1, 0, cps, 27.0, 7.0)))   # both cleared
    assert all(np.isnan(crossing_area(0, 1, 1, cps, 0.0, 7.0)))    # another junction


def test_in_a_merge_the_one_nearer_the_merge_goes_first() -> None:
    """Once either is in a merging junction nobody passes anybody: the one with less way to
    its exit goes first, however fast the other comes (a constant-speed prediction put an
    HDV creeping into the merge after a CAV 5 m behind it, which drove into its side)."""
    # HDV 1 m into the merge at 1.2 m/s (14 m to go), CAV 4 m before it at 3.1 m/s (19 m)
    args = dict(t=0.0, d_h=-1.0, v_h=1.2, o_h=14.0, d_c=4.0, v_c=3.1, o_c=19.0,
                hdv_must_yield=True, hdv_has_priority=False, decel=3.0, accel=1.5,
                v_top=15.0)
    assert _hdv_first(**args, crossing=False)
    assert not _hdv_first(**args, crossing=True)  # crossing: the prediction decides
    # the CAV in the merge ahead of a standing HDV: the CAV
    ahead = {**args, "d_h": 0.5, "v_h": 0.0, "o_h": 9.0, "d_c": -3.0, "o_c": 5.0}
    assert not _hdv_first(**ahead, crossing=False)


def test_a_leader_past_the_junction_no_longer_places_the_hdv_behind_it() -> None:
    """An HDV's key is raised behind its leader's only while that leader has the junction
    ahead: once it has left, its place there says nothing about the HDV's."""
    from ocbf_traffic.control.coordinator import STREAM_GAP_S, stream_keys

    def keys(leader_x: float, leader_cav: bool) -> np.ndarray:
        # one junction, 100-120 m along every path; vehicle 0 leads vehicle 1 (an HDV);
        # vehicle 2, a CAV of another link, places the HDV. The leader entered last (its
        # nominal key is the latest).
        x = np.array([leader_x, 60.0, 40.0])
        foes = np.array([[[0, 1], [1, 0]]], dtype=np.int8)  # a lane follower: no foe
        junctions = _junctions([[100.0], [100.0]], [[120.0], [120.0]], [[0], [1]],
                               np.zeros((1, 2, 2), dtype=np.bool_), foes)
        c = relations_args(3, entry_t=np.array([30.0, 0.0, 10.0]), v_nominal=10.0,
                           is_cav=np.array([leader_cav, False, True]), decel=3.0, accel=1.5,
                           junctions=junctions)
        return stream_keys(40.0, _vehicles(np.arange(3), [0, 0, 1], x, [10.0, 10.0, 10.0]),
                           np.array([1, 2, 0]), np.array([0, -1, -1]), c)

    for cav in (True, False):
        inside = keys(110.0, cav)  # the leader still in the junction: the HDV behind it
        assert inside[1, 0] >= inside[0, 0] + STREAM_GAP_S - 1e-12
        gone = keys(125.0, cav)    # the leader out of it: the HDV placed by the CAV alone
        assert gone[1, 0] < gone[0, 0] + STREAM_GAP_S - 1e-12


def test_a_merge_pair_that_forms_after_the_entry_is_relaxed_only_if_asked() -> None:
    """The entry relaxation is for pairs that form at the CZ entry; with
    ``ocbf.late_merge_relaxation`` false a pair that forms later at a merge (the order
    changed) gets none, at a crossing it still does."""
    from ocbf_traffic.control.barriers import ConflictRows, LateralPairs, StepVehicles
    from ocbf_traffic.control.controller import (
        ENTRY_PAIR_M,
        RELAX_PARAMS,
        Relaxation,
        relax_pairs,
    )

    def sigma(x_i: float, x_j: float, merge: bool, late: bool = False) -> float:
        # row 0: the CAV, 30 m before the CP at 15 m/s; row 1: its predecessor 25 m before
        # it at 10 m/s (5 m ahead: far inside the CAV's lateral safe distance)
        params = np.array([1.8, 7.5, 1.0, 1.0, -1.0, 0.0, float(late), 5.0, 0.1])
        assert len(params) == len(RELAX_PARAMS)
        pairs = LateralPairs(row=np.array([0]), pred=np.array([1]), sigma=np.zeros(1),
                             stop_at=np.full(1, np.inf), area=np.full(1, np.inf))
        rows = ConflictRows(veh=np.array([0, 1]), slot=np.array([0, 0]), cp=np.array([0, 0]),
                            pred=np.array([-1, 0]), L=np.array([30.0 + x_i, 25.0 + x_j]),
                            d=np.array([30.0, 25.0]), J=np.zeros(2))
        veh = StepVehicles(x=np.array([x_i, x_j]), v=np.array([15.0, 10.0]), a=np.zeros(2),
                       path=np.array([0, 0]), veh=np.array([0, 1]))
        relaxation = Relaxation(sigma=np.zeros((2, 1)), pred=np.full((2, 1), -1),
                                largest=np.zeros(2))
        relax_pairs(pairs, np.array([True]), rows, veh, relaxation, params,
                    np.array([np.nan if merge else 1.0]))  # a crossing's clearance
        return float(pairs.sigma[0])

    assert sigma(5.0, 200.0, True) > 0.0          # the CAV has just entered
    assert sigma(200.0, 5.0, True) > 0.0          # its predecessor has just entered
    late = 2 * ENTRY_PAIR_M
    assert sigma(late, late + 100.0, True) == 0.0  # both long in the CZ, at a merge
    assert sigma(late, late + 100.0, False) > 0.0  # the same at a crossing
    # the default: relaxed like any other pair
    assert sigma(late, late + 100.0, True, late=True) == sigma(late, late + 100.0, False)


def test_yield_points_are_where_a_cav_counts_on_being_let_in() -> None:
    """A pair whose predecessor has not cleared the point (its rear less than a crossing's
    clearance past it) makes the CAV able to stop, at the junction's entry while it can,
    else where the two cars could first touch, if it counts on being let in: relaxed, at a
    crossing whose predecessor stands there, or at a merge inside the plain lateral safe
    distance. A cleared predecessor, an unrelaxed crossing pair with a moving predecessor or
    a merge pair that keeps its distance do not."""
    from ocbf_traffic.control.barriers import (
        YIELD_MARGIN_M,
        ConflictRows,
        LateralPairs,
        StepVehicles,
    )
    from ocbf_traffic.control.controller import RELAX_PARAMS, YieldGeometry, yield_points

    c, touch, length, dt, phi, delta = 1.6, 4.0, 5.0, 0.1, 1.0, 2.0
    params = np.zeros(len(RELAX_PARAMS))
    for k, val in (("length", length), ("dt", dt), ("phi", phi), ("delta", delta)):
        params[RELAX_PARAMS.index(k)] = val
    # rows 0-9 the CAVs' (30 m before the CP, the junction 10 m before it, at x = 270 m),
    # rows 10-19 their predecessors'; code 0 a crossing, 1 a merge
    d_j = np.array([3.0, -(length + c) + 0.1, -(length + c) - 0.1, 3.0, 3.0,
                    3.0, 28.0, 3.0, -length + 0.1, 28.0])
    sig = np.array([10.0, 10.0, 10.0, 0.0, 10.0, 10.0, 0.0, 0.0, 10.0, 0.0])
    cp = np.array([0, 0, 0, 0, 0, 1, 1, 1, 1, 1] * 2)
    rows_d = np.concatenate([np.full(10, 30.0), d_j])
    rows_L = np.full(20, 300.0)
    rows_J = rows_L - 10.0
    v = np.array([5.0] * 4 + [15.0] + [5.0] * 4 + [15.0] + [5.0] * 10)
    x = rows_L - rows_d
    geom = YieldGeometry(clear=np.array([c, np.nan, np.nan]), touch=np.array([c, touch, 0.0]),
                          yields=np.array([1.0, 1.0, 1.0]))
    rows = ConflictRows(veh=np.arange(20), slot=np.zeros(20, dtype=np.int64), cp=cp,
                        pred=np.full(20, -1), L=rows_L, d=rows_d, J=rows_J)

    def yields(v: np.ndarray) -> np.ndarray:
        pairs = LateralPairs(row=np.arange(10), pred=np.arange(10, 20), sigma=sig,
                             stop_at=np.zeros(10), area=np.zeros(10))
        veh = StepVehicles(x=x, v=v, a=np.zeros(20), path=np.zeros(20, dtype=np.int64),
                       veh=np.arange(20))
        return yield_points(pairs, rows, geom, veh, -3.0, params)

    def can_stop(d: float, v: float) -> bool:
        return d - YIELD_MARGIN_M - dt * v - v * v / 6.0 >= 0.0

    def h_plain(d_i: float, d_j: float, v: float) -> float:  # barriers.lateral, sigma 0
        return d_i - d_j - phi * (300.0 - d_i) / 300.0 * v - delta

    assert can_stop(20.0, 5.0) and not can_stop(20.0, 15.0)
    assert h_plain(30.0, 28.0, 5.0) < 0.0 < h_plain(30.0, 3.0, 5.0)
    out = yields(v)
    assert out[0] == out[1] == 20.0                # not cleared yet: stop at the junction
    assert np.isinf(out[2])                        # its rear is past the area
    assert np.isinf(out[3])                        # an unrelaxed crossing pair keeps delta
    assert out[4] == 30.0 - c                      # too fast for that: before the area
    assert out[5] == out[6] == 20.0                # a merge: relaxed, or inside the distance
    assert np.isinf(out[7])                        # keeps its distance unrelaxed
    assert out[8] == 20.0                          # its rear not yet past the merge
    assert out[9] == 30.0 - touch                  # too fast: before the cars can touch
    # an unrelaxed crossing pair whose predecessor stands at the point: at the junction
    v_stand = v.copy()
    v_stand[13] = 0.05
    out = yields(v_stand)
    assert out[3] == 20.0


@pytest.mark.parametrize("v0", [0.0, 4.0, 9.0])
def test_the_yield_row_stops_the_cav_before_the_area(v0: float) -> None:
    """Stepped as the controller steps (u held for dt, the row's bound taken when it binds),
    a CAV that wants to accelerate stops before a yield point it could stop for, and a CAV
    standing at the line does not creep: the row keeps a coefficient on u at standstill."""
    from ocbf_traffic.control.barriers import YIELD_MARGIN_M, yield_stop

    dt, u_min, k, d = 0.1, -3.0, 1.0, 20.0
    x, v = 0.0, v0
    assert d - YIELD_MARGIN_M - dt * v0 - v0 ** 2 / (2 * -u_min) >= 0  # it can stop
    for _ in range(600):
        a, b, _ = yield_stop(d - x, v, u_min, dt, k)
        u = 2.0 if a == 0.0 else min(2.0, b / a)
        u = max(u, u_min)
        v_next = max(v + u * dt, 0.0)
        x += 0.5 * (v + v_next) * dt
        v = v_next
        assert x <= d - YIELD_MARGIN_M + 0.02  # the inter-sampling overshoot, a few cm
    assert v < 0.05 and x > d - YIELD_MARGIN_M - 1.0  # it waits at the line


def test_an_hdv_that_goes_first_is_the_predecessor_even_if_ordered_later() -> None:
    """The junction's one order can put an HDV after a CAV that pairwise lets it go first
    (a CAV later in the order was already through); at a crossing that HDV is the CAV's
    predecessor all the same, at a merge the order stands."""
    from numba import types
    from numba.typed import Dict

    from ocbf_traffic.control.coordinator import hdv_first_points

    def pred_of_cav(decision: int, clear: float) -> int:
        # rows: 0 the CAV (12 m before the CP), 1 the HDV (30 m before it, other branch),
        # 2 a vehicle that passed the CP long ago (the CAV's predecessor by the keys)
        veh, is_cav = np.array([0, 1, 2]), np.array([True, False, True])
        decided = Dict.empty(key_type=types.int64, value_type=types.int8)
        decided[1 * 3 + 0] = np.int8(decision)  # HDV 1, CAV 0 (n_demand 3)
        pred = np.array([2, 0, -1])
        hdv_first_points(pred, np.array([1.0, 2.0, -1e12]),
                         _rows(np.arange(3), np.zeros(3), [0, 1, 1], [12.0, 30.0, -100.0]),
                         _vehicles(veh), relations_args(3, is_cav=is_cav, decided=decided,
                                                        cps=_cps(clear=np.array([clear]))))
        return int(pred[0])

    assert pred_of_cav(1, 1.6) == 1        # the HDV goes first: it is the predecessor
    assert pred_of_cav(2, 1.6) == 2        # the CAV goes first: the keys stand
    assert pred_of_cav(1, np.nan) == 2     # a merge: the order is the keys'


def test_a_cav_waiting_at_the_stop_line_is_not_after_every_hdv_still_coming() -> None:
    """A CAV is predicted as it can go (accelerating), not at constant speed: standing at
    the stop line it goes before an HDV with the right of way that it is predicted to reach
    the junction 2 s before, and after a nearer one."""
    from ocbf_traffic.control.coordinator import PRIORITY_GAP_S, cav_arrival

    # accelerating at 1.5 m/s^2 from rest over the junction's 27 m: out after 6 s
    out = cav_arrival(0.0, 27.0, 0.0, 1.5, 15.0)
    assert out == pytest.approx(6.0)
    assert cav_arrival(0.0, 200.0, 15.0, 1.5, 15.0) == pytest.approx(200.0 / 15.0)
    args = dict(t=0.0, v_h=15.0, o_h=120.0, d_c=0.5, v_c=0.0, o_c=27.0,
                hdv_must_yield=False, hdv_has_priority=True, crossing=True, decel=3.0,
                accel=1.5, v_top=15.0)
    there = cav_arrival(0.0, 0.5, 0.0, 1.5, 15.0)  # at the junction: 0.8 s
    far = 15.0 * (there + PRIORITY_GAP_S) + 15.0   # the HDV arrives 1 s after that margin
    near = 15.0 * (there + PRIORITY_GAP_S) - 15.0
    assert not _hdv_first(d_h=far, **args)
    assert _hdv_first(d_h=near, **args)
    # without the right of way the HDV goes first only if predicted there first
    equal = {**args, "hdv_has_priority": False}
    assert _hdv_first(d_h=0.3 * 15.0, **equal)
    assert not _hdv_first(d_h=3.0 * 15.0, **equal)  # 3 s away, and it can still stop


def test_a_cav_that_cannot_stop_before_the_area_goes_before_one_that_can() -> None:
    """A CAV 3 m before a crossing at 4 m/s (it cannot stop before the area) is not put
    after a CAV of another branch that still can stop: their order flipped there once, and
    the first braked to a stop inside the area. The same at a merge (city: a right-turner
    stopped 3.6 m before the point, inside the 5 m where two cars touch, and the straight
    CAV first now drove into its side). (coordinator.commit_order; its invariants on random
    states: tests/control/test_commit_order.py.)"""
    from ocbf_traffic.control.coordinator import commit_order, new_commits

    def keys(d_s: float, v_s: float, touch: float, d_r: float = 3.0) -> np.ndarray:
        key = np.array([2.0, 1.0])  # row 0 the near CAV, ordered after row 1
        commit_order(key, _rows(np.arange(2), np.zeros(2), np.zeros(2), [d_r, d_s]),
                     _vehicles(np.arange(2), v=[4.0, v_s]), np.arange(2), np.full(2, -1),
                     relations_args(2, is_cav=np.array([True, True]), commit_decel=3.0,
                                    decel=6.0, commits=new_commits(),
                                    cp_arrival=np.zeros(2, np.bool_),
                                    cps=_cps(touch=np.array([touch, 0.0]),
                                             junction=np.zeros(2, np.int64))))
        return key

    assert keys(14.0, 3.7, 1.6)[0] < 1.0               # moved before the one that can stop
    k = keys(3.5, 6.0, 1.6)                            # neither can stop: their order stands
    assert k[1] < k[0] < 1.0
    assert keys(14.0, 3.7, np.nan)[0] == 2.0           # no touch distance: the keys stand
    # a merge's touch distance reaches further back (city: 5 m): 6.5 m before the point at
    # 4 m/s (2.7 m to stop) it can stop before a crossing's 1.6 m, not before the merge's
    assert keys(20.0, 3.7, 1.6, d_r=6.5)[0] == 2.0
    assert keys(20.0, 3.7, 5.0, d_r=6.5)[0] < 1.0


def test_a_cav_waiting_at_its_stop_line_for_a_waiting_hdv_goes_after_a_while() -> None:
    """Both standing at their stop lines, the CAV letting the HDV go first: after
    STANDOFF_STEPS steps the CAV goes (the HDV waits for someone else; through the CAVs'
    own order that was the CAV itself: a standoff of the four stop lines)."""
    from numba import types
    from numba.typed import Dict

    from ocbf_traffic.control.coordinator import STANDOFF_STEPS, stream_keys

    # one junction at 100 m; vehicle 0 an HDV with the right of way standing 0.1 m before
    # it (predicted there in 1 s), vehicle 1 a CAV standing 0.3 m before it; links cross
    decided = Dict.empty(key_type=types.int64, value_type=types.int8)
    prohibits = np.zeros((1, 2, 2), dtype=np.bool_)
    prohibits[0, 0, 1] = True  # link 0 (the HDV's) makes link 1 yield
    foes = np.array([[[0, 2], [2, 0]]], dtype=np.int8)

    def hdv_first() -> bool:
        k = stream_keys(50.0, _vehicles(np.arange(2), [0, 1], [99.9, 99.7], [0.0, 0.0]),
                        np.array([0, 1]), np.array([-1, -1]), relations_args(
                            2, v_nominal=10.0, is_cav=np.array([False, True]), decel=3.0,
                            accel=1.5, decided=decided, junctions=_junctions(
                                [[100.0], [100.0]], [[120.0], [120.0]], [[0], [1]],
                                prohibits, foes)))
        return bool(k[0, 0] < k[1, 0])

    firsts = [hdv_first() for _ in range(STANDOFF_STEPS + 10)]
    assert all(firsts[:STANDOFF_STEPS - 1])
    assert not any(firsts[STANDOFF_STEPS:])  # and it keeps going while the HDV waits


@pytest.mark.parametrize("v_later", [0.0, 8.0])
def test_a_cav_before_its_line_goes_if_the_hdv_waits_for_a_standing_later_cav(
        v_later: float) -> None:
    """An HDV at its stop line with the right of way over CAV B (standing 5 m before its
    line), which goes first there, lets CAV A, later in the order than B, go first (A has
    the right of way over it). Standing, A waits for B and the HDV for A: after
    STANDOFF_STEPS B goes (x2 intersection, share 0.75, seed 1: 23 vehicles stuck). With A
    moving there is no standoff: the HDV goes after A and B waits for it."""
    from numba import types
    from numba.typed import Dict

    from ocbf_traffic.control.coordinator import STANDOFF_STEPS, stream_keys

    # one junction at 100 m; vehicle 0 the HDV 0.1 m before it, 1 CAV B 5 m before it
    # (entered first), 2 CAV A 16 m before it (entered 5 s later); every pair of links
    # crosses; the HDV's link makes B's yield, A's link makes the HDV's yield
    decided = Dict.empty(key_type=types.int64, value_type=types.int8)
    prohibits = np.zeros((1, 3, 3), dtype=np.bool_)
    prohibits[0, 0, 1] = True
    prohibits[0, 2, 0] = True
    foes = np.full((1, 3, 3), 2, dtype=np.int8)
    hdv_b = 0 * 3 + 1  # the (HDV, B) pair's key in ``decided``

    def hdv_before_b() -> bool:
        stream_keys(50.0, _vehicles(np.arange(3), np.arange(3), [99.9, 95.0, 84.0],
                                    [0.0, 0.0, v_later]),
                    np.array([0, 1, 2]), np.array([-1, -1, -1]), relations_args(
                        3, entry_t=np.array([0.0, 0.0, 5.0]), v_nominal=10.0,
                        is_cav=np.array([False, True, True]), decel=3.0, accel=1.5,
                        decided=decided, junctions=_junctions(
                            np.full((3, 1), 100.0), np.full((3, 1), 120.0),
                            [[0], [1], [2]], prohibits, foes)))
        return decided[hdv_b] != 2
    firsts = [hdv_before_b() for _ in range(STANDOFF_STEPS + 10)]
    assert all(firsts[:STANDOFF_STEPS - 1])
    if v_later == 0.0:
        assert not any(firsts[STANDOFF_STEPS:])  # and it keeps going while the HDV waits
    else:
        assert all(firsts)


def test_a_cav_in_the_junction_goes_before_one_standing_before_it() -> None:
    """At a crossing, a CAV inside the junction ordered after a CAV standing before it goes
    first (a CAV at its stop line waited for an HDV that waited, in the junction, for the
    CAV inside, which waited for the one at the stop line: a gridlock), and stays first
    whatever the other does next; a moving CAV before the junction keeps its place."""
    from numba import types
    from numba.typed import Dict

    from ocbf_traffic.control.coordinator import inside_first

    decided = Dict.empty(key_type=types.int64, value_type=types.int8)

    def keys(x_in: float, v_out: float, x_out: float = 95.0) -> np.ndarray:
        # row 0: the CAV on path 0 at x_in (its junction from 100 m), 16 m before the CP;
        # row 1: the CAV on path 1 at x_out (its junction from 100 m), first in the order
        key = np.array([2.0, 1.0])
        inside_first(key, _rows(np.arange(2), np.zeros(2), [0, 1], [16.0, 9.0]),
                     _vehicles(np.arange(2), np.arange(2), [x_in, x_out], [0.0, v_out]),
                     relations_args(2, is_cav=np.array([True, True]), decided=decided,
                                    cps=_cps(junction=np.zeros(1, np.int64),
                                             clear=np.array([1.6])),
                                    junctions=_junctions([[100.0], [100.0]])))
        return key

    assert keys(99.0, 0.0)[0] == 2.0          # not in the junction yet: the keys stand
    assert keys(101.0, 3.0)[0] == 2.0         # the other is moving: the keys stand
    assert not len(decided)
    assert keys(101.0, 0.0)[0] < 1.0          # inside, the other standing: it goes first
    assert keys(101.0, 3.0)[0] < 1.0          # and stays first once the other moves
    assert keys(101.0, 3.0, 101.0)[0] < 1.0   # whatever the other does: no flip back


@pytest.mark.parametrize("v_hdv,v_cav,hdv_first", [
    (1.0, 0.0, True),    # the CAV stands, the HDV moves off its line: the HDV goes
    (0.0, 0.0, False),   # both stand: the CAV's right of way
    (1.0, 5.0, False),   # the CAV moves: the prediction and the right of way
])
def test_an_hdv_moving_off_its_line_goes_before_a_standing_cav(v_hdv: float, v_cav: float,
                                                                hdv_first: bool) -> None:
    """A CAV that stands is told 0 (``HOLD_V``): SUMO's driver then goes even where it
    should yield, and the CAV waits for it once it moves (city: an HDV left its internal
    stop as a held CAV started to cross). A CAV moving keeps its right of way."""
    from numba import types
    from numba.typed import Dict

    from ocbf_traffic.control.coordinator import stream_keys

    # one junction at 100 m; vehicle 0 an HDV 0.5 m before it, vehicle 1 a CAV 0.3 m
    # before it whose link has the right of way over the HDV's; the links cross
    decided = Dict.empty(key_type=types.int64, value_type=types.int8)
    prohibits = np.zeros((1, 2, 2), dtype=np.bool_)
    prohibits[0, 1, 0] = True  # link 1 (the CAV's) makes link 0 yield
    foes = np.array([[[0, 2], [2, 0]]], dtype=np.int8)
    k = stream_keys(50.0, _vehicles(np.arange(2), [0, 1], [99.5, 99.7], [v_hdv, v_cav]),
                    np.array([0, 1]), np.array([-1, -1]), relations_args(
                        2, v_nominal=10.0, is_cav=np.array([False, True]), decel=3.0,
                        accel=1.5, decided=decided, junctions=_junctions(
                            [[100.0], [100.0]], [[120.0], [120.0]], [[0], [1]], prohibits,
                            foes)))
    assert bool(k[0, 0] < k[1, 0]) == hdv_first
    assert decided[0 * 2 + 1] == (1 if hdv_first else 2)


def test_a_slow_cav_goes_before_a_crossing_hdv_only_if_out_of_the_junction_first() -> None:
    """Against an HDV with the right of way where they cross, a CAV that reaches the
    junction 2 s before it also has to be out of it before the HDV is: a left-turner 0.5 m
    before the junction at 1.2 m/s, 2.3 s before the opposing HDV at 15 m/s 40 m away,
    needs 4.5 s to leave it, the HDV 4 s (x2 intersection, share 0.25, seed 4: -5.5 m at
    the CP). A CAV at speed clears the junction long before such an HDV."""
    from ocbf_traffic.control.coordinator import PRIORITY_GAP_S, cav_arrival

    common = dict(t=0.0, hdv_must_yield=False, hdv_has_priority=True, decel=3.0,
                  accel=1.5, v_top=15.0)
    slow = dict(d_h=40.0, v_h=15.0, o_h=60.0, d_c=0.5, v_c=1.2, o_c=20.5)
    # the junction-entry test alone puts the CAV first ...
    assert cav_arrival(0.0, 0.5, 1.2, 1.5, 15.0) + PRIORITY_GAP_S < 40.0 / 15.0
    # ... but it leaves the junction after the HDV
    assert cav_arrival(0.0, 20.5, 1.2, 1.5, 15.0) > 60.0 / 15.0
    assert _hdv_first(**slow, **common, crossing=True)
    assert not _hdv_first(**slow, **common, crossing=False)  # a merge: as before
    fast = dict(d_h=70.0, v_h=15.0, o_h=90.0, d_c=20.0, v_c=10.0, o_c=40.0)
    assert not _hdv_first(**fast, **common, crossing=True)


@pytest.mark.parametrize("v_hdv,hdv_first", [(0.0, False), (2.0, True)])
def test_in_a_merge_an_hdv_standing_before_the_junction_waits_for_a_cav_in_it(
        v_hdv: float, hdv_first: bool) -> None:
    """Where they merge the one nearer the merge goes first, but not an HDV standing at its
    line before a CAV in the junction: SUMO's driver takes the CAV for its leader and waits
    (city, share 0.5, seed 2: a right-turner at its line, a straight CAV standing 11 m into
    the junction for it, 4 vehicles stuck). One moving off its line goes first."""
    from numba import types
    from numba.typed import Dict

    from ocbf_traffic.control.coordinator import stream_keys

    # one junction entered at 100 m; vehicle 0 the HDV 0.1 m before it (out 9 m after the
    # entry: nearer the merge), vehicle 1 a CAV 11 m into it (out 30 m after the entry);
    # the HDV's link has the right of way; the links merge
    decided = Dict.empty(key_type=types.int64, value_type=types.int8)
    prohibits = np.zeros((1, 2, 2), dtype=np.bool_)
    prohibits[0, 0, 1] = True
    foes = np.array([[[0, 1], [1, 0]]], dtype=np.int8)
    k = stream_keys(50.0, _vehicles(np.arange(2), [0, 1], [99.9, 111.0], [v_hdv, 0.0]),
                    np.array([0, 1]), np.array([-1, -1]), relations_args(
                        2, v_nominal=10.0, is_cav=np.array([False, True]), decel=3.0,
                        accel=1.5, decided=decided, junctions=_junctions(
                            [[100.0], [100.0]], [[109.0], [130.0]], [[0], [1]], prohibits,
                            foes)))
    assert bool(k[0, 0] < k[1, 0]) == hdv_first


def test_an_hdv_in_a_points_area_holds_the_cavs_that_can_still_stop_before_it():
    """cologne8: SUMO's internal stop of a left-turner (an HDV) is 4.4 m before a crossing
    whose bodies touch 5.2 m out, and the CAV it waited for drove into it. A CAV that can
    still stop before the area has that HDV as its predecessor there, also inside the
    junction (cologne3: a CAV crept over the junction's entry behind such an HDV, and
    inside it was no longer held); one that can no longer stop before the area keeps the
    old rule (the HDV 2 m before the point at most)."""
    from ocbf_traffic.control.coordinator import occupied_points

    # rows: the CAV's (row 0) and the HDV's (row 1) at CP 0, other branches
    r_veh, r_cp, r_branch = np.array([0, 1]), np.array([0, 0]), np.array([3, 4])
    veh, is_cav = np.array([0, 1]), np.array([True, False])
    touch = np.array([5.2, 0.0])

    def held(d_cav, v_cav, d_hdv=4.4):
        pred = np.full(2, -1, dtype=np.int64)
        occupied_points(pred, _rows(r_veh, r_cp, r_branch, [d_cav, d_hdv]),
                        _vehicles(veh, v=[v_cav, 0.0]),
                        relations_args(2, is_cav=is_cav, occupied_m=7.0, decel=3.0,
                                       cps=_cps(touch=touch)))
        return pred[0] == 1

    assert held(70.0, 10.0)     # far out: 16.7 m to stop, 64.8 m to the area
    assert held(8.0, 1.0)       # inside the junction, creeping: 2.8 m to the area
    assert not held(8.0, 5.0)   # 4.2 m to stop: too late, it goes on
    assert not held(20.0, 10.0)
    # on the point itself (within 2 m), the HDV holds every CAV
    assert held(8.0, 5.0, d_hdv=1.5)
    assert not held(8.0, 5.0, d_hdv=2.5)


def test_a_cav_yields_to_a_predecessor_that_will_not_clear_the_crossing_in_time():
    """ingolstadt7's `cluster_1041665625…`: a CAV crept at 0.3 m/s into a crossing that its
    predecessor, creeping too (faster than 0.1 m/s: not standing), had not cleared; the
    bodies touched. A CAV now yields to a predecessor that, at their speeds, clears the
    area after the CAV would reach it; not to one that clears it first."""
    from ocbf_traffic.control.barriers import ConflictRows, LateralPairs, StepVehicles
    from ocbf_traffic.control.controller import RELAX_PARAMS, YieldGeometry, yield_points

    c, touch, length = 3.0, 3.0, 5.0
    params = np.zeros(len(RELAX_PARAMS))
    for k, val in (("length", length), ("dt", 0.1), ("phi", 1.8), ("delta", 7.5)):
        params[RELAX_PARAMS.index(k)] = val
    cps = YieldGeometry(clear=np.array([c, np.nan]), touch=np.array([touch, 0.0]),
                         yields=np.array([1.0, 1.0]))
    # row 0 the CAV's, 4 m before the point (the junction 10 m before it): at 0.3 m/s 3.3 s
    # from the area; row 1 its predecessor's, 6 m past the point (its rear 1 m past: in
    # the area, 2 m from clearing it: 6.7 s at 0.3 m/s)
    rows_veh, rows_d = np.array([0, 1]), np.array([4.0, -6.0])
    rows_L, rows_J, rows_cp = np.array([106.0, 120.0]), np.array([96.0, 110.0]), np.zeros(2, int)
    rows = ConflictRows(veh=rows_veh, slot=np.zeros(2, int), cp=rows_cp, pred=np.array([-1, 0]),
                        L=rows_L, d=rows_d, J=rows_J)
    x_all = np.array([100.0, 126.0])
    out = []
    for v in ((0.3, 0.3), (0.3, 8.0)):
        pairs = LateralPairs(row=np.array([0]), pred=np.array([1]), sigma=np.zeros(1),
                             stop_at=np.zeros(1), area=np.zeros(1))
        veh = StepVehicles(x=x_all, v=np.array(v), a=np.zeros(2), path=np.zeros(2, int),
                       veh=np.arange(2))
        got = yield_points(pairs, rows, cps, veh, -3.0, params)
        out.append(got[0])
        assert pairs.area[0] == 4.0 - touch  # where the bodies first touch, for the cap
    assert np.isfinite(out[0]) and out[0] <= 4.0 - touch + 1e-9  # stop before the area
    assert np.isinf(out[1])  # at 8 m/s it is clear long before


def test_a_cav_yields_to_the_hdv_it_waits_for_at_its_nearest_point():
    """``yielding``: per standing CAV the HDV that is its conflict predecessor at its
    nearest CP where it can still stop before the area and that has not cleared that point;
    none for a CAV still moving (the next step's order may send it first, into the HDV told
    to go: city, share 0.5, seed 1), where it can no longer stop, where its predecessor is
    a CAV, or where it has none; reset every step (cologne8's `26110729`, share 0.5: a
    CAV's nearest such predecessor had passed the point 197 m before, and SUMO was told to
    let that one ignore the CAV, not the HDV at the merge it waited for)."""
    from ocbf_traffic.control.coordinator import yielding

    # vehicles (positions = demand indices): 0, 1 CAVs, 2, 3 HDVs; rows: CAV 0 at two CPs
    # (its predecessors HDV 3 at 30 m, HDV 2 at 10 m), CAV 1 at one (its predecessor CAV 0)
    veh, is_cav = np.arange(4), np.array([True, True, False, False])
    r_veh = np.array([0, 0, 1, 2, 3])
    r_cp = np.array([0, 1, 1, 1, 0])
    r_d = np.array([30.0, 10.0, 12.0, 5.0, 3.0])
    # row 0 after HDV 3 (row 4), row 1 after HDV 2 (row 3), CAV 1 after CAV 0 (row 1)
    pred = np.array([4, 3, 1, -1, -1])
    touch = np.array([2.0, 2.0])
    cavs = np.array([0, 1])
    yield_to = np.full(4, 7, dtype=np.int64)  # stale values are reset

    def run(v0):
        yielding(pred, _rows(r_veh, r_cp, np.zeros(5), r_d), _vehicles(veh, v=[v0, 0.0, 0.0, 0.0]),
                 cavs, relations_args(4, is_cav=is_cav, cps=_cps(touch=touch), decel=3.0,
                                      occupied_m=7.0, yield_to=yield_to))
        return yield_to[:2].tolist()

    assert run(0.0) == [2, -1]     # the nearest point (10 m): HDV 2; CAV 1 after a CAV
    assert run(0.5) == [-1, -1]    # moving: it may yet go first
    r_d[3] = -7.5  # HDV 2 cleared its point (its rear 2.5 m past it): HDV 3's turn
    assert run(0.0) == [3, -1]
    r_d[3], r_d[1] = 5.0, 1.0  # CAV 0 inside the area of the 10 m point: too late there
    assert run(0.0) == [3, -1]


def test_an_hdv_moving_in_the_junction_goes_before_a_cav_that_can_still_stop() -> None:
    """At a merge, an HDV moving in the junction goes before a CAV not yet in it that can
    still stop, whatever the prediction and the pair's memory said (cologne3's `360082`, the
    hour, seed 6: a CAV standing 0.1 m before its line was put first by its shorter way to
    the merge as the driver came in at 7 m/s, and the order flipped back 1.7 s later, the CAV
    in the junction: a collision). Not once the CAV cannot stop, nor for an HDV standing in
    the junction or one that has left it; where they cross, the prediction decides for a CAV
    still moving."""
    from ocbf_traffic.control.coordinator import pair_order

    hdv, cav = Approach(-0.5, 7.0, 17.3), Approach(0.1, 0.0, 4.6)
    for first in (False, True):
        for old in (0, 1, 2):
            assert pair_order(first, np.int8(old), np.int8(1), hdv, cav, True, False,
                              False) == (True, 1)
    coming = Approach(20.0, 5.0, 35.0)  # 20 m before a crossing at 5 m/s: it can stop
    assert pair_order(False, np.int8(2), np.int8(2), hdv, coming, True, False, False)[0] \
        is False
    # a CAV 0.5 m before the junction at 4 m/s cannot stop: the pair's memory stands
    moving = Approach(0.5, 4.0, 5.0)
    assert pair_order(False, np.int8(2), np.int8(2), hdv, moving, True, True, False)[0] \
        is False
    # the HDV standing in the junction: at a merge, the one nearer the merge (the CAV)
    standing = Approach(-0.5, 0.0, 17.3)
    assert pair_order(False, np.int8(2), np.int8(1), standing, cav, True, False, False)[0] \
        is False
    # the HDV out of the junction: nothing to wait for
    assert pair_order(False, np.int8(2), np.int8(2), hdv, cav, False, False, False)[0] is False


def test_a_cav_passing_back_into_its_zone_is_released_and_ordered_as_sumo_drives_it() -> None:
    """A CAV straight on from its path's exit into a path of the same zone (its route passes
    the zone again; Coordinator.passes_back marks it 3) leaves the CZ at that step: it is
    among the exits (released to SUMO) and, still in the CZ, among the HDVs from then on;
    the others keep the rules they had (one that left before and is back is SUMO's too)."""
    from ocbf_traffic.control.coordinator import cz_transitions

    status = np.array([3, 1, 2, 0], dtype=np.int8)
    c = relations_args(4, status=status, entry_t=np.zeros(4))
    veh = np.arange(4, dtype=np.int64)
    x = np.zeros(4)  # every one in the CZ of the one-path table (exit at 0 m)
    entered, exited, cavs, located, hdvs = cz_transitions(1.0, x, np.zeros(4, np.int64), veh,
                                                          c)
    assert exited.tolist() == [0]
    assert hdvs.tolist() == [0, 2] and cavs.tolist() == [1, 3] and entered.tolist() == [3]
    assert status.tolist() == [2, 1, 2, 1] and c.is_cav.tolist() == [False, True, False, True]
    # the next step: it stays SUMO's, and is not released again
    entered, exited, cavs, located, hdvs = cz_transitions(1.1, x, np.zeros(4, np.int64), veh,
                                                          c)
    assert exited.tolist() == [] and hdvs.tolist() == [0, 2]
