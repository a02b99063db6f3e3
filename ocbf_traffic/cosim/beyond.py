"""What a CAV sees past the blind end of its path: SUMO's leaders there, placed on its path.

A path ends where the map's CZ ends (an exit cut short by the next junction, a lane that
leaves the zone); a CAV must still not drive into what stands beyond that end. Each step
the CAVs close enough to a blind end to need it (:func:`~ocbf_traffic.sim.traffic.
beyond_queries`) ask SUMO for their leaders past it, and each leader is placed on the CAV's
path coordinates (:func:`~ocbf_traffic.sim.traffic.see_beyond`).
"""

from __future__ import annotations

import numpy as np

from ocbf_traffic.scenario.config import Scenario
from ocbf_traffic.sim.geometry import Geometry
from ocbf_traffic.sim.session import StepState, SumoSession
from ocbf_traffic.sim.traffic import PathTable, beyond_queries, blind_ends, see_beyond


class BeyondView:
    """The leaders past the blind ends of the CAVs' paths, step by step (it keeps, per
    pair, where the leader was seen last: the speed at which the gap grows comes from it)."""

    def __init__(self, sc: Scenario, geom: Geometry, table: PathTable, is_cav: np.ndarray,
                 vid: dict[str, int]) -> None:
        self.blind = blind_ends(geom, table)
        #: whether any path has a blind end (else the view is never asked)
        self.on = bool(np.isfinite(self.blind).any())
        self.last_lane = np.array([table.lane_code[geom.paths[n].lane_sequence[-1]]
                                   for n in table.names], dtype=np.int64)
        self.brake = -float(sc.vehicle.u_min_weakest)
        self.phi = sc.ocbf.phi
        # per path code: the lanes past its blind end (where a vehicle goes on from it)
        self.beyond_of = [geom.beyond_lanes.get(geom.paths[n].exit_lane, ())
                          for n in table.names]
        self.is_cav, self.vid = is_cav, vid
        self.prev: dict[tuple[int, int], tuple[float, float]] = {}

    def __call__(self, sim: SumoSession, st: StepState, veh: np.ndarray, path: np.ndarray,
                 lane_in: np.ndarray, x: np.ndarray):
        """SUMO's leaders past the blind ends of the CAVs' paths, placed on their paths,
        with the speed at which the gap to them grows (not their own: SUMO's leader there
        may be turning away), the CAV's own at first sight. Returns ``(path, lane, x,
        speed, lane_seen, x_seen)``: the last two what the recorder measures, those
        placements only that are on the leader's own path's coordinates (it records each
        vehicle on its own path)."""
        blind, vid = self.blind, self.vid
        q, dist = beyond_queries(x, st.speed, path, self.is_cav[veh], blind, self.phi,
                                 self.brake)
        if not len(q):
            self.prev.clear()
            return path, lane_in, x, st.speed, lane_in, x
        found = sim.leaders([st.ids[i] for i in q.tolist()], dist)
        step_of = np.full(len(self.is_cav), -1, dtype=np.int64)
        step_of[veh] = np.arange(len(veh))
        lead = np.array([step_of[vid[lid]] if lid in vid else -1 for lid, _ in found],
                        dtype=np.int64)
        ahead = np.array([a for _, a in found])
        # Also one whose front has gone on past the end onto another lane than the CAV's
        # next, its rear still on the exit lane: not SUMO's leader of the CAV (it follows
        # the CAV's own lanes), but there to be driven into.
        occupied = sim.on_lanes(sorted({ln for f in q.tolist()
                                        for ln in self.beyond_of[path[f]]}))
        for k, f in enumerate(q.tolist()):
            for ln in self.beyond_of[path[f]]:
                for lid, pos, length in occupied[ln]:
                    a = blind[path[f]] - x[f] + pos
                    j = step_of[vid[lid]] if lid in vid else -1
                    if pos < length and j >= 0 and not a >= ahead[k]:  # NaN: none yet
                        lead[k], ahead[k] = j, a
        own = path
        path, lane, x, speed = path.copy(), lane_in.copy(), x.copy(), st.speed.copy()
        placed = see_beyond(path, lane, x, q, lead, ahead, self.last_lane, blind)
        lane_seen, x_seen = lane, x
        seen = {}
        for f, j, a, mine in zip(q.tolist(), lead.tolist(), ahead.tolist(), placed.tolist(),
                                 strict=True):
            if not mine:
                # not placed, placed for another CAV (the nearest first), or on a path of
                # its own: its speed stays SUMO's (it may be a CAV whose own QP reads it)
                continue
            if own[j] not in (path[f], -1):  # on another path's coordinates
                if x_seen is x:
                    lane_seen, x_seen = lane.copy(), x.copy()
                lane_seen[j], x_seen[j] = lane_in[j], np.nan
            pair = (int(veh[f]), int(veh[j]))
            t_a = self.prev.get(pair)
            v_gap = (st.speed[f] + (a - t_a[1]) / (st.time - t_a[0])
                     if t_a is not None and st.time > t_a[0] else st.speed[f])
            speed[j] = min(max(v_gap, 0.0), st.speed[j])
            seen[pair] = (st.time, a)
        self.prev.clear()
        self.prev.update(seen)
        return path, lane, x, speed, lane_seen, x_seen
