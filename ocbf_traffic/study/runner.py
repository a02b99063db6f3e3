"""One run: demand, SUMO session, controller and recorder wired together.

Data flows one way per step: SUMO state in (session), path coordinates (traffic),
controller (coordinator + QPs, OCBF arm only), commands out (session), records written.
"""

from __future__ import annotations

import contextlib
import gc
import math
import os
import platform
import signal
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from ocbf_traffic import control
from ocbf_traffic._version import __version__
from ocbf_traffic.atomic import write_json_atomic
from ocbf_traffic.control.controller import OCBFController
from ocbf_traffic.control.interface import Controller, StepInput
from ocbf_traffic.control.noise import NoiseModel
from ocbf_traffic.errors import Interrupted, UserError
from ocbf_traffic.scenario.config import Scenario
from ocbf_traffic.scenario.demand import (
    VTYPE,
    DemandTable,
    demand_of,
    vehicle_classes,
    write_routes,
)
from ocbf_traffic.sim import traffic
from ocbf_traffic.sim.geometry import Geometry, lane_shapes, load_geometry, speed_limit
from ocbf_traffic.sim.session import SumoSession
from ocbf_traffic.sim.traffic import (
    PathTable,
    RouteMatcher,
    beyond_queries,
    blind_ends,
    see_beyond,
)
from ocbf_traffic.study.appearance import GuiPainter, categories, cz_marks
from ocbf_traffic.study.recording import Recorder

#: Phases of the per-step cost split (``timings`` in run.json, seconds each).
TIMING_PHASES = ("sumo_step", "state_read", "coordinator", "qp", "command", "recording")


def make_controller(sc: Scenario, geom: Geometry, table: PathTable,
                    demand: DemandTable) -> Controller | None:
    """The controller of the scenario's arm (None for SUMO's own car-following)."""
    if sc.controller == "sumo":
        return None
    if sc.controller == "ocbf":
        return OCBFController(sc, geom, table, demand.vehicles,
                              admit=demand.source == "flows",
                              is_cav=vehicle_classes(sc, len(demand)))
    raise UserError(f"controller {sc.controller!r}: allowed ocbf, sumo")


def geometry_of(sc: Scenario) -> Geometry:
    """The scenario's CZ geometry (bad input raises a one-line :class:`UserError`)."""
    return load_geometry(sc.net_file, sc.cz.junctions, sc.cz.length_m, sc.cz.exit_length_m,
                         name=sc.network, min_approach_m=sc.vehicle.length_m,
                         stop_decel=-float(sc.vehicle.u_min_weakest))


def free_flow_s(sc: Scenario, geom: Geometry, table: PathTable) -> np.ndarray:
    """Per path code: the time from the CZ entry to its exit at the lanes' speed limits
    (those both arms drive with, :func:`ocbf_traffic.sim.geometry.speed_limit`)."""
    out = np.empty(len(table.names))
    for code, name in enumerate(table.names):
        out[code] = sum((e - s_) / speed_limit(v, geom.design_speed, sc.vehicle.v_max,
                                                sc.lane_speeds)
                        for s_, e, v in geom.paths[name].speed_limits)
    return out


def zone_record(geom: Geometry) -> dict[str, Any]:
    """What the CZ was made of (run.json ``cz``): junctions, approaches and where they are
    shorter than asked, exits, signals switched off, lanes and loops left out, paths."""
    z = geom.zone
    return {
        "junctions": list(z.junctions),
        "approaches": [{"stop_lane": a.stop_lane, "entry_lane": a.lane,
                        "entry_pos_m": a.entry_pos_m, "length_m": a.length_m,
                        "shortened": a.shortened} for a in z.approaches],
        "exits": [{"lane": ln, "length_m": length, "shortened": why}
                  for ln, length, why in z.exits],
        "signals": list(z.signals), "ignored_lanes": dict(z.ignored_lanes),
        "loops_left_out": z.loops, "paths": list(geom.paths),
    }


def signals_off(sc: Scenario, geom: Geometry) -> tuple[str, ...]:
    """Traffic lights switched off: the CZ junctions' in the OCBF arm, and in the SUMO arm
    with ``baseline.signals = "off"``."""
    if sc.controller == "ocbf" or sc.baseline.signals == "off":
        return geom.zone.signals if geom.zone else ()
    return ()


def versions(sumo_version: str = "") -> dict[str, str]:
    """Versions of everything that produced a result."""
    import numpy
    import pandas
    import piqp
    import pyarrow

    return {
        "ocbf_traffic": __version__,
        "sumo": sumo_version,
        "python": sys.version.split()[0],
        "numpy": numpy.__version__,
        "pandas": pandas.__version__,
        "piqp": getattr(piqp, "__version__", "unknown"),
        "pyarrow": pyarrow.__version__,
        "platform": platform.platform(),
    }


def prepare_out(out: Path) -> Path:
    """Create the output folder or fail with one clear line."""
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / ".write-test"
        probe.write_text("")
        probe.unlink()
    except OSError as exc:
        raise UserError(f"output folder {str(out)!r} cannot be written: {exc.strerror}") from None
    return out


def run(sc: Scenario, out: str | Path, *, progress: bool = False, backend: str = "libsumo",
        tripinfo: bool = False, demand: DemandTable | None = None, gui: bool = False,
        gui_delay_ms: float = 0.0, screenshot: Path | None = None,
        on_step: Callable[[SumoSession], None] | None = None) -> dict[str, Any]:
    """Run one scenario into the folder ``out``; returns the summary row (also in
    summary.parquet; :func:`ocbf_traffic.study.results.read_run` reads everything back).

    ``on_step``: called with the session after each step, outside the timed phases (the
    bench's probe of the state exchange).

    ``backend``: ``"libsumo"`` (in-process) or ``"traci"`` (a socket). ``demand`` replaces
    the generated Poisson demand by explicit vehicles (e.g. a lone CAV or a constructed
    conflict; see :func:`ocbf_traffic.scenario.demand.explicit`).

    ``gui``: watch the run live in sumo-gui (through TraCI; needs a display), waiting
    ``gui_delay_ms`` per step, the vehicles coloured by what drives them
    (:mod:`ocbf_traffic.study.appearance`), the CZ boundary and the conflict points drawn;
    ``screenshot``: save the GUI's view at the end of the run (PNG). The outputs are those
    of the same run without the GUI.
    """
    with _collector() as start_loop:
        out = Path(out)
        if gui:
            if not os.environ.get("DISPLAY"):
                raise UserError("--gui needs a display and DISPLAY is not set; on a machine "
                                "without a screen start a virtual one: Xvfb :99 & DISPLAY=:99 "
                                "ocbf-traffic run ... --gui")
            if not math.isfinite(gui_delay_ms) or gui_delay_ms < 0:
                raise UserError(f"--gui-delay-ms {gui_delay_ms!r}: must be a number >= 0")
            backend = "traci"
        elif screenshot is not None:
            raise UserError("--gui-screenshot needs --gui")
        prepare_out(out)
        geom = geometry_of(sc)
        # A leader that took another branch at a split counts until its rear has cleared it.
        table = PathTable.from_geometry(geom, diverge_clear_m=sc.vehicle.length_m + 2.0)
        demand = demand_of(sc, geom) if demand is None else demand
        # Who is a CAV (the same vehicles in every run of the seed); the SUMO arm's drivers are
        # all human.
        is_cav = (vehicle_classes(sc, len(demand)) if sc.controller == "ocbf"
                  else np.zeros(len(demand), dtype=bool))
        routes = write_routes(sc, geom, demand, out / "routes.rou.xml", is_cav)
        controller = make_controller(sc, geom, table, demand)
        vid = {v: i for i, v in enumerate(demand.vehicles["veh_id"])}
        # Each vehicle's path code, shared with the recorder; a route file's vehicles get
        # theirs when they reach the CZ (RouteMatcher), until then they are on none (x NaN).
        matcher = None
        if demand.source == "routes":
            matcher = RouteMatcher(geom, table, list(demand.vehicles["route"]), is_cav)
            veh_path = np.zeros(len(demand), dtype=np.int64)
        else:
            veh_path = np.array([table.code[p] for p in demand.vehicles["path"]], dtype=np.int64)
        recorder = Recorder(out, sc, table, demand.vehicles, veh_path, free_flow_s(sc, geom, table),
                            controller.step_columns if controller else None, is_cav=is_cav)
        # Outside the CZ the OCBF arm's vehicles are CAVs driven by SUMO's car-following with
        # the CAV's headway, so that they reach the CZ entry inside their rear-end safe set.
        approach_headway = (controller is not None and demand.source == "routes")
        cav_ids = ({v for v, c in zip(demand.vehicles["veh_id"], is_cav, strict=True) if c}
                   if approach_headway and not is_cav.all() else None)
        approach_gap = (sc.ocbf.delta + sc.ocbf.sampling_margin_m + sc.demand.entry_buffer_m
                        - sc.vehicle.length_m)
        n_steps = round(sc.duration / sc.dt)
        started = time.perf_counter()
        status = "failed"
        meta: dict[str, Any] = {"status": "running", "scenario": sc.name, "config": sc.to_dict(),
                                "seed": sc.seed, "versions": versions(), "backend": backend,
                                "gui": gui, "cz": zone_record(geom)}
        write_json_atomic(meta, out / "run.json")
        sim = SumoSession(geom.net_file, routes, sc.dt, sc.seed, v_max=sc.vehicle.v_max,
                          backend=backend, log_file=out / "sumo.log", gui=gui,
                          gui_delay_ms=gui_delay_ms, lane_speeds=sc.lane_speeds,
                          signals_off=signals_off(sc, geom),
                          begin=sc.demand.begin_s if demand.source == "routes" else 0.0,
                          tripinfo_file=out / "tripinfo.xml" if tripinfo else None,
                          vehicle_ids=list(demand.vehicles["veh_id"]),
                          lane_ids=sorted(table.lane_code, key=table.lane_code.__getitem__))
        bar = _progress(progress, n_steps, f"{sc.name} [{sc.controller}]")
        noise = NoiseModel(sc.noise, sc.seed)
        # Cost split of the step loop: perf_counter_ns accumulators (about 0.1 us per mark).
        ns = time.perf_counter_ns
        acc = [0] * len(TIMING_PHASES)
        fuel_ns = [0]
        vid_of = vid.__getitem__
        blind = blind_ends(geom, table)
        beyond_on = bool(np.isfinite(blind).any())
        last_lane = np.array([table.lane_code[geom.paths[n].lane_sequence[-1]]
                              for n in table.names], dtype=np.int64)
        brake = -float(sc.vehicle.u_min_weakest)
        # per path code: the lanes past its blind end (where a vehicle goes on from it)
        beyond_of = [geom.beyond_lanes.get(geom.paths[n].exit_lane, ()) for n in table.names]

        beyond_prev: dict[tuple[int, int], tuple[float, float]] = {}

        def _see_beyond(sim, st, veh, path, lane_in, x):
            """SUMO's leaders past the blind ends of the CAVs' paths, placed on their paths
            (:func:`~ocbf_traffic.sim.traffic.see_beyond`), with the speed at which the gap
            to them grows (not their own: SUMO's leader there may be turning away), the
            CAV's own at first sight. Returns ``(path, lane, x, speed, lane_seen,
            x_seen)``: the last two what the recorder measures, those placements only that
            are on the leader's own path's coordinates (it records each vehicle on its own
            path)."""
            q, dist = beyond_queries(x, st.speed, path, is_cav[veh], blind, sc.ocbf.phi, brake)
            if not len(q):
                beyond_prev.clear()
                return path, lane_in, x, st.speed, lane_in, x
            found = sim.leaders([st.ids[i] for i in q.tolist()], dist)
            step_of = np.full(len(is_cav), -1, dtype=np.int64)
            step_of[veh] = np.arange(len(veh))
            lead = np.array([step_of[vid[lid]] if lid in vid else -1 for lid, _ in found],
                            dtype=np.int64)
            ahead = np.array([a for _, a in found])
            # Also one whose front has gone on past the end onto another lane than the
            # CAV's next, its rear still on the exit lane: not SUMO's leader of the CAV
            # (it follows the CAV's own lanes), but there to be driven into.
            occupied = sim.on_lanes(sorted({ln for f in q.tolist() for ln in beyond_of[path[f]]}))
            for k, f in enumerate(q.tolist()):
                for ln in beyond_of[path[f]]:
                    for lid, pos, length in occupied[ln]:
                        a = blind[path[f]] - x[f] + pos
                        j = step_of[vid[lid]] if lid in vid else -1
                        if pos < length and j >= 0 and not a >= ahead[k]:  # NaN: none yet
                            lead[k], ahead[k] = j, a
            own = path
            path, lane, x, speed = path.copy(), lane_in.copy(), x.copy(), st.speed.copy()
            see_beyond(path, lane, x, q, lead, ahead, last_lane, blind)
            lane_seen, x_seen = lane, x
            seen = {}
            for f, j, a in zip(q.tolist(), lead.tolist(), ahead.tolist(), strict=True):
                if j < 0 or not math.isfinite(a) or x[j] != x[f] + a:
                    continue  # not placed, or placed for another CAV (the nearest first)
                if own[j] not in (path[f], -1):  # on another path's coordinates
                    if x_seen is x:
                        lane_seen, x_seen = lane.copy(), x.copy()
                    lane_seen[j], x_seen[j] = lane_in[j], np.nan
                pair = (int(veh[f]), int(veh[j]))
                t_a = beyond_prev.get(pair)
                v_gap = (st.speed[f] + (a - t_a[1]) / (st.time - t_a[0])
                         if t_a is not None and st.time > t_a[0] else st.speed[f])
                speed[j] = min(max(v_gap, 0.0), st.speed[j])
                seen[pair] = (st.time, a)
            beyond_prev.clear()
            beyond_prev.update(seen)
            return path, lane, x, speed, lane_seen, x_seen

        insert_args: list[tuple] | None = None
        loop_start = ns()
        steps_done = 0
        caught: list[BaseException] = []  # interruptions seen by the signal handler

        def fuel_of(ids: list[str]):
            def read(pos: np.ndarray) -> np.ndarray:  # the recorder asks only for what it uses
                t = ns()
                f = sim.fuel([ids[i] for i in pos.tolist()])
                fuel_ns[0] += ns() - t
                return f
            return read

        try:
            with sim, _signals_interrupt(caught), _switch_interval(WRITER_SWITCH_S):
                meta["versions"] = versions(sim.version)
                meta["state_exchange"] = sim.exchange
                # The compiled kernels the loop calls from Python, loaded before it (the recorder
                # loads its own): only those of this arm and QP path, ~0.1 s less than all.
                traffic.warm_up()
                if controller is not None:
                    control.warm_up(sc.ocbf.qp_solver)
                painter = _start_gui(sim, geom) if gui else None
                start_loop()
                loop_start = ns()
                for k in range(n_steps):
                    if screenshot is not None and k == n_steps - 1:
                        sim.screenshot(screenshot, 1280, 960)  # taken at this (the last) step
                    t0 = ns()
                    sim.advance()
                    t1 = ns()
                    st = sim.read()
                    veh, lane = st.veh, st.lane_code
                    if matcher is None:
                        path, x = table.locate_vehicles(veh_path, veh, lane, st.lane_pos)
                    else:
                        x, mismatched = matcher.update(
                            veh, lane, st.lane_pos, veh_path,
                            lambda i, st=st: sim.lanes_ahead(st.ids[i], st.lane[i]),
                            lambda i, st=st: sim.route_index(st.ids[i]))
                        path = veh_path[veh]
                        if controller is not None:
                            for i in (i for i in mismatched if is_cav[veh[i]]):
                                # a CAV cannot change lanes under OCBF (an HDV is SUMO's)
                                matcher.reroute(veh[i], sim.reroute(
                                    st.ids[i], geom.paths[table.names[path[i]]].route_edges,
                                    st.lane[i], demand.vehicles["route"].iat[veh[i]][-1]))
                        if approach_headway and st.departed:
                            sim.set_headway(st.departed if cav_ids is None else
                                            [d for d in st.departed if d in cav_ids],
                                            sc.ocbf.phi, approach_gap)
                    lane_seen, x_seen = lane, x  # what is recorded
                    if controller is not None and beyond_on:
                        path, lane, x, speed_in, lane_seen, x_seen = _see_beyond(
                            sim, st, veh, path, lane, x)
                    else:
                        speed_in = st.speed
                    arrived = np.fromiter(map(vid_of, st.arrived), np.int64, len(st.arrived))
                    extra = None
                    t2 = tc = ns()
                    acc[0] += t1 - t0
                    acc[1] += t2 - t1
                    if controller is not None:
                        xm, vm = noise.measure(x, speed_in)  # what the CAVs' sensors report
                        inp = StepInput(st.time, st.ids, veh, path, lane, xm, vm, st.accel,
                                        st.departed, arrived)
                        hold, ready = controller.admission(inp)
                        t3 = ns()
                        if len(hold):
                            sim.remove([st.ids[i] for i in hold])
                            keep = np.ones(len(st.ids), dtype=bool)
                            keep[hold] = False
                            st = st.subset(keep)
                            veh, path, lane, x = veh[keep], path[keep], lane[keep], x[keep]
                            lane_seen, x_seen = lane_seen[keep], x_seen[keep]
                            xm, vm = xm[keep], vm[keep]
                            inp = StepInput(st.time, st.ids, veh, path, lane, xm, vm,
                                            st.accel, st.departed, arrived)
                        for q in ready:
                            if insert_args is None:  # built once: a pandas row lookup is ~50 us
                                insert_args = list(demand.vehicles[
                                    ["veh_id", "path", "depart_lane", "depart_pos_m",
                                     "depart_speed_mps"]].itertuples(index=False, name=None))
                            vid_q, path_q, lane_q, pos_q, speed_q = insert_args[q]
                            sim.add(vid_q, path_q, VTYPE, int(lane_q), pos_q, speed_q)
                        t4 = ns()
                        c0 = controller.coordinator_ns
                        cmd = controller.step(inp)
                        t5 = ns()
                        if cmd.take:
                            sim.take_control(cmd.take)
                        if cmd.release:
                            sim.release(cmd.release)
                        if len(cmd.pos):
                            ids = st.ids
                            sim.apply([ids[i] for i in cmd.pos.tolist()], st.speed[cmd.pos],
                                      noise.actuate(cmd.u))
                        sim.yield_to(cmd.yields)
                        extra = cmd.extra
                        tc = ns()
                        c = controller.coordinator_ns - c0
                        acc[2] += t3 - t2 + c
                        acc[3] += t5 - t4 - c
                        acc[4] += t4 - t3 + tc - t5
                    fuel_ns[0] = 0
                    recorder.record(st.time, veh, lane_seen, x_seen, st.speed, st.accel,
                                    fuel_of(st.ids),
                                    arrived, st.collisions, extra)
                    t6 = ns()
                    acc[1] += fuel_ns[0]
                    acc[5] += t6 - tc - fuel_ns[0]
                    steps_done = k + 1
                    if caught:  # one that a compiled call swallowed: stop here all the same
                        raise caught[0]
                    if on_step is not None:  # outside the timed phases
                        on_step(sim)
                    if painter is not None:  # outside the timed phases
                        codes = (categories(extra["qp_status"], extra["active_constraints"])
                                 if extra is not None else np.zeros(len(st.ids), np.int8))
                        sim.color(painter.changes(st.ids, codes))
                    if bar is not None and k % 50 == 0:
                        bar[0].update(bar[1], completed=k)
            status = "completed"
        except (KeyboardInterrupt, Interrupted):
            status = "interrupted"
            raise
        except Exception as exc:
            # A signal that lands inside a compiled kernel's call surfaces as another error
            # chained to the interruption: a SystemError ("returned a result with an exception
            # set"), or a TypeError while numba unboxes a typed Dict argument ("can't unbox").
            cause = _interruption(exc) or (caught[0] if caught else None)
            if cause is None:
                meta["error"] = f"{type(exc).__name__}: {' '.join(str(exc).split())}"
                raise
            status = "interrupted"
            raise cause from None
        finally:
            if bar is not None:
                bar[0].stop()
            wall = time.perf_counter() - started
            loop_s = (ns() - loop_start) / 1e9
            timings = {"steps": steps_done, "wall_s": wall, "loop_s": loop_s,
                       **{f"{p}_s": a / 1e9 for p, a in zip(TIMING_PHASES, acc, strict=True)}}
            timings["other_s"] = loop_s - sum(a / 1e9 for a in acc)
            veh_extra = controller.vehicle_columns() if controller else {}
            sum_extra = {"teleports": sim.teleports, "demand_shifted": demand.shifted,
                         "demand_source": demand.source}
            if matcher is not None:
                veh_extra["entry_lane_mismatch"] = matcher.mismatch
                veh_extra["path_switches"] = matcher.switches
                sum_extra["entry_lane_mismatches"] = int(matcher.mismatch.sum())
                sum_extra["path_switches"] = int(matcher.switches.sum())
                veh_extra["reentries"] = matcher.reentries
                sum_extra["reentries"] = int(matcher.reentries.sum())
            summary = recorder.finish(
                status, wall, vehicles_extra=veh_extra or None,
                summary_extra={**sum_extra, **(controller.summary() if controller else {})})
            summary["timings"] = timings  # run.json and the returned row, not summary.parquet
            meta.update(status=status, wall_time_s=wall, summary=summary, timings=timings,
                        files=sorted(p.name for p in out.iterdir() if not p.name.endswith(".tmp")))
            write_json_atomic(meta, out / "run.json")
        return summary


def _start_gui(sim: SumoSession, geom: Geometry) -> GuiPainter:
    """Draw the CZ boundary and the conflict points and frame the view on the CZ."""
    shapes = lane_shapes(geom.net_file)
    polys, points = cz_marks(geom, shapes)
    for poly_id, shape, rgba in polys:
        sim.draw_polygon(poly_id, shape, rgba)
    for poi_id, x, y, rgba in points:
        sim.draw_point(poi_id, x, y, rgba)
    xy = np.array([p for _, shape, _ in polys for p in shape])
    lo, hi = xy.min(axis=0) - 20.0, xy.max(axis=0) + 20.0
    sim.frame(lo[0], lo[1], hi[0], hi[1])
    return GuiPainter()


def _interruption(exc: BaseException) -> BaseException | None:
    """The KeyboardInterrupt or :class:`Interrupted` behind ``exc``, if any (its chain)."""
    seen: set[int] = set()
    while exc is not None and id(exc) not in seen:
        if isinstance(exc, KeyboardInterrupt | Interrupted):
            return exc
        seen.add(id(exc))
        exc = exc.__cause__ or exc.__context__
    return None


@contextlib.contextmanager
def _signals_interrupt(caught: list[BaseException]):
    """Turn SIGTERM into :class:`Interrupted` and SIGINT into KeyboardInterrupt for the
    duration of a run (main thread only), and note each in ``caught``.

    Python runs the handler between two bytecodes, so a run stops within a step and the
    ``finally`` of :func:`run` closes SUMO and writes what was recorded. Where the handler
    runs inside a compiled kernel's argument unboxing, numba replaces the exception by its
    own (or drops it): ``caught`` keeps the interruption for :func:`run` to honour.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum, frame):
        exc = (KeyboardInterrupt() if signum == signal.SIGINT
               else Interrupted(signal.Signals(signum).name))
        caught.append(exc)
        raise exc

    old = {sig: signal.signal(sig, handler) for sig in (signal.SIGTERM, signal.SIGINT)}
    try:
        yield
    finally:
        for sig, h in old.items():
            signal.signal(sig, h)


#: The GIL switch interval during the step loop (s; Python's default 0.005). The recorder's
#: writer thread (:class:`ocbf_traffic.study.recording.StepWriter`) needs the GIL a few
#: times per row group around its write; at the default each time waited out 5 ms
#: intervals, its write started 30-90 ms after it was handed over and a third of the row
#: groups (the merging variant at x4.6) made the loop wait for it. With no thread waiting
#: for the GIL the interval costs nothing.
WRITER_SWITCH_S = 0.0005


@contextlib.contextmanager
def _collector():
    """Python's cyclic garbage collector for one run: off while the run sets up, and from
    the step loop on (the ``start_loop()`` it yields) on again with everything made so far
    frozen out of its reach (``gc.freeze``). The set-up's full collections walked every
    object numba, pandas and the run's tables had made, about 0.1 s of each run; the
    loop's walk only what the loop makes. As it was after the run (a caller's own frozen
    objects stay frozen: then nothing is frozen here)."""
    was = gc.isenabled()
    freeze = gc.get_freeze_count() == 0
    gc.disable()

    def start_loop() -> None:
        if freeze:
            gc.freeze()
        if was:
            gc.enable()

    try:
        yield start_loop
    finally:
        if freeze:
            gc.unfreeze()
        (gc.enable if was else gc.disable)()


@contextlib.contextmanager
def _switch_interval(seconds: float):
    """``sys.setswitchinterval(seconds)`` for the block, then the one before."""
    old = sys.getswitchinterval()
    sys.setswitchinterval(seconds)
    try:
        yield
    finally:
        sys.setswitchinterval(old)


def _progress(enabled: bool, total: int, label: str):
    if not enabled:
        return None
    from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

    bar = Progress(TextColumn("{task.description}"), BarColumn(), TextColumn(
        "{task.percentage:>3.0f}%"), TimeRemainingColumn(), transient=True)
    bar.start()
    return bar, bar.add_task(label, total=total)
