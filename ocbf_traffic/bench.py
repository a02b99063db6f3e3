"""``ocbf-traffic bench``: cost per vehicle-step of both arms, its split, TraCI, memory.

Every measurement is a fresh process (libsumo allows one simulation per process):
``python -m ocbf_traffic.bench --worker SPEC`` runs one scenario with
:func:`ocbf_traffic.runner.run` and prints one JSON line (its summary with the ``timings``
cost split, and its peak resident memory). The parent runs them one after the other, so they
do not compete for the CPU, and reports medians over repetitions.

Demand levels: ``demand.scale`` values that keep about 25, 50, 100 and 200 vehicles in the CZ
on average (vehicle-steps in the CZ / steps) in the OCBF arm. The counts are deterministic
(seeded demand, deterministic SUMO), so the scales were found once by measurement
(``bench --calibrate`` reruns that search) and are stored in :data:`SCALES`; every row
reports the count it actually measured. Where a count cannot be reached within the allowed
``demand.scale`` (the CZ is full: entry headways and the merge or the ring limit what fits),
the row runs at the largest scale and says so.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import shutil
import statistics
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from ocbf_traffic.errors import UserError

#: Target mean numbers of vehicles in the CZ.
TARGETS = (25, 50, 100, 200)
#: demand.scale per (scenario, target), from ``bench --calibrate`` (OCBF arm, seed 1, the
#: bench duration of 120 s). None: not reachable, run at MAX_SCALE. Measured counts at scale
#: 1, 2, 3, 4, 6, 8, 11, 15, 20: merging 3.4, 7.7, 10.3, 16.6, 23.7, 22.6, 24.7, 21.4, 27.7;
#: intersection 6.9, 11.2, 25.8, 37.9, 52.6, 64.2, 65.9, 72.9, 85.7; roundabout 7.4, 14.2,
#: 16.2, 29.3, 32.9, 34.6, 39.4, 39.6, 38.8 (the OCBF arm's admission holds keep vehicles
#: out of a full CZ; the SUMO arm's counts are higher at the same demand).
SCALES: dict[str, dict[int, float | None]] = {
    "merging": {25: 11.0, 50: None, 100: None, 200: None},
    "intersection": {25: 2.9, 50: 5.6, 100: None, 200: None},
    "roundabout": {25: 3.7, 50: None, 100: None, 200: None},
}
#: The largest demand.scale the configuration allows.
MAX_SCALE = 20.0
SCENARIOS = ("merging", "intersection", "roundabout")
PHASES = ("sumo_step", "state_read", "coordinator", "qp", "command", "recording")


# -- one measurement in a fresh process ------------------------------------------------------
def _peak_rss_mb() -> float:
    """Peak resident memory of this process (MB), from /proc (VmHWM) or getrusage."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # KiB on Linux


def worker_main(payload: str) -> int:
    """Body of the worker subprocess: one run; prints one JSON line with its results."""
    from ocbf_traffic.config import load_scenario
    from ocbf_traffic.runner import run

    spec = json.loads(payload)
    sc = load_scenario(spec["scenario"], spec["overrides"], controller=spec["controller"],
                       duration=spec["duration"], seed=spec["seed"])
    out = Path(spec["out_dir"])
    summary = run(sc, out, progress=False, backend=spec["backend"])
    meta = json.loads((out / "run.json").read_text())
    res = {"summary": {k: v for k, v in summary.items() if k != "timings"},
           "timings": summary["timings"], "peak_rss_mb": _peak_rss_mb(),
           "sumo_version": meta["versions"].get("sumo", "")}
    print("BENCH-RESULT " + json.dumps(res, default=float), flush=True)
    return 0


def measure(scenario: str, controller: str, scale: float, duration: float, seed: int,
            backend: str, out_dir: Path, keep: bool = False) -> dict[str, Any]:
    """Run one measurement in a fresh subprocess; returns its row (raises on failure)."""
    payload = json.dumps({
        "scenario": scenario, "controller": controller, "duration": duration, "seed": seed,
        "backend": backend, "out_dir": str(out_dir.resolve()),
        "overrides": [f"demand.scale={scale!r}"]})
    proc = subprocess.run([sys.executable, "-m", "ocbf_traffic.bench", "--worker", payload],
                          capture_output=True, text=True, stdin=subprocess.DEVNULL)
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("BENCH-RESULT ")]
    if proc.returncode != 0 or not lines:
        tail = (proc.stderr.strip().splitlines() or ["no output"])[-1]
        raise UserError(f"bench run {scenario} {controller} scale {scale} ({backend}) failed: "
                        f"{tail[:300]}")
    res = json.loads(lines[-1][len("BENCH-RESULT "):])
    if not keep:
        shutil.rmtree(out_dir, ignore_errors=True)
    s, t = res["summary"], res["timings"]
    steps = max(int(t["steps"]), 1)
    vs = max(int(s["vehicle_steps"]), 1)
    row: dict[str, Any] = {
        "scenario": scenario, "controller": controller, "backend": backend,
        "scale": float(scale), "duration_s": float(duration), "seed": seed,
        "steps": steps, "vehicle_steps": int(s["vehicle_steps"]),
        "mean_in_cz": s["vehicle_steps"] / steps,
        "loop_s": t["loop_s"], "wall_s": t["wall_s"],
        "us_per_vehicle_step": 1e6 * t["loop_s"] / vs,
        "us_per_step": 1e6 * t["loop_s"] / steps,
        "realtime_factor": duration / t["loop_s"] if t["loop_s"] > 0 else float("nan"),
        "infeasible_qp_steps": int(s.get("infeasible_qp_steps", 0) or 0),
        "admission_holds": int(s.get("admission_holds", 0) or 0),
        "collisions": int(s["collisions"]),
        "peak_rss_mb": res["peak_rss_mb"], "sumo_version": res["sumo_version"],
    }
    for p in PHASES:
        row[f"{p}_us_per_vehicle_step"] = 1e6 * t[f"{p}_s"] / vs
    row["other_us_per_vehicle_step"] = 1e6 * t["other_s"] / vs
    return row


# -- machine and versions --------------------------------------------------------------------
def machine() -> dict[str, Any]:
    """CPU model, cores, load, OS (the numbers are only comparable on the same machine)."""
    cpu = platform.processor() or "unknown"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {"cpu": cpu, "cores": os.cpu_count(), "platform": platform.platform(),
            "python": sys.version.split()[0],
            "loadavg_start": list(os.getloadavg()) if hasattr(os, "getloadavg") else None}


# -- the bench -------------------------------------------------------------------------------
def plan(quick: bool, scenarios: list[str], targets: list[int]) -> dict[str, Any]:
    """Durations, repetitions and demand levels of a bench run."""
    return {
        "duration_s": 30.0 if quick else 120.0,
        "reps": 1 if quick else 3,
        "traci_duration_s": 10.0 if quick else 30.0,
        "traci_reps": 1 if quick else 3,
        "memory_duration_s": 300.0 if quick else 3600.0,
        "levels": levels(scenarios, targets),
    }


def levels(scenarios: list[str], targets: list[int]) -> list[tuple[str, int, float | None]]:
    """(scenario, target, scale) to measure; of the unreachable targets of a scenario only
    the first is kept (they would all run at MAX_SCALE)."""
    out = []
    for s in scenarios:
        for t in sorted(targets):
            scale = SCALES.get(s, {}).get(t)
            if scale is None and any(o[0] == s and o[2] is None for o in out):
                continue
            out.append((s, t, scale))
    return out


def _median(rows: list[dict[str, Any]], key: str) -> float:
    vals = [r[key] for r in rows if r.get(key) is not None]
    return float(statistics.median(vals)) if vals else float("nan")


def aggregate(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """One table row per (scenario, target): medians over repetitions of each arm."""
    table = []
    keys = sorted({(r["scenario"], r["target"]) for r in rows if r["kind"] == "speed"},
                  key=lambda k: (SCENARIOS.index(k[0]) if k[0] in SCENARIOS else 99, k[1]))
    for scen, target in keys:
        sel = [r for r in rows if r["kind"] == "speed" and r["scenario"] == scen
               and r["target"] == target]
        sumo = [r for r in sel if r["controller"] == "sumo" and r["backend"] == "libsumo"]
        ocbf = [r for r in sel if r["controller"] == "ocbf" and r["backend"] == "libsumo"]
        tr = [r for r in rows if r["kind"] == "traci" and r["scenario"] == scen
              and r["target"] == target]
        traci = [r for r in tr if r["backend"] == "traci"]
        traci_lib = [r for r in tr if r["backend"] == "libsumo"]
        if not ocbf or not sumo:
            continue
        row: dict[str, Any] = {
            "scenario": scen, "target_in_cz": target, "scale": ocbf[0]["scale"],
            "reachable": ocbf[0]["reachable"], "reps": len(ocbf),
            "mean_in_cz_ocbf": _median(ocbf, "mean_in_cz"),
            "mean_in_cz_sumo": _median(sumo, "mean_in_cz"),
            "sumo_us_per_vs": _median(sumo, "us_per_vehicle_step"),
            "ocbf_us_per_vs": _median(ocbf, "us_per_vehicle_step"),
            "ocbf_realtime_factor": _median(ocbf, "realtime_factor"),
            "sumo_realtime_factor": _median(sumo, "realtime_factor"),
            "infeasible_qp_steps": int(_median(ocbf, "infeasible_qp_steps")),
            "admission_holds": int(_median(ocbf, "admission_holds")),
        }
        row["ocbf_over_sumo"] = row["ocbf_us_per_vs"] / row["sumo_us_per_vs"]
        for p in (*PHASES, "other"):
            row[f"ocbf_{p}_us"] = _median(ocbf, f"{p}_us_per_vehicle_step")
            row[f"sumo_{p}_us"] = _median(sumo, f"{p}_us_per_vehicle_step")
        row["ocbf_controller_us"] = row["ocbf_coordinator_us"] + row["ocbf_qp_us"]
        if traci and traci_lib:
            row["traci_duration_s"] = traci[0]["duration_s"]
            row["traci_mean_in_cz"] = _median(traci, "mean_in_cz")
            row["traci_us_per_vs"] = _median(traci, "us_per_vehicle_step")
            row["traci_libsumo_us_per_vs"] = _median(traci_lib, "us_per_vehicle_step")
            row["traci_sumo_step_us"] = _median(traci, "sumo_step_us_per_vehicle_step")
            row["traci_state_read_us"] = _median(traci, "state_read_us_per_vehicle_step")
            row["traci_command_us"] = _median(traci, "command_us_per_vehicle_step")
            row["libsumo_over_traci"] = row["traci_libsumo_us_per_vs"] / row["traci_us_per_vs"]
            row["traci_speedup"] = row["traci_us_per_vs"] / row["traci_libsumo_us_per_vs"]
        table.append(row)
    return table


def format_table(table: list[dict[str, Any]], memory: list[dict[str, Any]]) -> str:
    """The bench table as Markdown (what the README shows)."""
    head = ("| scenario | target | demand.scale | in CZ (OCBF / SUMO) | SUMO arm µs/veh-step "
            "| OCBF arm µs/veh-step | OCBF/SUMO | OCBF real-time factor | OCBF split µs: SUMO "
            "step / read / coordinator / QP / command / recording / other | OCBF TraCI vs "
            "libsumo µs/veh-step, short run (speed-up) | infeasible QP steps |")
    lines = [head, "|" + "---|" * 11]
    for r in table:
        split = " / ".join(f"{r[f'ocbf_{p}_us']:.2f}" for p in (*PHASES, "other"))
        traci = (f"{r['traci_us_per_vs']:.1f} vs {r['traci_libsumo_us_per_vs']:.1f} "
                 f"({r['traci_speedup']:.1f}x)" if "traci_us_per_vs" in r else "-")
        scale = f"{r['scale']:g}" + ("" if r["reachable"] else " (max)")
        target = f"{r['target_in_cz']}" if r["reachable"] else f"≥{r['target_in_cz']}"
        lines.append(
            f"| {r['scenario']} | {target} | {scale} | "
            f"{r['mean_in_cz_ocbf']:.1f} / {r['mean_in_cz_sumo']:.1f} | "
            f"{r['sumo_us_per_vs']:.2f} | {r['ocbf_us_per_vs']:.2f} | "
            f"{r['ocbf_over_sumo']:.2f} | {r['ocbf_realtime_factor']:.0f}x | {split} | "
            f"{traci} | {r['infeasible_qp_steps']} |")
    if memory:
        lines += ["", "| scenario | simulated | demand | peak RSS (MB) | wall (s) |",
                  "|---|---|---|---|---|"]
        for m in memory:
            lines.append(f"| {m['scenario']} | {m['duration_s']:.0f} s | default (scale 1) | "
                         f"{m['peak_rss_mb']:.0f} | {m['wall_s']:.1f} |")
    return "\n".join(lines)


def run_bench(out: Path, *, quick: bool = False, scenarios: list[str] | None = None,
              targets: list[int] | None = None, reps: int | None = None,
              duration: float | None = None, memory: bool = True, traci: bool = True,
              traci_target: int = 100, memory_duration: float | None = None, seed: int = 1,
              log=print) -> dict[str, Any]:
    """Run the bench into ``out`` (bench.json, bench.parquet); returns bench.json's content."""
    import pandas as pd

    from ocbf_traffic.runner import prepare_out, versions

    scenarios = scenarios or list(SCENARIOS)
    targets = targets or list(TARGETS)
    cfg = plan(quick, scenarios, targets)
    if memory_duration is not None:
        cfg["memory_duration_s"] = memory_duration
    if reps is not None:
        cfg["reps"] = cfg["traci_reps"] = reps
    if duration is not None:
        cfg["duration_s"] = duration
        cfg["traci_duration_s"] = min(cfg["traci_duration_s"], duration)
    prepare_out(out)
    runs = out / "runs"
    info = machine()
    rows: list[dict[str, Any]] = []
    started = time.time()
    n = 0
    for scen, target, scale in cfg["levels"]:
        mine = [t for s_, t, _ in cfg["levels"] if s_ == scen]
        traci_at = min(mine, key=lambda t: abs(t - traci_target))  # per scenario
        reachable = scale is not None
        k = scale if reachable else MAX_SCALE
        jobs = [("speed", "sumo", "libsumo", cfg["duration_s"], cfg["reps"]),
                ("speed", "ocbf", "libsumo", cfg["duration_s"], cfg["reps"])]
        if traci and target == traci_at:
            # TraCI costs ~100 us per call: a shorter run, against libsumo over the same run.
            jobs += [("traci", "ocbf", "libsumo", cfg["traci_duration_s"], cfg["traci_reps"]),
                     ("traci", "ocbf", "traci", cfg["traci_duration_s"], cfg["traci_reps"])]
        for rep in range(max(j[4] for j in jobs)):
            for kind, controller, backend, dur, nrep in jobs:  # interleaved: same load
                if rep >= nrep:
                    continue
                n += 1
                row = measure(scen, controller, k, dur, seed, backend,
                              runs / f"{n:03d}-{scen}-{target}-{controller}-{backend}")
                row.update(kind=kind, target=target, reachable=reachable, rep=rep)
                rows.append(row)
                log(f"  {scen:<12} ~{target:<3} {controller:<4} {backend:<7} rep {rep}: "
                    f"{row['mean_in_cz']:6.1f} in CZ, {row['us_per_vehicle_step']:7.2f} "
                    f"us/veh-step")
    mem_rows = []
    if memory:
        for scen in scenarios:
            n += 1
            row = measure(scen, "ocbf", 1.0, cfg["memory_duration_s"], seed, "libsumo",
                          runs / f"{n:03d}-{scen}-memory")
            row.update(kind="memory", target=None, reachable=True, rep=0)
            rows.append(row)
            mem_rows.append(row)
            log(f"  {scen:<12} {cfg['memory_duration_s']:.0f} s at default demand: "
                f"peak {row['peak_rss_mb']:.0f} MB")
    shutil.rmtree(runs, ignore_errors=True)
    table = aggregate(rows)
    info["loadavg_end"] = list(os.getloadavg()) if hasattr(os, "getloadavg") else None
    sumo_version = next((r["sumo_version"] for r in rows if r.get("sumo_version")), "")
    result = {
        "command": "ocbf-traffic bench" + (" --quick" if quick else ""),
        "quick": quick, "machine": info, "versions": versions(sumo_version),
        "settings": {k: v for k, v in cfg.items() if k != "levels"} | {"seed": seed},
        "bench_wall_s": time.time() - started,
        "table": table,
        "memory": [{"scenario": m["scenario"], "duration_s": m["duration_s"],
                    "peak_rss_mb": m["peak_rss_mb"], "wall_s": m["wall_s"]}
                   for m in mem_rows],
        "markdown": format_table(table, mem_rows),
    }
    df = pd.DataFrame(rows)
    tmp = out / "bench.parquet.tmp"
    df.to_parquet(tmp, index=False)
    os.replace(tmp, out / "bench.parquet")
    tmp = out / "bench.json.tmp"
    tmp.write_text(json.dumps(result, indent=2, default=float) + "\n")
    os.replace(tmp, out / "bench.json")
    return result


def calibrate(scenarios: list[str], targets: list[int], duration: float, out: Path,
              seed: int = 1, log=print) -> dict[str, dict[int, float | None]]:
    """Measure the mean count in the CZ (OCBF arm) over a grid of scales; interpolate.

    The count grows with demand until the CZ is full; a target above the largest count
    measured gets None (not reachable).
    """
    grid = (1.0, 2.0, 3.0, 4.0, 6.0, 8.0, 11.0, 15.0, 20.0)
    found: dict[str, dict[int, float | None]] = {}
    for scen in scenarios:
        pts = []
        for i, k in enumerate(grid):
            row = measure(scen, "ocbf", k, duration, seed, "libsumo", out / f"cal-{scen}-{i}")
            pts.append((k, row["mean_in_cz"]))
            log(f"  {scen:<12} scale {k:5.1f}: {row['mean_in_cz']:6.1f} in CZ")
        found[scen] = {}
        for t in targets:
            found[scen][t] = None
            for (k0, c0), (k1, c1) in zip(pts, pts[1:], strict=False):
                if c0 <= t <= c1 and c1 > c0:
                    found[scen][t] = round(k0 + (t - c0) / (c1 - c0) * (k1 - k0), 1)
                    break
            if found[scen][t] is None and pts[0][1] >= t:
                found[scen][t] = pts[0][0]
    return found


# -- command line ----------------------------------------------------------------------------
def add_arguments(p: argparse.ArgumentParser) -> None:
    """Options of ``ocbf-traffic bench``."""
    p.add_argument("--quick", action="store_true",
                   help="fewer and shorter runs (one repetition, 30 s; memory over 300 s)")
    p.add_argument("--out", default="results/bench", help="output folder (default: %(default)s)")
    p.add_argument("--scenarios", help=f"comma-separated (default: {','.join(SCENARIOS)})")
    p.add_argument("--targets", help="vehicles in the CZ, comma-separated (default: "
                   f"{','.join(map(str, TARGETS))})")
    p.add_argument("--reps", type=int, help="repetitions per arm (default: 3, quick 1)")
    p.add_argument("--duration", type=float, help="simulated seconds per run (default: 120)")
    p.add_argument("--no-memory", action="store_true", help="skip the one-hour memory runs")
    p.add_argument("--memory-duration", type=float,
                   help="simulated seconds of the memory runs (default: 3600, quick 300)")
    p.add_argument("--no-traci", action="store_true", help="skip the TraCI runs")
    p.add_argument("--calibrate", action="store_true",
                   help="only measure the demand scales of the targets and print them")


def _csv(text: str | None, conv=str) -> list | None:
    return [conv(t.strip()) for t in text.split(",") if t.strip()] if text else None


def cmd_bench(args: argparse.Namespace) -> int:
    """``ocbf-traffic bench``."""
    scenarios = _csv(args.scenarios)
    targets = _csv(args.targets, int)
    out = Path(args.out)
    if args.calibrate:
        found = calibrate(scenarios or list(SCENARIOS), targets or list(TARGETS),
                          args.duration or 120.0, out / "calibration")
        print(json.dumps(found, indent=2))
        return 0
    res = run_bench(out, quick=args.quick, scenarios=scenarios, targets=targets,
                    reps=args.reps, duration=args.duration, memory=not args.no_memory,
                    traci=not args.no_traci, memory_duration=args.memory_duration)
    m = res["machine"]
    print(f"\nmachine: {m['cpu']}, {m['cores']} cores, load {m['loadavg_start']}; "
          f"SUMO {res['versions']['sumo']}, Python {m['python']}, numpy "
          f"{res['versions']['numpy']}; medians of {res['settings']['reps']} repetitions, "
          f"{res['settings']['duration_s']:.0f} s simulated each\n")
    print(res["markdown"])
    print(f"\nwritten: {out / 'bench.json'}, {out / 'bench.parquet'}")
    return 0


if __name__ == "__main__":
    if len(sys.argv) == 3 and sys.argv[1] == "--worker":
        sys.exit(worker_main(sys.argv[2]))
    sys.exit("usage: python -m ocbf_traffic.bench --worker SPEC (internal)")
