"""The braking cap of the lateral rows (barriers.braking_cap): a CAV that can stop before a
point's area is never asked for more braking than it has; no feasible QP changes."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from ocbf_traffic.control.barriers import (
    ROW_PARAMS,
    CAVs,
    ConflictRows,
    LateralPairs,
    SpeedLimits,
    StepVehicles,
    braking_cap,
)
from ocbf_traffic.control.controller import ACTIVE_BITS, GROUPS, QP_PARAMS, ocbf_step

U_MIN, K_SPEED = -3.0, 4.0


def _params() -> np.ndarray:
    p = dict(phi=1.8, delta=7.5, k=1.0, k_speed=K_SPEED, k_feas=1.0, scale_delta=0.0,
             feasibility=1.0, phi_s=0.5, comfort_decel=2.0, v_max=15.0, v_min=0.0, m_lat=1.0,
             dt=0.1, epsilon=10.0, p_s=1.0, u_max=2.0, pacbf=0.0, pacbf_p_max=5.0,
             pacbf_w_p=1.0)
    return np.array([p[k] for k in (*ROW_PARAMS, *QP_PARAMS)])


def _step(v_i: float, d_i: float, d_j: float, v_j: float, area: float):
    """One CAV (position 0) at ``d_i`` before a crossing whose area begins ``area`` ahead of
    it, its conflict predecessor (position 1, another path) ``d_j`` before the point."""
    x = np.array([150.0 - d_i, 150.0 - d_j])
    veh = StepVehicles(x=x, v=np.array([v_i, v_j]), a=np.zeros(2), path=np.array([0, 1]),
                       veh=np.arange(2))
    cavs = CAVs(pos=np.array([0]), leader=np.array([-1]), gap=np.array([np.nan]),
                u_ref=np.zeros(1), v_ref=np.array([v_i]), x_ref=x[:1].copy(),
                u_lo=np.array([U_MIN]), u_stop=np.array([U_MIN]))
    rows = ConflictRows(veh=np.array([0, 1]), slot=np.zeros(2, int), cp=np.zeros(2, int),
                        pred=np.array([1, -1]), L=np.full(2, 150.0), d=np.array([d_i, d_j]),
                        J=np.full(2, 140.0))
    pairs = LateralPairs(row=np.array([0]), pred=np.array([1]), sigma=np.zeros(1),
                         stop_at=np.full(1, np.inf), area=np.array([area]))
    limits = SpeedLimits(np.full((2, 1), np.inf), np.full((2, 1), np.inf), np.ones((2, 1)))
    weights = np.array([ACTIVE_BITS[k] for k in (*GROUPS, "u_min", "u_max")])
    sol, margins, bits, *_ = ocbf_step(veh, cavs, rows, pairs, limits, _params(), weights)
    return sol.u[0], int(sol.status[0]), bool(margins.capped[0]), margins.lateral[0]


def test_a_standing_cav_before_the_area_waits_feasibly_for_a_predecessor_far_back():
    """cologne3's cluster: CAVs standing in queues 60 m before a crossing whose predecessor
    crawls in another queue 45 m further back (the plain lateral margin about -50 m) had no
    admissible control: the rows asked for braking at a stand. Capped, the QP is solved and
    the CAV stays (u = 0); inside the area it cannot stop before, it stays infeasible."""
    u, status, capped, lat = _step(v_i=0.0, d_i=63.0, d_j=109.0, v_j=0.0, area=60.0)
    assert lat < -40.0 and status == 0 and capped and u == 0.0
    u, status, capped, _ = _step(v_i=0.0, d_i=3.0, d_j=109.0, v_j=0.0, area=0.2)
    assert status != 0 and not capped  # no stop before the area: the plain rows


def test_a_moving_cav_that_can_stop_before_the_area_brakes_as_hard_as_it_may():
    """Entering at 11 m/s towards a stop 40 m ahead behind crawling predecessors (the
    traced case): the rows asked for more than ``u_min``; capped, the QP brakes at
    ``u_min``. At 11 m/s 15 m from the area it can no longer stop: infeasible, as before."""
    u, status, capped, _ = _step(v_i=11.0, d_i=80.0, d_j=100.0, v_j=1.0, area=40.0)
    assert status == 0 and capped and u == U_MIN
    u, status, capped, _ = _step(v_i=11.0, d_i=18.0, d_j=100.0, v_j=1.0, area=15.0)
    assert status != 0 and not capped


def test_a_cav_in_its_safe_set_is_not_touched_by_the_cap():
    """A predecessor far ahead (the CAV well inside its lateral safe set): no cap."""
    u, status, capped, lat = _step(v_i=8.0, d_i=80.0, d_j=10.0, v_j=8.0, area=75.0)
    assert lat > 0 and status == 0 and not capped and u > U_MIN


@settings(max_examples=300, deadline=None)
@given(a=st.floats(0.0, 50.0), b=st.floats(-1e3, 1e3), floor=st.floats(-6.0, 0.0))
def test_the_cap_changes_no_feasible_row_and_admits_the_floor(a, b, floor):
    """Whatever the row ``a u <= b`` (an upper bound, ``a >= 0``): where some admissible
    ``u >= floor`` met it (then ``floor`` does), the cap leaves it as it was; else the
    capped row admits ``u = floor`` (the hardest braking), and only there is it reported
    capped."""
    b2, capped = braking_cap(a, b, floor)
    if a * floor <= b:
        assert b2 == b and not capped
    else:
        assert capped and a * floor <= b2 and b2 > b
