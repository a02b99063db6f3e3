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
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from ocbf_traffic import control
from ocbf_traffic._version import __version__
from ocbf_traffic.atomic import write_json_atomic
from ocbf_traffic.control.controller import OCBFController
from ocbf_traffic.control.interface import Commands, Controller, StepInput
from ocbf_traffic.control.noise import NoiseModel
from ocbf_traffic.cosim.appearance import GuiPainter, categories, cz_marks
from ocbf_traffic.cosim.beyond import BeyondView
from ocbf_traffic.cosim.recording import Recorder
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
from ocbf_traffic.sim.session import StepState, SumoSession
from ocbf_traffic.sim.ssm import SSMDevice, read_ssm
from ocbf_traffic.sim.traffic import PathTable, RouteMatcher
from ocbf_traffic.sim.tripinfo import read_tripinfo, trips_table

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
                         stop_decel=-float(sc.vehicle.u_min_weakest),
                         lengths=sc.cz.junction_length_m,
                         exit_lengths=sc.cz.junction_exit_length_m)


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
        "zones": [{"label": zn.label, "junctions": list(zn.junctions), "paths": list(zn.paths)}
                  for zn in geom.zones],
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


@dataclass
class RunParts:
    """Everything one run is made of, built before SUMO starts (:func:`build`)."""

    sc: Scenario
    out: Path
    geom: Geometry
    table: PathTable
    demand: DemandTable
    is_cav: np.ndarray
    controller: Controller | None
    #: each vehicle's path code, shared with the recorder (a route file's vehicles get theirs
    #: when they reach the CZ, from the matcher; until then they are on none, x NaN)
    veh_path: np.ndarray
    matcher: RouteMatcher | None
    recorder: Recorder
    sim: SumoSession
    noise: NoiseModel
    beyond: BeyondView
    meta: dict[str, Any]
    n_steps: int
    #: the CAVs (None: every vehicle) that get the CAV's headway on SUMO's approaches
    headway_ids: set[str] | None
    approach_headway: bool
    approach_gap: float


def build(sc: Scenario, out: Path, *, backend: str, tripinfo: bool,
          demand: DemandTable | None, gui: bool, gui_delay_ms: float) -> RunParts:
    """The run's parts: geometry, demand, controller, recorder, SUMO session; run.json
    written with status ``running``."""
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
    approach_headway = controller is not None and demand.source == "routes"
    headway_ids = ({v for v, c in zip(demand.vehicles["veh_id"], is_cav, strict=True) if c}
                   if approach_headway and not is_cav.all() else None)
    meta: dict[str, Any] = {"status": "running", "scenario": sc.name, "config": sc.to_dict(),
                            "seed": sc.seed, "versions": versions(), "backend": backend,
                            "gui": gui, "cz": zone_record(geom)}
    write_json_atomic(meta, out / "run.json")
    sim = SumoSession(geom.net_file, routes, sc.dt, sc.seed, v_max=sc.vehicle.v_max,
                      backend=backend, log_file=out / "sumo.log", gui=gui,
                      gui_delay_ms=gui_delay_ms, lane_speeds=sc.lane_speeds,
                      signals_off=signals_off(sc, geom),
                      begin=sc.demand.begin_s if demand.source == "routes" else 0.0,
                      # a route file's runs always: the trips' delay (sim/tripinfo.py)
                      tripinfo_file=(out / TRIPINFO_FILE
                                     if tripinfo or demand.source == "routes" else None),
                      vehicle_ids=list(demand.vehicles["veh_id"]),
                      lane_ids=sorted(table.lane_code, key=table.lane_code.__getitem__),
                      ssm=ssm_device(sc, out))
    return RunParts(
        sc=sc, out=out, geom=geom, table=table, demand=demand, is_cav=is_cav,
        controller=controller, veh_path=veh_path, matcher=matcher, recorder=recorder, sim=sim,
        noise=NoiseModel(sc.noise, sc.seed), beyond=BeyondView(sc, geom, table, is_cav, vid),
        meta=meta, n_steps=round(sc.duration / sc.dt), headway_ids=headway_ids,
        approach_headway=approach_headway,
        approach_gap=(sc.ocbf.delta + sc.ocbf.sampling_margin_m + sc.demand.entry_buffer_m
                      - sc.vehicle.length_m))


class PhaseTimer:
    """Nanoseconds per named phase of the step loop: each :meth:`lap` charges the time
    since the last mark to one phase (``perf_counter_ns``, about 0.1 us per mark); what no
    lap charges (between :meth:`skip` and the mark before it) is the loop's ``other``."""

    __slots__ = ("ns", "_t")

    def __init__(self, phases: tuple[str, ...]) -> None:
        self.ns = dict.fromkeys(phases, 0)
        self._t = 0

    def skip(self) -> None:
        """Start a new lap without charging the time since the last mark."""
        self._t = time.perf_counter_ns()

    def lap(self, phase: str) -> None:
        t = time.perf_counter_ns()
        self.ns[phase] += t - self._t
        self._t = t

    def move(self, src: str, dst: str, ns: int) -> None:
        """Charge ``ns`` of a lap already (or about to be) charged to ``src`` to ``dst``."""
        self.ns[src] -= ns
        self.ns[dst] += ns

    def seconds(self) -> dict[str, float]:
        return {f"{p}_s": n / 1e9 for p, n in self.ns.items()}


@dataclass(slots=True)
class Step:
    """One step's vehicles as the loop's phases pass them on (arrays aligned with ``st``)."""

    st: StepState
    veh: np.ndarray
    path: np.ndarray
    lane: np.ndarray
    x: np.ndarray
    speed: np.ndarray       # what the controller is told (see-beyond leaders: the gap's)
    lane_seen: np.ndarray   # what is recorded
    x_seen: np.ndarray
    arrived: np.ndarray
    inp: StepInput | None = None
    extra: dict[str, Any] | None = None


class Observer:
    """Told of each step outside the timed phases (the GUI, the progress bar, ``on_step``)."""

    def before_step(self, k: int) -> None:
        """Before step ``k`` is advanced."""

    def after_step(self, k: int, step: Step) -> None:
        """After step ``k`` is recorded."""

    def close(self) -> None:
        """After the loop, SUMO still open (also when the loop failed)."""


class CoSimLoop:
    """The step loop. Data flows one way each step: :meth:`read` (SUMO's state in, on the
    paths), :meth:`admit` (holds and insertions), :meth:`control` (coordinator and QPs),
    :meth:`command` (commands out), :meth:`record`; the SUMO arm reads and records only."""

    def __init__(self, parts: RunParts, observers: list[Observer]) -> None:
        self.p = parts
        self.observers = observers
        self.timer = PhaseTimer(TIMING_PHASES)
        self.steps_done = 0
        self._vid_of = {v: i for i, v in enumerate(parts.demand.vehicles["veh_id"])}.__getitem__
        self._insert_args: list[tuple] | None = None

    def run(self, caught: list[BaseException]) -> None:
        """All the scenario's steps; stops at an interruption the signal handler saw in
        ``caught`` (one that a compiled call swallowed)."""
        ctl = self.p.controller
        for k in range(self.p.n_steps):
            for o in self.observers:
                o.before_step(k)
            self.timer.skip()
            step = self.read()
            if ctl is not None:
                self.admit(step)
                cmd = self.control(step)
                self.command(step, cmd)
            self.record(step)
            self.steps_done = k + 1
            if caught:
                raise caught[0]
            for o in self.observers:
                o.after_step(k, step)

    def read(self) -> Step:
        """Advance SUMO one step; its vehicles located on their paths (a route file's
        matched to one as they reach the CZ), see-beyond leaders placed."""
        p, sim, table, timer = self.p, self.p.sim, self.p.table, self.timer
        sim.advance()
        timer.lap("sumo_step")
        st = sim.read()
        veh, lane = st.veh, st.lane_code
        if p.matcher is None:
            path, x = table.locate_vehicles(p.veh_path, veh, lane, st.lane_pos)
        else:
            x, mismatched = p.matcher.update(
                veh, lane, st.lane_pos, p.veh_path,
                lambda i, st=st: sim.lanes_ahead(st.ids[i], st.lane[i]),
                lambda i, st=st: sim.route_index(st.ids[i]))
            path = p.veh_path[veh]
            closed = p.matcher.closed_passes()
            if closed:  # vehicles into the next zone: a new pass each
                qs = np.array([q for q, _, _ in closed], dtype=np.int64)
                extra = {k: np.array([c[2][k] for c in closed],
                                     dtype=p.matcher.pass_columns()[k].dtype)
                         for k in p.matcher.PASS_COLUMNS}
                if p.controller is not None:
                    extra.update(p.controller.new_passes(qs))
                p.recorder.new_passes(qs, np.array([c[1] for c in closed]), extra)
            back = p.matcher.passes_back()
            if back:  # straight on from a pass's exit into the same zone: SUMO's this time
                qs = np.array(back, dtype=np.int64)
                if p.controller is not None:
                    p.controller.passes_back(qs)
                p.recorder.passes_back(qs)
            if p.controller is not None:
                for i in (i for i in mismatched if p.is_cav[veh[i]]):
                    # a CAV cannot change lanes under OCBF (an HDV is SUMO's)
                    pg = p.geom.paths[table.names[path[i]]]
                    p.matcher.reroute(veh[i], sim.reroute(
                        st.ids[i], pg.route_edges, st.lane[i],
                        p.demand.vehicles["route"].iat[veh[i]][-1],
                        p.geom.onward_edges.get(pg.exit_lane, ())))
            if p.approach_headway and st.departed:
                sim.set_headway(st.departed if p.headway_ids is None else
                                [d for d in st.departed if d in p.headway_ids],
                                p.sc.ocbf.phi, p.approach_gap)
        lane_seen, x_seen = lane, x
        if p.controller is not None and p.beyond.on:
            path, lane, x, speed, lane_seen, x_seen = p.beyond(sim, st, veh, path, lane, x)
        else:
            speed = st.speed
        arrived = np.fromiter(map(self._vid_of, st.arrived), np.int64, len(st.arrived))
        timer.lap("state_read")
        return Step(st, veh, path, lane, x, speed, lane_seen, x_seen, arrived)

    def admit(self, s: Step) -> None:
        """The controller's admission: vehicles held back leave SUMO (and this step), those
        ready are inserted."""
        p, timer = self.p, self.timer
        xm, vm = p.noise.measure(s.x, s.speed)  # what the CAVs' sensors report
        s.inp = StepInput(s.st.time, s.st.ids, s.veh, s.path, s.lane, xm, vm, s.st.accel,
                          s.st.departed, s.arrived)
        hold, ready = p.controller.admission(s.inp)
        timer.lap("coordinator")
        if len(hold):
            p.sim.remove([s.st.ids[i] for i in hold])
            keep = np.ones(len(s.st.ids), dtype=bool)
            keep[hold] = False
            s.st = s.st.subset(keep)
            s.veh, s.path, s.lane, s.x = s.veh[keep], s.path[keep], s.lane[keep], s.x[keep]
            s.lane_seen, s.x_seen = s.lane_seen[keep], s.x_seen[keep]
            s.inp = StepInput(s.st.time, s.st.ids, s.veh, s.path, s.lane, xm[keep], vm[keep],
                              s.st.accel, s.st.departed, s.arrived)
        for q in ready:
            if self._insert_args is None:  # built once: a pandas row lookup is ~50 us
                self._insert_args = list(p.demand.vehicles[
                    ["veh_id", "path", "depart_lane", "depart_pos_m",
                     "depart_speed_mps"]].itertuples(index=False, name=None))
            vid_q, path_q, lane_q, pos_q, speed_q = self._insert_args[q]
            p.sim.add(vid_q, path_q, VTYPE, int(lane_q), pos_q, speed_q)
        timer.lap("command")

    def control(self, s: Step) -> Commands:
        """The coordinator and the QPs (their cost split by the controller's own count)."""
        ctl = self.p.controller
        c0 = ctl.coordinator_ns
        cmd = ctl.step(s.inp)
        self.timer.lap("qp")
        self.timer.move("qp", "coordinator", ctl.coordinator_ns - c0)
        s.extra = cmd.extra
        return cmd

    def command(self, s: Step, cmd: Commands) -> None:
        """The commands out: control taken and released, accelerations, yields."""
        sim = self.p.sim
        if cmd.take:
            sim.take_control(cmd.take)
        if cmd.release:
            sim.release(cmd.release)
        if len(cmd.pos):
            ids = s.st.ids
            sim.apply([ids[i] for i in cmd.pos.tolist()], s.st.speed[cmd.pos],
                      self.p.noise.actuate(cmd.u))
        sim.yield_to(cmd.yields)
        self.timer.lap("command")

    def record(self, s: Step) -> None:
        """The step's records (the fuel the recorder reads counts as reading state)."""
        sim, timer, ids = self.p.sim, self.timer, s.st.ids

        def fuel(pos: np.ndarray) -> np.ndarray:  # the recorder asks only for what it uses
            t = time.perf_counter_ns()
            f = sim.fuel([ids[i] for i in pos.tolist()])
            timer.move("recording", "state_read", time.perf_counter_ns() - t)
            return f

        st = s.st
        self.p.recorder.record(st.time, s.veh, s.lane_seen, s.x_seen, st.speed, st.accel, fuel,
                               s.arrived, st.collisions, s.extra)
        timer.lap("recording")


class ProgressBar(Observer):
    """A transient progress bar (rich) on the terminal, updated every 50 steps."""

    def __init__(self, total: int, label: str) -> None:
        from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

        self.bar = Progress(TextColumn("{task.description}"), BarColumn(), TextColumn(
            "{task.percentage:>3.0f}%"), TimeRemainingColumn(), transient=True)
        self.bar.start()
        self.task = self.bar.add_task(label, total=total)

    def after_step(self, k: int, step: Step) -> None:
        if k % 50 == 0:
            self.bar.update(self.task, completed=k)

    def close(self) -> None:
        self.bar.stop()


class GuiView(Observer):
    """sumo-gui: the CZ drawn, the vehicles coloured by what drives them
    (:mod:`ocbf_traffic.cosim.appearance`), a screenshot of the last step."""

    def __init__(self, sim: SumoSession, geom: Geometry, n_steps: int,
                 screenshot: Path | None) -> None:
        self.sim, self.n_steps, self.screenshot = sim, n_steps, screenshot
        self.painter = _start_gui(sim, geom)

    def before_step(self, k: int) -> None:
        if self.screenshot is not None and k == self.n_steps - 1:
            self.sim.screenshot(self.screenshot, 1280, 960)  # taken at this (the last) step

    def after_step(self, k: int, step: Step) -> None:
        extra = step.extra
        codes = (categories(extra["qp_status"], extra["active_constraints"])
                 if extra is not None else np.zeros(len(step.st.ids), np.int8))
        self.sim.color(self.painter.changes(step.st.ids, codes))


class OnStep(Observer):
    """A caller's function, called with the session after each step."""

    def __init__(self, fn: Callable[[SumoSession], None], sim: SumoSession) -> None:
        self.fn, self.sim = fn, sim

    def after_step(self, k: int, step: Step) -> None:
        self.fn(self.sim)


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
    (:mod:`ocbf_traffic.cosim.appearance`), the CZ boundary and the conflict points drawn;
    ``screenshot``: save the GUI's view at the end of the run (PNG). The outputs are those
    of the same run without the GUI.
    """
    out = Path(out)
    backend = _gui_backend(gui, gui_delay_ms, screenshot, backend)
    with _collector() as start_loop:
        started = time.perf_counter()
        parts = build(sc, out, backend=backend, tripinfo=tripinfo, demand=demand, gui=gui,
                      gui_delay_ms=gui_delay_ms)
        sim, meta = parts.sim, parts.meta
        status = "failed"
        caught: list[BaseException] = []  # interruptions seen by the signal handler
        observers: list[Observer] = []
        loop = CoSimLoop(parts, observers)
        loop_start = time.perf_counter_ns()
        try:
            with sim, _signals_interrupt(caught), _switch_interval(WRITER_SWITCH_S):
                meta["versions"] = versions(sim.version)
                meta["state_exchange"] = sim.exchange
                # The compiled kernels the loop calls from Python, loaded before it (the
                # recorder loads its own): only those of this arm and QP path.
                traffic.warm_up()
                if parts.controller is not None:
                    control.warm_up(sc.ocbf.qp_solver)
                if gui:
                    observers.append(GuiView(sim, parts.geom, parts.n_steps, screenshot))
                if on_step is not None:
                    observers.append(OnStep(on_step, sim))
                if progress:
                    observers.append(ProgressBar(parts.n_steps, f"{sc.name} [{sc.controller}]"))
                start_loop()
                loop_start = time.perf_counter_ns()
                try:
                    loop.run(caught)
                finally:
                    for o in observers:
                        o.close()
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
            loop_s = (time.perf_counter_ns() - loop_start) / 1e9
            summary = finish(parts, status, time.perf_counter() - started, loop_s, loop)
        return summary


def _gui_backend(gui: bool, gui_delay_ms: float, screenshot: Path | None,
                 backend: str) -> str:
    """The backend of a run with these GUI options (sumo-gui runs through TraCI), or a
    one-line :class:`UserError` for options that do not go together."""
    if gui:
        if not os.environ.get("DISPLAY"):
            raise UserError("--gui needs a display and DISPLAY is not set; on a machine "
                            "without a screen start a virtual one: Xvfb :99 & DISPLAY=:99 "
                            "ocbf-traffic run ... --gui")
        if not math.isfinite(gui_delay_ms) or gui_delay_ms < 0:
            raise UserError(f"--gui-delay-ms {gui_delay_ms!r}: must be a number >= 0")
        return "traci"
    if screenshot is not None:
        raise UserError("--gui-screenshot needs --gui")
    return backend


def finish(parts: RunParts, status: str, wall: float, loop_s: float,
           loop: CoSimLoop) -> dict[str, Any]:
    """The recorder's last rows and summary, run.json with the status and the cost split."""
    ctl, matcher, sim = parts.controller, parts.matcher, parts.sim
    phases = loop.timer.seconds()
    timings = {"steps": loop.steps_done, "wall_s": wall, "loop_s": loop_s, **phases}
    timings["other_s"] = loop_s - sum(phases.values())
    veh_extra = ctl.vehicle_columns() if ctl else {}
    sum_extra = {"teleports": sim.teleports, "demand_shifted": parts.demand.shifted,
                 "demand_source": parts.demand.source}
    if matcher is not None:
        veh_extra.update(matcher.pass_columns())
        total = matcher.totals()
        sum_extra["entry_lane_mismatches"] = total["entry_lane_mismatch"]
        sum_extra["path_switches"] = total["path_switches"]
        sum_extra["reentries"] = total["reentries"]
    summary = parts.recorder.finish(
        status, wall, vehicles_extra=veh_extra or None,
        summary_extra={**sum_extra, **(ctl.summary() if ctl else {})},
        ssm_raw=ssm_records(parts.sc, parts.out, status),
        trips=trip_records(parts, status, loop.steps_done))
    summary["timings"] = timings  # run.json and the returned row, not summary.parquet
    out = parts.out
    parts.meta.update(status=status, wall_time_s=wall, summary=summary, timings=timings,
                      files=sorted(p.name for p in out.iterdir() if not p.name.endswith(".tmp")))
    write_json_atomic(parts.meta, out / "run.json")
    return summary


#: SUMO's trip records in a run folder (every run on a route file; ``run(tripinfo=True)``).
TRIPINFO_FILE = "tripinfo.xml"


def trip_records(parts: RunParts, status: str, steps_done: int) -> pd.DataFrame | None:
    """Per scheduled vehicle of a completed run on a route file, its trip
    (:func:`ocbf_traffic.sim.tripinfo.trips_table`: SUMO's record, RESCO's delay term), the
    run ending ``steps_done`` steps after the demand's begin; None otherwise."""
    f = parts.out / TRIPINFO_FILE
    if parts.demand.source != "routes" or status != "completed" or not f.is_file():
        return None
    d = parts.demand.vehicles
    scheduled = pd.DataFrame({"veh_id": d["veh_id"], "depart_s": d["depart_s"],
                              "vehicle_class": np.where(parts.is_cav, "cav", "hdv")})
    end_s = parts.sc.demand.begin_s + steps_done * parts.sc.dt
    return trips_table(read_tripinfo(f), scheduled, end_s)


#: SUMO's SSM output in a run folder (SUMO compresses a ``.gz`` name).
SSM_FILE = "ssm.xml.gz"


def ssm_device(sc: Scenario, out: Path) -> SSMDevice | None:
    """SUMO's SSM device on every vehicle as the ``ssm`` keys configure it (None: off)."""
    ssm = sc.ssm
    if not ssm.enabled:
        return None
    th = {"TTC": ssm.thresholds.ttc_s, "DRAC": ssm.thresholds.drac_mps2,
          "PET": ssm.thresholds.pet_s}
    return SSMDevice(out / SSM_FILE, ssm.measures, [th[m] for m in ssm.measures], ssm.range_m)


def ssm_records(sc: Scenario, out: Path, status: str) -> pd.DataFrame | None:
    """SUMO's SSM records of a completed run with the device (None: off or not completed;
    SUMO wrote and closed the file when the session closed)."""
    f = out / SSM_FILE
    if not sc.ssm.enabled or status != "completed" or not f.is_file():
        return None
    return read_ssm(f)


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
#: writer thread (:class:`ocbf_traffic.cosim.recording.StepWriter`) needs the GIL a few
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
