"""The compiled recorder records what the numpy formulation it replaced recorded, bit for bit.

:class:`NumpyRecorder` is that formulation (``Recorder.record`` before it was compiled), kept
here as the reference: the same margins, integrals, exits and minima, written with numpy
masks and ``ufunc.at``. Both are fed the same steps, synthetic (odd cases: vehicles off their
path, leaving unseen, reappearing) and from real SUMO runs of both arms.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from ocbf_traffic.cosim import recording
from ocbf_traffic.cosim.recording import Recorder, StepWriter
from ocbf_traffic.scenario.config import load_scenario
from ocbf_traffic.sim.traffic import (
    PathTable,
    conflict_predecessors,
    cp_rows,
    rear_end_leaders,
)
from tests.oracles import builtin_geometry, lateral_margin, rear_end_margin

#: Rerun by `make test` with numpy's SIMD dispatch reduced (see the Makefile).
pytestmark = pytest.mark.numerics

STEP_FILES = ("steps", "vehicles", "summary", "collisions")


class NumpyRecorder(Recorder):
    """``Recorder.record`` as numpy code (the reference; slow: ~80 numpy calls a step)."""

    def record(self, t, veh, lane, x, v, a, fuel, arrived, collisions, extra=None) -> None:
        sc, tb, dt = self.sc, self.table, self.sc.dt
        o = sc.ocbf
        path = self.veh_path[veh]
        exit_m = tb.lanes.exit_m[path]
        known = np.isfinite(x)
        in_cz = known & (x >= -1e-6) & (x <= exit_m)

        # located after a step unseen or off the paths: a new pass, first seen here
        seen = np.isfinite(self.prev_x[veh]) & (self.prev_t[veh] > t - 1.5 * dt)
        first_seen = known & ~seen
        self.first_x[veh[first_seen]] = x[first_seen]

        new = in_cz & np.isnan(self.entry_t[veh])
        self.entry_t[veh[new]] = t
        self.entry_v[veh[new]] = v[new]
        # left the CZ since the last step: any pass from now on is a later one
        was_in_cz = self.in_cz_now[veh] == 1.0
        self.again[veh[was_in_cz & ~in_cz]] = 1.0
        self.in_cz_now[veh] = in_cz.astype(float)

        px = self.prev_x[veh]
        was_in = np.isfinite(px) & (px < exit_m)
        crossed = was_in & (x >= exit_m)
        frac = np.ones(len(veh))
        frac[crossed] = (exit_m[crossed] - px[crossed]) / np.maximum(x[crossed] - px[crossed],
                                                                     1e-12)
        w = np.where(was_in, frac, 0.0) * dt
        # Gone on past the end of the exit lane: the exit as for a vehicle that left the
        # network (at the speed of the step before).
        left = was_in & np.isnan(x) & (px >= tb.lanes.exit_start[path])
        rem = np.clip((exit_m - px) / np.maximum(self.prev_v[veh], 1e-3), 0.0, dt)
        w = np.where(left, rem, w)
        if callable(fuel):
            need = np.flatnonzero(was_in | in_cz)
            fuel_all = np.zeros(len(veh))
            fuel_all[need] = fuel(need)
            fuel = fuel_all
        np.add.at(self.energy, veh, 0.5 * a * a * w)
        np.add.at(self.fuel, veh, fuel * w)
        self.exit_t[veh[crossed]] = t - dt + frac[crossed] * dt
        self.exit_t[veh[left]] = self.prev_t[veh[left]] + rem[left]

        if len(arrived):
            gone = arrived[np.isnan(self.exit_t[arrived]) & np.isfinite(self.prev_x[arrived])]
            if len(gone):
                pv = np.maximum(self.prev_v[gone], 1e-3)
                rem = (tb.lanes.exit_m[self.veh_path[gone]] - self.prev_x[gone]) / pv
                self.exit_t[gone] = self.prev_t[gone] + np.clip(rem, 0.0, dt)

        cz = np.flatnonzero(in_cz)
        leader, gap = rear_end_leaders(tb, path, lane, x - tb.lanes.locate[path, lane], x,
                                       cz)
        b_re = rear_end_margin(gap, v[cz], o.phi, o.delta)
        rows = cp_rows(tb, path, x, np.flatnonzero(known))
        # a vehicle crossed only the CPs it was seen before
        crossed = self.first_x[veh[rows.veh]] < rows.L
        key = np.where(crossed, rows.d, np.nan)
        pred = conflict_predecessors(rows, key)
        b_lat = np.where(crossed, lateral_margin(rows, pred, x, v, o.phi, o.delta,
                                                 o.scale_delta), np.nan)
        rveh = veh[rows.veh]
        pd_, pb = self.prev_d[rveh, rows.slot], self.prev_b[rveh, rows.slot]
        reach = (pd_ > 0) & (rows.d <= 0) & np.isfinite(pb) & np.isfinite(b_lat)
        if reach.any():
            s = pd_[reach] / (pd_[reach] - rows.d[reach])
            b_star = pb[reach] + s * (b_lat[reach] - pb[reach])
            later = self.again[rveh[reach]] == 1.0
            np.minimum.at(self.lat_cp, rveh[reach][~later], b_star[~later])
            np.minimum.at(self.lat_cp_again, rveh[reach][later], b_star[later])
        self.prev_d[rveh, rows.slot] = rows.d
        self.prev_b[rveh, rows.slot] = b_lat
        active = (rows.d > 0) & in_cz[rows.veh] & np.isfinite(b_lat)
        lat_veh = np.full(len(veh), np.inf)
        np.minimum.at(lat_veh, rows.veh[active], b_lat[active])
        lat_cz = lat_veh[cz]

        vc = veh[cz]
        # cut-ins: a new leader from another lane of the same edge, inside the safe distance,
        # or one that appeared there (no lane last step, or one off the zone's lanes)
        lc = np.maximum(leader, 0)
        nl = np.where(leader >= 0, veh[lc], -1)
        changed = nl != self.leader[vc]
        pl = self.prev_lane[np.maximum(nl, 0)]
        pli = np.where(np.isfinite(pl), pl, 0).astype(np.int64)
        cl = lane[lc]
        fl = lane[cz]
        appeared = ~np.isfinite(pl) | (self.lane_edge[pli] < 0)
        # (or from another lane of an edge of the follower's path: it changed lanes as it
        # came off a multi-lane internal edge beside the follower's lane)
        order = tb.lanes.order[path[cz]]
        on_own = (order == pli[:, None]).any(axis=1)
        beside = ((self.lane_edge[np.maximum(order, 0)] == self.lane_edge[pli][:, None])
                  & (order >= 0)).any(axis=1) & ~on_own
        cut = (changed & (leader >= 0) & (b_re < 0)) & (appeared | (
            (pli != cl) & (pli != fl) & (self.lane_edge[pli] >= 0)
            & ((self.lane_edge[pli] == self.lane_edge[cl])
               | (self.lane_edge[pli] == self.lane_edge[fl]) | beside)))
        cut_in = np.where(changed, cut, self.cut_in[vc] == 1.0) & (b_re < 0)
        self.cut_ins[vc[cut]] += 1.0
        self.leader[vc[changed]] = nl[changed]
        self.cut_in[vc] = cut_in.astype(float)
        # a CAV that entered inside its safe distance, until back to 0 or a new leader
        first = self.entry_t[vc] == t
        ent = np.where(first, (self.veh_class[vc] == 0) & ~cut_in,
                       (self.entry_in[vc] == 1.0) & ~changed) & (b_re < 0)
        self.entry_in[vc] = ent.astype(float)
        later = self.again[vc] == 1.0  # a later pass: its own minimum
        re_ok = np.isfinite(b_re) & ~later
        better = re_ok & ~cut_in & ~ent & (b_re < self.min_re[vc])
        self.min_re[vc[better]] = b_re[better]
        worse = re_ok & cut_in & (b_re < self.min_re_cut[vc])
        self.min_re_cut[vc[worse]] = b_re[worse]
        worse = re_ok & ent & (b_re < self.min_re_entry[vc])
        self.min_re_entry[vc[worse]] = b_re[worse]
        worse = np.isfinite(b_re) & later & (b_re < self.min_re_again[vc])
        self.min_re_again[vc[worse]] = b_re[worse]
        self.entry_re[vc[first]] = b_re[first]
        better = lat_cz < self.min_lat[vc]
        self.min_lat[vc[better]] = lat_cz[better]
        self.min_lat_x[vc[better]] = x[cz][better]
        slow = v[cz] < 0.1  # standing: since when, and the longest
        self.stand_t[vc[slow & np.isnan(self.stand_t[vc])]] = t
        self.max_stand[vc[slow]] = np.maximum(self.max_stand[vc[slow]],
                                              t - self.stand_t[vc[slow]] + dt)
        self.stand_t[vc[~slow]] = np.nan

        cols = {
            "time_s": np.full(len(cz), t), "veh_id": vc, "path": path[cz], "lane": lane[cz],
            "vehicle_class": self.veh_class[vc],
            "x_m": x[cz], "speed_mps": v[cz], "accel_mps2": a[cz], "fuel_mg_s": fuel[cz],
            "rear_end_margin_m": b_re,
            "lateral_margin_m": np.where(np.isfinite(lat_cz), lat_cz, np.nan),
        }
        for k in self.extra:
            cols[k] = extra[k][cz] if extra is not None else np.full(len(cz), np.nan)
        at = self.steps.reserve(len(cz))
        for name, col in cols.items():
            b, row = self.steps.where[name]
            self.steps.blocks[b][row, at:at + len(cz)] = col
        self.steps.commit(len(cz))
        self.vehicle_steps += len(cz)
        self.t_last = t

        self.prev_t[veh] = t
        self.prev_x[veh] = x
        self.prev_v[veh] = v
        self.prev_lane[veh] = lane
        for c in collisions:
            self.collisions.append({"time_s": t, **c})


def _frames(out: Path) -> dict[str, pd.DataFrame]:
    return {f: pd.read_parquet(out / f"{f}.parquet") for f in STEP_FILES}


def _assert_same(a: dict[str, pd.DataFrame], b: dict[str, pd.DataFrame]) -> None:
    for f in STEP_FILES:
        x, y = a[f], b[f]
        if f == "summary":  # timings differ from run to run
            timing = [c for c in x if "wall" in c or c.endswith("_per_s")]
            x, y = x.drop(columns=timing), y.drop(columns=timing)
        pd.testing.assert_frame_equal(x, y, check_exact=True, obj=f)


def _synthetic_steps(table: PathTable, path: np.ndarray, n_steps: int, seed: int):
    """Vehicles driving along their paths (random speeds, some stopped, some jumping ahead),
    entering and leaving the network at random; some steps off their path (NaN x), some
    leaving unseen (``arrived`` before the exit), one coming back after leaving."""
    rng = np.random.default_rng(seed)
    n_veh, n_lanes = len(path), table.lanes.offsets.shape[1] - 1
    start = np.sort(rng.integers(0, n_steps // 2, n_veh))
    pos = rng.uniform(-30.0, 5.0, n_veh)
    gone = np.zeros(n_veh, dtype=bool)
    for k in range(n_steps):
        alive = np.flatnonzero((start <= k) & ~gone)
        m = len(alive)
        v = rng.uniform(0.0, 25.0, m) * (rng.random(m) > 0.1)
        a = rng.normal(0.0, 2.0, m)
        pos[alive] += v * 0.1 + (rng.random(m) < 0.02) * rng.uniform(-5.0, 40.0, m)
        # The lane of the path the vehicle is on (the first one before the path starts).
        offs = np.where(np.isfinite(table.lanes.offsets[path[alive], :n_lanes]),
                        table.lanes.offsets[path[alive], :n_lanes], np.inf)
        lane = np.where(offs <= pos[alive, None], offs, -np.inf).argmax(axis=1)
        lane = np.where(np.isinf(offs[np.arange(m), lane]), offs.argmin(axis=1), lane)
        lane_pos = pos[alive] - offs[np.arange(m), lane]
        lane[rng.random(m) < 0.005] = n_lanes  # off path (back on it: seen anew there)
        x = table.lanes.offsets[path[alive], lane] + lane_pos
        leave = alive[(pos[alive] > table.lanes.exit_m[path[alive]] + rng.uniform(0.0, 60.0, m))
                      | (rng.random(m) < 0.004)]
        gone[leave] = True
        if k == n_steps // 2 and len(leave):
            gone[leave[0]] = False  # back again
        order = rng.permutation(m)  # positions in the arrays are not the vehicle order
        yield (0.1 * (k + 1), alive[order], lane[order], x[order], v[order], a[order],
               rng.uniform(0.0, 5.0, m), leave, [])


@pytest.mark.parametrize("network", [
    "merging", pytest.param("intersection", marks=pytest.mark.slow), "roundabout"])
def test_compiled_record_matches_numpy_on_synthetic_steps(network: str, tmp_path: Path,
                                                          monkeypatch):
    monkeypatch.setattr(recording, "ROW_GROUP_ROWS", 700)  # several row groups
    sc = load_scenario(network, [])
    table = PathTable.from_geometry(builtin_geometry(network, sc.cz.length_m,
                                                     sc.cz.exit_length_m))
    n_veh = 150
    path = np.random.default_rng(7).integers(0, len(table.names), n_veh)
    demand = pd.DataFrame({"veh_id": [f"v{i}" for i in range(n_veh)],
                           "path": [table.names[p] for p in path],
                           "depart_s": np.zeros(n_veh)})
    recs: list[Recorder] = []
    for cls in (NumpyRecorder, Recorder):
        out = tmp_path / cls.__name__
        out.mkdir()
        veh_path = np.array([table.code[p] for p in demand["path"]], dtype=np.int64)
        rec = cls(out, sc, table, demand, veh_path, np.full(len(table.names), 20.0),
                  {"u": "float64", "qp_status": "int8"})
        for k, (t, veh, lane, x, v, a, fuel, arrived, coll) in enumerate(
                _synthetic_steps(table, path, 800, seed=len(network))):
            extra = {"u": a * 0.5, "qp_status": (veh % 3).astype(np.int8)}
            read = (lambda f: lambda pos: f[pos])(fuel) if k % 2 else fuel
            rec.record(t, veh, lane, x, v, a, read, arrived, coll, extra)
        rec.finish("completed", 1.0)
        recs.append(rec)
    ref, new = recs
    np.testing.assert_array_equal(ref.state, new.state)
    np.testing.assert_array_equal(ref.cp_prev, new.cp_prev)
    assert np.isfinite(new.exit_t).sum() > 20 and np.isfinite(new.lat_cp).sum() > 5
    assert (new.first_x > 10.0).sum() > 5  # seen anew inside the CZ: past some CPs
    assert (new.again == 1.0).sum() > 20  # left the CZ
    assert (new.max_stand > 0).sum() > 0  # standstills happen
    _assert_same(_frames(tmp_path / "NumpyRecorder"), _frames(tmp_path / "Recorder"))


@pytest.mark.parametrize("scenario,controller,scale", [
    ("merging", "sumo", 11.0), ("roundabout", "sumo", 4.0), ("intersection", "ocbf", 20.0)])
def test_compiled_record_matches_numpy_in_sumo(scenario: str, controller: str, scale: float,
                                               tmp_path: Path, monkeypatch):
    """Same outputs, every file, over a real high-demand run."""
    from ocbf_traffic.cosim import runner

    frames = []
    for cls in (NumpyRecorder, Recorder):
        monkeypatch.setattr(runner, "Recorder", cls)
        sc = load_scenario(scenario, [f"demand.scale={scale}"], controller=controller,
                           duration=30.0, seed=2)
        out = tmp_path / cls.__name__
        runner.run(sc, out)
        frames.append(_frames(out))
    assert len(frames[0]["steps"]) > 3000
    _assert_same(*frames)


@pytest.mark.slow
def test_recorder_functions_are_compiled_for_one_signature_only(tmp_path: Path):
    """The recorder's warm-up has the step loop's argument types: after runs of both arms
    (noise on, so the controller's state differs from the recorded one), nothing compiled
    again inside the timed loop."""
    import ast
    import subprocess
    import sys

    from tests.conftest import ROOT

    code = f"""
from pathlib import Path
from ocbf_traffic.cosim import recording
from ocbf_traffic.scenario.config import load_scenario
from ocbf_traffic.cosim.runner import run
for name, ctrl in (("intersection", "ocbf"), ("roundabout", "sumo"), ("merging", "ocbf")):
    sc = load_scenario(name, ["demand.scale=4", "noise.position_std_m=0.1"], controller=ctrl,
                       duration=20.0, seed=2)
    run(sc, Path({str(tmp_path)!r}) / (name + ctrl))
sigs = {{n: len(f.signatures) for n, f in vars(recording).items() if hasattr(f, "signatures")}}
print("SIGS", sigs)
"""
    proc = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True,
                          text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    sigs = ast.literal_eval(proc.stdout.split("SIGS", 1)[1].strip())
    assert {"_classify", "_record_of"} <= set(sigs), sigs
    # _record runs inside _record_of only (its run-constant tables as one RecordArgs), and
    # _update inside _record; _record writes the controller's columns too, with the same
    # argument types in both arms (blocks of no rows in the SUMO arm)
    assert sigs["_classify"] == sigs["_record_of"] == 1, sigs
    assert sigs["_record"] == sigs["_update"] == 0, sigs


def test_step_writer_grows_and_writes_row_groups(tmp_path: Path, monkeypatch):
    """Buffers that grow past their first capacity, row groups of ROW_GROUP_ROWS or more,
    dictionary columns as codes, and the data read back as written."""
    monkeypatch.setattr(recording, "ROW_GROUP_ROWS", 50)
    schema = pa.schema([pa.field("time_s", pa.float64()),
                        pa.field("veh_id", pa.dictionary(pa.int32(), pa.string())),
                        pa.field("x_m", pa.float64()), pa.field("s", pa.int8())])
    w = StepWriter(tmp_path / "s.parquet", schema, {"veh_id": ["a", "b", "c"]},
                   repeating=["time_s"], capacity=4)
    rng = np.random.default_rng(0)
    want: list[dict[str, Any]] = []
    for k in range(40):
        n = int(rng.integers(0, 9))
        at = w.reserve(n)
        cols = {"time_s": np.full(n, 0.1 * k), "veh_id": rng.integers(0, 3, n),
                "x_m": rng.normal(size=n), "s": rng.integers(-5, 5, n).astype(np.int8)}
        for name, col in cols.items():
            b, row = w.where[name]
            w.blocks[b][row, at:at + n] = col
        w.commit(n)
        want += [dict(zip(cols, r, strict=True)) for r in zip(*cols.values(), strict=True)]
    w.close()
    f = pq.ParquetFile(tmp_path / "s.parquet")
    sizes = [f.metadata.row_group(i).num_rows for i in range(f.num_row_groups)]
    assert all(s >= 50 for s in sizes[:-1]) and sum(sizes) == len(want) == w.total_rows
    got = pd.read_parquet(tmp_path / "s.parquet")
    exp = pd.DataFrame(want)
    exp["veh_id"] = pd.Categorical.from_codes(exp["veh_id"], ["a", "b", "c"])
    exp["s"] = exp["s"].astype(np.int8)
    pd.testing.assert_frame_equal(got, exp, check_exact=True, check_categorical=False)


def test_step_writer_writes_in_the_background_and_raises_its_error(tmp_path: Path,
                                                                  monkeypatch):
    """A row group is written while the loop goes on (the writer thread), the row groups in
    the order they were filled; a failed write is raised by the next flush (or by close),
    and close still shuts the thread down."""
    import threading

    monkeypatch.setattr(recording, "ROW_GROUP_ROWS", 10)
    schema = pa.schema([pa.field("time_s", pa.float64())])
    w = StepWriter(tmp_path / "s.parquet", schema, {})
    release, writing = threading.Event(), []
    real = w._writer.write_table

    def slow(table):
        writing.append(threading.current_thread().name)
        release.wait(10)  # the loop's thread goes on meanwhile
        real(table)

    w._writer.write_table = slow

    def fill(k: int) -> None:
        at = w.reserve(10)
        w.blocks[0][0, at:at + 10] = np.arange(10) + 10 * k
        w.commit(10)

    fill(0)
    assert w._pending is not None and not w._pending.done()  # handed over, not written
    release.set()
    fill(1)
    w.close()
    assert writing and all(n.startswith("steps-writer") for n in writing)
    got = pq.read_table(tmp_path / "s.parquet").column("time_s").to_numpy()
    assert np.array_equal(got, np.arange(20.0))
    assert pq.ParquetFile(tmp_path / "s.parquet").num_row_groups == 2

    w = StepWriter(tmp_path / "t.parquet", schema, {})

    def full(table):
        raise OSError(28, "No space left on device")

    w._writer.write_table = full
    at = w.reserve(10)
    w.blocks[0][0, at:at + 10] = 1.0
    w.commit(10)  # handed over: the error is the thread's
    with pytest.raises(OSError, match="No space left"):
        w.close()
    assert not [t for t in threading.enumerate() if t.name.startswith("steps-writer")]
    assert not (tmp_path / "t.parquet").exists()  # never renamed into place


@pytest.mark.slow
def test_compiled_record_matches_numpy_with_cut_ins(tmp_path: Path, monkeypatch):
    """A route file on 3-lane approaches with SUMO's drivers changing lanes (city, a
    quarter HDVs): the cut-ins (a leader from another lane of the same edge, inside the
    safe distance) are counted, kept out of the follower's own margin, the same in both;
    so is a CAV's recovery after SUMO brought it into the CZ inside its safe distance (a
    late lane change upstream, wn.3 at 151.8 s), which the CAV does not let grow."""
    from ocbf_traffic.cosim import runner
    from tests.conftest import ROOT

    frames, summaries = [], []
    for cls in (NumpyRecorder, Recorder):
        monkeypatch.setattr(runner, "Recorder", cls)
        sc = load_scenario(str(ROOT / "scenarios" / "city.toml"),
                           ["demand.cav_share=0.75"], duration=300.0, seed=1)
        out = tmp_path / cls.__name__
        summaries.append(runner.run(sc, out))
        frames.append(_frames(out))
    _assert_same(*frames)
    s, veh = summaries[1], frames[1]["vehicles"]
    assert s["cut_ins"] > 0 and s["cut_ins"] == veh["cut_ins"].sum()
    cut = veh[veh["cut_ins"] > 0]
    assert (cut["min_rear_end_margin_cut_in_m"] < 0).all()
    # every step's margin is in one of the three minima: the cut-in's, the unsafe entry's
    # or the follower's own
    steps = frames[1]["steps"]
    lowest = steps.groupby(steps["veh_id"].astype(str))["rear_end_margin_m"].min()
    all3 = np.fmin(np.fmin(veh["min_rear_end_margin_m"], veh["min_rear_end_margin_cut_in_m"]),
                   veh["min_rear_end_margin_entry_m"])
    np.testing.assert_array_equal(lowest[veh["veh_id"].astype(str)].to_numpy(), all3)
    own = cut["min_rear_end_margin_m"].to_numpy()
    assert (np.isnan(own) | (own > cut["min_rear_end_margin_cut_in_m"].to_numpy())).any()
    # the unsafe entries: CAVs only (an HDV keeps its margin as SUMO drives it)
    ent = veh[veh["min_rear_end_margin_entry_m"].notna()]
    assert len(ent) and (ent["vehicle_class"] == "cav").all()
    assert (ent["entry_rear_end_margin_m"] < -1.0).any()
    assert (ent["min_rear_end_margin_entry_m"] >= ent["entry_rear_end_margin_m"] - 0.05).all()
    assert s["min_rear_end_margin_entry_m"] == ent["min_rear_end_margin_entry_m"].min()
    assert not (veh.loc[veh["vehicle_class"] == "cav", "min_rear_end_margin_m"] < -0.05).any()


def test_a_leader_off_the_lane_beside_the_followers_is_a_cut_in():
    """ingolstadt7's cluster: an HDV came off a two-lane internal edge by the lane beside a
    CAV's and changed lanes onto the CAV's as it did (one step from the internal lane to the
    next edge's other lane), 20 m ahead: a cut-in, not the CAV's own margin (-4.6 m for one
    step). One that came along the follower's own lanes, or merged from another edge, is
    none; one from a sibling of the follower's own lane is one, as before."""
    # lanes: 0 A_1 (follower), 1 A_0; 2 J_0_1 (its internal lane), 3 J_0_0 beside it;
    # 4 B_2 (its next), 5 B_1; 6 M_0 (another branch's internal lane, merging into B_2)
    lane_edge = np.array([0, 0, 1, 1, 2, 2, 3, -1])
    own = np.array([0, 2, 4, -1, -1])
    state = np.full((len(recording._STATE_INIT), 2), np.nan)
    lane = np.array([0, 4])  # follower (vehicle 0) on A_1, the new leader (1) on B_2
    veh = np.array([0, 1])
    for prev, cut in ((3, True),    # off J_0_0, beside the follower's internal lane
                      (1, True),    # from the follower's sibling lane (as before)
                      (5, True),    # from B_1 onto B_2 (a lane change on its edge)
                      (2, False),   # along the follower's own lanes
                      (6, False),   # merged from another branch (the lateral rows' case)
                      (7, True)):   # appeared (off the zone's lanes)
        state[recording.PREV_LANE, 1] = prev
        assert recording._cut_in(state, lane_edge, lane, veh, 0, 1, -4.6, own) == cut, prev
    # inside its safe distance only
    state[recording.PREV_LANE, 1] = 3
    assert not recording._cut_in(state, lane_edge, lane, veh, 0, 1, 2.0, own)
