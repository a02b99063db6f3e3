"""The SUMO session: the one module that talks to SUMO (libsumo in-process, or TraCI).

SUMO state comes in as numpy arrays once per step; commands for the controlled vehicles go
out once per step. Everything else in the package works on those arrays. With libsumo the
per-vehicle calls are made in C++ (``sumo_bridge.cpp``, built on first use).
"""

from __future__ import annotations

import hashlib
import importlib.machinery
import importlib.util
import math
import os
import subprocess
import sys
import sysconfig
from collections.abc import Sequence
from dataclasses import dataclass
from itertools import repeat
from pathlib import Path
from typing import Any

import numpy as np

from ocbf_traffic.errors import Interrupted, SumoError
from ocbf_traffic.sim.geometry import speed_limit
from ocbf_traffic.sim.ssm import SSMDevice
from ocbf_traffic.sim.tripinfo import ARGS as TRIPINFO_ARGS

#: Speed mode of externally controlled CAVs: every check off (the controller is responsible
#: for safety); bit 5 has inverted meaning, so 32 also ignores right of way in junctions.
SPEED_MODE_CONTROLLED = 32
SPEED_MODE_DEFAULT = 31
#: Lane-change mode 0: no lane changes at all (vehicles are inserted on their path's lane).
LANE_CHANGE_MODE_CONTROLLED = 0
LANE_CHANGE_MODE_DEFAULT = 1621
#: A CAV braking to below this speed (m/s) is told 0: it stands. SUMO's drivers yield to a
#: vehicle with the right of way that creeps towards the junction, at any speed above
#: about 3e-5 m/s within some 25 m of it, and not to one standing (measured on the
#: intersection, SUMO 1.28: a minor-road driver waited for good for a CAV at 5e-5 m/s 16 m
#: before the junction, and went at once with it at 0). The barrier functions stop a CAV
#: asymptotically, at 1e-13 to 2e-2 m/s for minutes; there the HDV waited for the CAV and
#: the CAV for the HDV (high-demand intersection, city).
HOLD_V = 0.05


@dataclass
class StepState:
    """All vehicles in the network after one step (arrays aligned with ``ids``)."""

    time: float
    ids: list[str]
    lane: list[str]
    lane_pos: np.ndarray
    speed: np.ndarray
    accel: np.ndarray
    fuel_mg_s: np.ndarray | None  # None: read on demand with SumoSession.fuel
    departed: list[str]
    arrived: list[str]
    collisions: list[dict[str, Any]]
    #: With the session's ``vehicle_ids`` and ``lane_ids``: each vehicle's position in the
    #: first and its lane's in the second (``len(lane_ids)``: a lane not in it).
    veh: np.ndarray | None = None
    lane_code: np.ndarray | None = None

    def subset(self, keep: np.ndarray) -> StepState:
        """The same step without the vehicles where ``keep`` is False."""
        idx = np.flatnonzero(keep)
        return StepState(self.time, [self.ids[i] for i in idx], [self.lane[i] for i in idx],
                         self.lane_pos[idx], self.speed[idx], self.accel[idx],
                         None if self.fuel_mg_s is None else self.fuel_mg_s[idx],
                         self.departed, self.arrived, self.collisions,
                         None if self.veh is None else self.veh[idx],
                         None if self.lane_code is None else self.lane_code[idx])


def sumo_binary(gui: bool = False) -> str:
    """Path of the ``sumo`` (or ``sumo-gui``) binary of the eclipse-sumo package."""
    import sumo

    return os.path.join(sumo.SUMO_HOME, "bin", "sumo-gui" if gui else "sumo")


def _sumo_home() -> str:
    import sumo

    return sumo.SUMO_HOME


class SumoSession:
    """One SUMO simulation; a context manager that always closes SUMO, also on errors."""

    def __init__(self, net_file: Path, route_file: Path, dt: float, seed: int, *,
                 v_max: float, backend: str = "libsumo", tripinfo_file: Path | None = None,
                 log_file: Path | None = None, extra_args: Sequence[str] = (),
                 gui: bool = False, gui_delay_ms: float = 0.0, lane_speeds: str = "v_max",
                 signals_off: Sequence[str] = (), begin: float = 0.0,
                 vehicle_ids: Sequence[str] | None = None, lane_ids: Sequence[str] = (),
                 ssm: SSMDevice | None = None):
        if backend not in ("libsumo", "traci"):
            raise ValueError(f"backend {backend!r}: allowed libsumo, traci")
        if gui and backend != "traci":
            raise ValueError("the GUI runs through TraCI: backend='traci'")
        self.backend = backend
        # read() codes vehicles and lanes by their positions in these (StepState.veh,
        # .lane_code); also an empty demand's none (None: no codes)
        self._vid = None if vehicle_ids is None else {v: i for i, v in enumerate(vehicle_ids)}
        self._lane_ids = list(lane_ids)
        self._lane_code = {ln: i for i, ln in enumerate(self._lane_ids)}
        self.gui = gui
        self.dt = dt
        self.v_max = v_max
        self.lane_speeds = lane_speeds
        self.signals_off = tuple(signals_off)
        self.args = [
            "-n", str(net_file), "-r", str(route_file),
            "--step-length", f"{dt:g}",
            *(("--begin", f"{begin:g}") if begin else ()),
            "--step-method.ballistic", "true",
            "--collision.action", "warn",
            "--collision.check-junctions", "true",
            "--collision.mingap-factor", "0",
            "--time-to-teleport", "-1",
            "--seed", str(seed),
            "--no-step-log", "true",
            "--duration-log.disable", "true",
        ]
        if tripinfo_file is not None:  # the trips of vehicles still driving too (tripinfo)
            self.args += ["--tripinfo-output", str(tripinfo_file), *TRIPINFO_ARGS]
        if log_file is not None:
            self.args += ["--log", str(log_file)]
        if ssm is not None:  # every vehicle carries SUMO's SSM device (sim/ssm.py)
            self.args += ssm.args()
        if gui:  # start at once, close with the run, wait gui_delay_ms per step
            self.args += ["--start", "--quit-on-end", "--delay", f"{gui_delay_ms:g}",
                          "--window-size", "1280,960"]
        self.args += list(extra_args)
        self._s: Any = None
        self._get: _Getters | None = None
        self._bridge: _Bridge | None = None
        #: How the per-vehicle state and commands cross to SUMO: "bridge" (libsumo's C++
        #: functions called from sumo_bridge.cpp), "swig" (libsumo's Python getters) or
        #: "traci"; "swig" says why when the bridge was not available.
        self.exchange = backend
        # The speed each externally controlled vehicle was last told (SUMO keeps it until it
        # is told another; released and removed vehicles are forgotten).
        self._held: dict[str, float] = {}
        self._ignoring: dict[str, str] = {}  # SUMO's driver -> the CAVs it does not wait for
        self._collisions: list[dict[str, Any]] = []
        self.version = ""
        self.collision_total = 0
        self.teleports = 0

    # -- lifecycle ---------------------------------------------------------------------------
    def __enter__(self) -> SumoSession:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def start(self) -> None:
        """Start SUMO; every lane gets the speed limit ``v_max`` (turns keep their curve speed)."""
        os.environ.setdefault("SUMO_HOME", _sumo_home())
        if self.backend == "libsumo":
            import libsumo as s
        else:
            import traci as s
        try:
            s.start([sumo_binary(self.gui), *self.args])
        except Exception as exc:  # libsumo raises its own exception types
            raise SumoError(f"SUMO failed to start: {_sumo_message(exc)}") from None
        self._s = s
        self._get = _Getters.of(s, self.backend)
        if self.backend == "libsumo":
            self._bridge, self.exchange = _Bridge.load()
            if self._bridge is not None:  # also without: the last session's index goes
                self._bridge.index(list(self._vid or ()), self._lane_ids)
        self.version = s.getVersion()[1]
        self._set_speed_limits()
        for tls in self.signals_off:
            s.trafficlight.setProgram(tls, "off")

    def close(self) -> None:
        """Close SUMO (idempotent); flushes SUMO's own outputs such as tripinfo."""
        if self._s is not None:
            s, self._s = self._s, None
            try:
                s.close()
            except Exception:  # closing after a SUMO error must not mask that error
                pass

    def _set_speed_limits(self) -> None:
        # Both arms share the same limits (geometry.speed_limit): with "v_max", lanes at the
        # network's design speed (its fastest normal lane) get v_max and the curves keep
        # netconvert's curve speed; with "net" every lane keeps its own; capped at v_max.
        s = self._s
        lanes = s.lane.getIDList()
        design = max(s.lane.getMaxSpeed(ln) for ln in lanes if not ln.startswith(":"))
        for ln in lanes:
            speed = s.lane.getMaxSpeed(ln)
            limit = speed_limit(speed, design, self.v_max, self.lane_speeds)
            if limit != speed:
                s.lane.setMaxSpeed(ln, limit)

    # -- stepping ----------------------------------------------------------------------------
    def step(self) -> StepState:
        """Advance one step and read the state of every vehicle in the network."""
        self.advance()
        return self.read()

    def advance(self) -> None:
        """Advance SUMO by one step (collisions and teleports are counted here)."""
        s = self._s
        try:
            s.simulationStep()
        except Interrupted:  # SIGTERM during the step: the run stops, SUMO did not fail
            raise
        except Exception as exc:
            raise SumoError(f"SUMO step failed: {_sumo_message(exc)}") from None
        self._collisions = [
            {"collider": c.collider, "victim": c.victim, "type": c.type, "lane": c.lane,
             "pos_m": c.pos, "collider_speed_mps": c.colliderSpeed,
             "victim_speed_mps": c.victimSpeed}
            for c in s.simulation.getCollisions()
        ]
        self.collision_total += len(self._collisions)
        self.teleports += s.simulation.getStartingTeleportNumber()

    def read(self, *, bridge: bool = True) -> StepState:
        """The state of every vehicle in the network after the last :meth:`advance`
        (``bridge=False``: through libsumo's Python getters even with the bridge, to
        measure one against the other; the same values).

        Four getters per vehicle, called in C++ by the bridge (:class:`_Bridge`: one call
        per step), else through libsumo's Python getters or TraCI. Variable subscriptions
        of the same four values (made at departure, read with
        ``getAllSubscriptionResults``) were measured dearer than the Python getters
        (issue 14, merging at ``demand.scale = 1.6``, SUMO arm, per step: ``simulationStep``
        14.5-15.4 -> 19.9-20.2 us, this read 21.1-22.9 -> 24.7-25.0 us;
        docs/performance-history.md); fuel is read on demand by
        :meth:`fuel`, only for the vehicles that are recorded (its getter evaluates the
        emission model, the dearest of all).
        """
        s, g = self._s, self._get
        if self._bridge is not None and bridge:
            t, ids, lane, (lane_pos, speed, accel), codes, departed, arrived = self._bridge.read()
            veh, lane_code = codes if self._vid is not None else (None, None)
            return StepState(t, ids, lane, lane_pos, speed, accel, None, departed, arrived,
                             self._collisions, veh, lane_code)
        ids = list(s.vehicle.getIDList())
        n = len(ids)
        lane = list(map(g.lane, ids))
        veh = lane_code = None
        if self._vid is not None:  # map(): no Python frame per vehicle
            veh = np.fromiter(map(self._vid.__getitem__, ids), np.int64, n)
            lane_code = np.fromiter(map(self._lane_code.get, lane,
                                        repeat(len(self._lane_code))), np.int64, n)
        return StepState(
            time=s.simulation.getTime(),
            ids=ids,
            lane=lane,
            lane_pos=np.fromiter(map(g.lane_pos, ids), float, n),
            speed=np.fromiter(map(g.speed, ids), float, n),
            accel=np.fromiter(map(g.accel, ids), float, n),
            fuel_mg_s=None,
            departed=list(s.simulation.getDepartedIDList()),
            arrived=list(s.simulation.getArrivedIDList()),
            collisions=self._collisions,
            veh=veh,
            lane_code=lane_code,
        )

    def fuel(self, ids: Sequence[str], *, bridge: bool = True) -> np.ndarray:
        """Fuel consumption (mg/s) of ``ids`` in the current step (``bridge``: as
        :meth:`read`)."""
        if self._bridge is not None and bridge:
            return self._bridge.fuel(ids)
        return np.fromiter(map(self._get.fuel, ids), float, len(ids))

    def min_expected(self) -> int:
        """Vehicles loaded or waiting to depart plus those running (0 means all are done)."""
        return int(self._s.simulation.getMinExpectedNumber())

    # -- commands ----------------------------------------------------------------------------
    def take_control(self, ids: Sequence[str]) -> None:
        """Hand vehicles to the external controller (no SUMO checks, no lane changes)."""
        v = self._s.vehicle
        for i in ids:
            v.setSpeedMode(i, SPEED_MODE_CONTROLLED)
            v.setLaneChangeMode(i, LANE_CHANGE_MODE_CONTROLLED)

    def release(self, ids: Sequence[str]) -> None:
        """Hand vehicles back to SUMO's car-following."""
        v = self._s.vehicle
        for i in ids:
            v.setSpeed(i, -1)
            self._held.pop(i, None)
            v.setSpeedMode(i, SPEED_MODE_DEFAULT)
            v.setLaneChangeMode(i, LANE_CHANGE_MODE_DEFAULT)

    def lanes_ahead(self, veh_id: str, lane: str) -> tuple[str, ...]:
        """The normal lanes SUMO means the vehicle to drive after ``lane`` (its current
        lane): the continuation of its best lanes (empty if SUMO has none)."""
        for best in self._s.vehicle.getBestLanes(veh_id):
            if best[0] == lane:
                return tuple(best[5][1:])
        return ()

    def route_index(self, veh_id: str) -> int:
        """The index of the vehicle's edge in its route (on an internal lane: the edge it
        came from)."""
        return int(self._s.vehicle.getRouteIndex(veh_id))

    def on_lanes(self, lanes: Sequence[str]) -> dict[str, list[tuple[str, float, float]]]:
        """Per lane: the vehicles whose front is on it, as (id, lane position, length)."""
        v, ln = self._s.vehicle, self._s.lane
        return {lane: [(i, v.getLanePosition(i), v.getLength(i))
                       for i in ln.getLastStepVehicleIDs(lane)] for lane in lanes}

    def leaders(self, ids: Sequence[str], dist: Sequence[float]) -> list[tuple[str, float]]:
        """SUMO's leader of each vehicle within ``dist`` (m) along its route, past the ends
        of the lanes too: its id (``""``: none) and how far its front is ahead of the
        vehicle's front (m)."""
        v = self._s.vehicle
        out = []
        for i, d in zip(ids, dist, strict=True):
            lead = v.getLeader(i, float(d))
            if lead and lead[0]:
                out.append((lead[0], lead[1] + v.getMinGap(i) + v.getLength(lead[0])))
            else:
                out.append(("", math.nan))
        return out

    def yield_to(self, pairs: Sequence[tuple[str, str]]) -> None:
        """This step's ``(driver, CAV)`` pairs: SUMO's driver does not wait for that CAV at
        junctions (its ``junctionModel.ignoreIDs``), as the CAV waits for it; the pairs of
        the last step that are gone are undone (drivers that left are skipped)."""
        want: dict[str, list[str]] = {}
        for h, c in pairs:
            want.setdefault(h, []).append(c)
        now = {h: " ".join(sorted(cs)) for h, cs in want.items()}
        if not now and not self._ignoring:
            return
        v = self._s.vehicle
        for h in set(self._ignoring) | set(now):
            value = now.get(h, "")
            if self._ignoring.get(h, "") != value:
                try:
                    v.setParameter(h, "junctionModel.ignoreIDs", value)
                except self._s.TraCIException:  # left the network
                    pass
        self._ignoring = now

    def set_headway(self, ids: Sequence[str], tau: float, min_gap: float) -> None:
        """Give vehicles SUMO's car-following headway ``tau`` (s) and standstill gap
        ``min_gap`` (m)."""
        v = self._s.vehicle
        for i in ids:
            v.setTau(i, tau)
            v.setMinGap(i, min_gap)

    def reroute(self, veh_id: str, via: Sequence[str], lane: str, destination: str,
                onward: Sequence[str] = ()) -> tuple[str, ...]:
        """Send a vehicle along the edges ``via`` (from the edge of its ``lane`` on), then by
        SUMO's fastest route to ``destination`` (through whichever of the edges ``onward``
        gives the fastest, where given: the last lane of ``via`` leads only there); where
        that cannot be reached, its route ends with ``via``. Returns its new route."""
        v = self._s.vehicle
        edge = lane.rsplit("_", 1)[0]
        edges = list(via[list(via).index(edge):]) if edge in via else list(via)
        if onward and destination not in edges:
            ways = [(r.travelTime, e) for e in onward
                    for r in (self._s.simulation.findRoute(e, destination),) if r.edges]
            if ways:
                edges.append(min(ways)[1])
        v.setRoute(veh_id, edges)
        if destination not in edges:
            try:
                v.setVia(veh_id, edges[1:])
                v.changeTarget(veh_id, destination)
                if list(v.getRoute(veh_id)[:len(edges)]) != edges:
                    v.setRoute(veh_id, edges)
            except Exception:  # no route from the path's exit to the destination
                v.setRoute(veh_id, edges)
        return tuple(v.getRoute(veh_id))

    def remove(self, ids: Sequence[str]) -> None:
        """Take vehicles out of the network (an OCBF admission hold at the CZ entry)."""
        for i in ids:
            self._s.vehicle.remove(i)
            self._held.pop(i, None)

    def add(self, veh_id: str, route: str, type_id: str, lane: int, pos: float,
            speed: float) -> None:
        """Insert a vehicle now at a given lane, position and speed (released from a hold)."""
        self._s.vehicle.add(veh_id, route, typeID=type_id, depart="now", departLane=str(lane),
                            departPos=f"{pos:.3f}", departSpeed=f"{speed:.3f}")

    # -- the GUI ---------------------------------------------------------------------------
    def color(self, changes: Sequence[tuple[str, tuple[int, ...]]]) -> None:
        """Colour vehicles in the GUI: ``(vehicle, RGBA 0-255)`` pairs."""
        for vid, rgba in changes:
            self._s.vehicle.setColor(vid, rgba)

    def draw_polygon(self, poly_id: str, shape: Sequence[tuple[float, float]],
                     rgba: tuple[int, ...], fill: bool = True, layer: int = 10) -> None:
        """A polygon in the GUI (e.g. the CZ boundary)."""
        self._s.polygon.add(poly_id, [tuple(map(float, p)) for p in shape], rgba, fill=fill,
                            layer=layer)

    def draw_point(self, poi_id: str, x: float, y: float, rgba: tuple[int, ...]) -> None:
        """A point of interest in the GUI (a conflict point), labelled with its id."""
        self._s.poi.add(poi_id, float(x), float(y), rgba, poiType=poi_id, layer=11)

    def frame(self, x0: float, y0: float, x1: float, y1: float) -> None:
        """Zoom the GUI's view onto the box ``(x0, y0)-(x1, y1)``."""
        self._s.gui.setBoundary(self._s.gui.DEFAULT_VIEW, x0, y0, x1, y1)

    def screenshot(self, path: Path, width: int, height: int) -> None:
        """Save the GUI's view as an image after the next step (SUMO's gui.screenshot)."""
        self._s.gui.screenshot(self._s.gui.DEFAULT_VIEW, str(path), width, height)

    def apply(self, ids: Sequence[str], speed_now: np.ndarray, u: np.ndarray) -> None:
        """Hold acceleration ``u`` over the next step: speed ``v + u*dt`` (never below 0;
        0 when braking to below :data:`HOLD_V`).

        A vehicle whose target is exactly the speed it was last told is not told again:
        SUMO holds a commanded speed until it is told another (a third of the commands of
        CAVs cruising at their reference speed), so the step is the same. Through the
        bridge every CAV is told (a call there costs less than the check)."""
        if self._bridge is not None:
            self._bridge.command(ids, speed_now, u, self.dt)
            return
        held, set_speed, dt = self._held, self._get.set_speed, self.dt
        # Python floats for the few CAVs of a step (numpy's ufuncs cost ~1 us each here):
        # the same IEEE operations as ``np.maximum(v + u * dt, 0.0)``, NaN kept, -0.0 -> 0.0.
        for i, v, a in zip(ids, speed_now.tolist(), u.tolist(), strict=True):
            v = v + a * dt
            if v <= 0.0 or (v < HOLD_V and a < 0.0):
                v = 0.0
            if held.get(i) != v:
                set_speed(i, v)
                held[i] = v


@dataclass(frozen=True)
class _Getters:
    """The per-vehicle calls of the hot loop, resolved once per session.

    For libsumo these are the SWIG built-ins the ``libsumo.vehicle`` wrappers forward to
    (same C++ calls, one Python frame less per vehicle: about 30 % of the read cost);
    TraCI keeps its public API.
    """

    lane: Any
    lane_pos: Any
    speed: Any
    accel: Any
    fuel: Any
    set_speed: Any

    @classmethod
    def of(cls, s: Any, backend: str) -> _Getters:
        v = s.vehicle
        public = cls(v.getLaneID, v.getLanePosition, v.getSpeed, v.getAcceleration,
                     v.getFuelConsumption, v.setSpeed)
        if backend != "libsumo":
            return public
        try:
            from libsumo import _libsumo as raw

            return cls(raw.vehicle_getLaneID, raw.vehicle_getLanePosition,
                       raw.vehicle_getSpeed, raw.vehicle_getAcceleration,
                       raw.vehicle_getFuelConsumption, raw.vehicle_setSpeed)
        except (ImportError, AttributeError):  # another libsumo build: the wrappers work
            return public


#: Compiler flags of the bridge: no contraction of ``v + u*dt`` into an FMA (the same IEEE
#: operations as the Python path).
_BRIDGE_FLAGS = ("-O2", "-ffp-contract=off", "-shared", "-fPIC", "-std=c++17")
#: The libsumo functions the bridge calls, in the order of its NAMES.
_BRIDGE_CALLS = ("Vehicle::getIDList", "Vehicle::getLaneID", "Vehicle::getLanePosition",
                 "Vehicle::getSpeed", "Vehicle::getAcceleration",
                 "Vehicle::getFuelConsumption", "Vehicle::setSpeed", "Simulation::getTime",
                 "Simulation::getDepartedIDList", "Simulation::getArrivedIDList")


class _Bridge:
    """The step loop's per-vehicle libsumo calls made in C++ (``sumo_bridge.cpp``, a Python
    extension module): the state read, the fuel read and the speed commands, one call each
    per step.

    The C++ functions are libsumo's own, found in the library the Python module loaded, so
    the values are the same doubles and strings as through its Python getters. The module
    is built with the system's C++ compiler the first time (next to this one, in
    ``__pycache__``, named by a hash of the source, the flags, Python and libsumo)."""

    def __init__(self, mod: Any):
        self._mod = mod
        self._grow(256)

    def _grow(self, cap: int) -> None:
        # Buffers at fixed addresses (a numpy array's ``.ctypes`` costs ~2 us per call).
        self._cap = cap
        self._out, self._codes = np.zeros((3, cap)), np.zeros((2, cap), np.int64)
        self._v, self._u = np.zeros(cap), np.zeros(cap)
        self._out_p, self._codes_p, self._v_p, self._u_p = (
            a.ctypes.data for a in (self._out, self._codes, self._v, self._u))

    def index(self, vehicle_ids: list[str], lane_ids: list[str]) -> None:
        """:meth:`read` codes vehicles and lanes by their positions in these (no vehicle
        ids: it codes nothing)."""
        self._mod.index(vehicle_ids, lane_ids)

    @classmethod
    def load(cls) -> tuple[_Bridge | None, str]:
        """The bridge and ``"bridge"``, or None and ``"swig (why not)"`` when it cannot be
        built or does not match this libsumo (``OCBF_SUMO_BRIDGE=0`` turns it off)."""
        if os.environ.get("OCBF_SUMO_BRIDGE", "1") == "0":
            return None, "swig (OCBF_SUMO_BRIDGE=0)"
        try:
            from libsumo import _libsumo

            sumo_lib = os.path.realpath(_libsumo.__file__)
            path = _build_bridge(sumo_lib)
            loader = importlib.machinery.ExtensionFileLoader("sumo_bridge", str(path))
            mod = importlib.util.module_from_spec(
                importlib.util.spec_from_file_location("sumo_bridge", path, loader=loader))
            loader.exec_module(mod)
            code = mod.init(sumo_lib)
        except (ImportError, OSError, subprocess.SubprocessError) as exc:
            return _no_bridge(" ".join(str(exc).split())[:200])
        if code:
            return _no_bridge(f"libsumo::{_BRIDGE_CALLS[code - 1]} not found in "
                              f"{sumo_lib}" if code > 0 else "libsumo's library is not loaded")
        return cls(mod), "bridge"

    def read(self) -> tuple[float, list[str], list[str], np.ndarray, np.ndarray, list[str],
                            list[str]]:
        """The time, every vehicle's id and lane, fresh (3, n) block of lane position,
        speed and acceleration and (2, n) block of vehicle and lane codes (in
        ``getIDList``'s order; the codes after :meth:`index`), the ids departed and
        arrived."""
        try:
            got = self._mod.read(self._out_p, self._codes_p, self._cap)
            if isinstance(got, int):  # more vehicles than the buffer holds: nothing read
                self._grow(2 * got)
                got = self._mod.read(self._out_p, self._codes_p, self._cap)
        except RuntimeError as exc:
            raise SumoError(f"SUMO read failed: {_sumo_message(exc)}") from None
        t, ids, lanes, departed, arrived = got
        n = len(ids)
        return (t, ids, lanes, self._out[:, :n].copy(), self._codes[:, :n].copy(), departed,
                arrived)

    def fuel(self, ids: list[str]) -> np.ndarray:
        """Fuel consumption (mg/s) of ``ids`` in the current step."""
        n = len(ids)
        if n > self._cap:
            self._grow(2 * n)
        try:
            self._mod.fuel(ids, self._v_p)
        except RuntimeError as exc:
            raise SumoError(f"SUMO fuel read failed: {_sumo_message(exc)}") from None
        return self._v[:n].copy()

    def command(self, ids: list[str], speed_now: np.ndarray, u: np.ndarray,
                dt: float) -> None:
        """``setSpeed`` of each of ``ids`` to ``v + u*dt`` (:meth:`SumoSession.apply`)."""
        n = len(ids)
        if n > self._cap:
            self._grow(2 * n)
        self._v[:n] = speed_now
        self._u[:n] = u
        try:
            self._mod.command(ids, self._v_p, self._u_p, dt, HOLD_V)
        except RuntimeError as exc:
            raise SumoError(f"SUMO command failed: {_sumo_message(exc)}") from None


def _no_bridge(why: str) -> tuple[None, str]:
    print(f"ocbf-traffic: libsumo's Python getters are used, the C++ bridge is not available "
          f"({why}): same results, slower", file=sys.stderr)
    return None, f"swig ({why})"


def _build_bridge(sumo_lib: str) -> Path:
    """The bridge's shared library for this source, flags and libsumo, built once."""
    src = Path(__file__).with_name("sumo_bridge.cpp")
    st = os.stat(sumo_lib)
    inc = sysconfig.get_paths()["include"]
    key = hashlib.sha256(src.read_bytes() + repr((_BRIDGE_FLAGS, inc, sys.version, sumo_lib,
                                                  st.st_size, st.st_mtime_ns)).encode())
    key = key.hexdigest()[:16]
    name = f"sumo_bridge-{key}.so"
    for where in (src.parent / "__pycache__",  # as numba's cache; else the user's cache
                  Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "ocbf-traffic"):
        if (where / name).exists():
            return where / name
        try:
            where.mkdir(parents=True, exist_ok=True)
        except OSError:
            continue
        if os.access(where, os.W_OK):
            break
    out = where / name
    tmp = out.with_name(f".{out.name}.{os.getpid()}.tmp")  # workers may build at once
    cxx = os.environ.get("CXX", "c++")
    try:
        done = subprocess.run([cxx, *_BRIDGE_FLAGS, f"-I{inc}", "-o", str(tmp), str(src), "-ldl"],
                              capture_output=True, text=True, timeout=120)
        if done.returncode:
            lines = done.stderr.strip().splitlines() or ["?"]
            raise subprocess.SubprocessError(
                f"{cxx} failed: {next((ln for ln in lines if 'error' in ln), lines[0])}")
        os.replace(tmp, out)
    except FileNotFoundError:
        raise subprocess.SubprocessError(f"no C++ compiler ({cxx})") from None
    finally:
        tmp.unlink(missing_ok=True)
    return out


def _sumo_message(exc: BaseException) -> str:
    msg = str(exc).strip() or type(exc).__name__
    return " ".join(msg.split())
