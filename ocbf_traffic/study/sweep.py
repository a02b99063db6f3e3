"""Parameter sweeps: many runs in worker processes, resumable, local or on dask.

libsumo runs one simulation at a time per process, so runs execute in worker subprocesses
(``python -m ocbf_traffic.study.sweep --serve FD``), one run at a time each. A worker runs
one run after another (up to :data:`RUNS_PER_WORKER`): a run's outputs are the same to the
last bit whatever ran before it in the process (``tests/e2e/test_sweep.py`` checks it against a
fresh ``ocbf-traffic run``), and what a fresh process costs before its step loop (imports,
numba's cache loads, about 0.9 s against a 600 s run's 0.2-0.5 s of loop) is paid once per
worker. A failed run retires its worker; the next run gets a fresh one. The executors only
decide where workers are started from: a thread pool here (local, one worker per thread),
or a task on a ``dask.distributed`` worker (whose threads keep theirs). A crashed or killed
run is just its worker dying, so it is recorded as failed and the others go on.

A sweep file (TOML)::

    scenario = "merging"          # name or path (relative to the sweep file or the cwd)
    duration = 300                # optional; simulated seconds
    seeds = [1, 2, 3]             # or "1-3"
    [grid]                        # any key `--set` accepts, each with a list of values
    controller = ["ocbf", "sumo"]
    "demand.scale" = [0.5, 1.0]
    [set]                         # optional fixed overrides
    "ocbf.k" = 1.0

A run is identified by the sha256 of its resolved configuration (``Scenario.to_dict()`` as
canonical JSON, first 12 hex chars) and lives in ``OUT/runs/<run_id>/``; it is complete when
its ``run.json`` says ``completed`` and its ``summary.parquet`` exists, and a rerun into the
same folder only runs what is missing or failed.

With ``--executor dask --address``, the workers must see the same file system (the run
folders are absolute paths) and have ocbf-traffic installed in the Python they run.

Test-only crash hook: ``OCBF_TRAFFIC_TEST_CRASH_RUN=<run_id>[:<step>]`` makes the worker of
that run SIGKILL itself when it records step ``<step>`` (default 100), i.e. mid-simulation.
"""

from __future__ import annotations

import argparse
import atexit
import hashlib
import itertools
import json
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor, as_completed
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import pandas as pd

from ocbf_traffic.atomic import write_parquet_atomic, write_text_atomic
from ocbf_traffic.errors import UserError
from ocbf_traffic.scenario.config import describe_keys, load_scenario, read_toml, scenario_path
from ocbf_traffic.sim.tripinfo import MEANS as TRIP_MEANS
from ocbf_traffic.study.dataset import StudyRun, publish, run_keys

#: Summary columns that depend on the machine, not on the simulation.
WALL_COLUMNS = ("wall_time_s", "vehicle_steps_per_s")
#: Environment variable of the test-only crash hook (see the module docstring).
CRASH_ENV = "OCBF_TRAFFIC_TEST_CRASH_RUN"
#: Prefix of the one error line a worker prints on stderr.
ERROR_MARK = "ocbf-traffic-worker: error: "
#: Runs a worker process executes before a fresh one replaces it: bounds what a long sweep's
#: worker accumulates (about 1 MB of resident memory per run, measured over runs of the
#: three scenarios).
RUNS_PER_WORKER = 50
SWEEP_KEYS = ("scenario", "duration", "seeds", "grid", "set", "description")


# -- run specifications ----------------------------------------------------------------------
def config_hash(config: Mapping[str, Any]) -> str:
    """First 12 hex chars of the sha256 of the configuration as canonical JSON."""
    text = json.dumps(config, sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:12]


def toml_literal(value: Any) -> str:
    """A value as the VALUE text of ``--set KEY=VALUE`` (parsed back as TOML)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int | float):
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value)  # a TOML basic string for anything JSON can escape
    raise UserError(f"value {value!r}: only numbers, strings and booleans can be swept")


@dataclass
class RunSpec:
    """One run to execute: how to resolve its scenario and where its files go.

    ``error`` is set (and nothing is executed) when the configuration did not validate.
    """

    scenario: str
    overrides: list[str]
    cli: dict[str, Any]
    out_dir: str
    run_id: str = ""
    labels: dict[str, Any] = field(default_factory=dict)
    config: dict[str, Any] | None = None
    error: str | None = None

    @classmethod
    def resolve(cls, scenario: str, overrides: Sequence[str], out_dir: Path | None = None,
                runs_dir: Path | None = None, labels: Mapping[str, Any] | None = None,
                **cli: Any) -> RunSpec:
        """Validate the configuration now; its hash names the run folder under ``runs_dir``."""
        cli = {k: v for k, v in cli.items() if v is not None}
        if scenario.endswith(".toml"):  # absolute paths: a dask worker may run elsewhere
            scenario = str(Path(scenario).resolve())
        spec = cls(scenario, list(overrides), cli, str(Path(out_dir).resolve()) if out_dir
                   else "", labels=dict(labels or {}))
        try:
            sc = load_scenario(scenario, spec.overrides, **cli)
        except UserError as exc:
            spec.error = str(exc)
            spec.run_id = "invalid-" + config_hash({"s": scenario, "o": spec.overrides, **cli})
        else:
            spec.config = sc.to_dict()
            spec.run_id = config_hash(spec.config)
        if not spec.out_dir:
            if runs_dir is None:
                raise ValueError("either out_dir or runs_dir is needed")
            spec.out_dir = str((runs_dir / spec.run_id).resolve())
        return spec


def is_complete(spec: RunSpec) -> bool:
    """A run is complete when run.json says completed (for this very configuration) and its
    summary.parquet exists."""
    out = Path(spec.out_dir)
    try:
        meta = json.loads((out / "run.json").read_text())
    except (OSError, ValueError):
        return False
    return (meta.get("status") == "completed" and (out / "summary.parquet").is_file()
            and spec.config is not None and config_hash(meta.get("config", {}))
            == config_hash(spec.config))


# -- executing runs in worker processes ------------------------------------------------------
def _signal_name(code: int) -> str:
    try:
        return signal.Signals(code).name
    except ValueError:
        return f"signal {code}"


class _Worker:
    """A worker subprocess (:func:`serve_main`) that executes runs one after another: a run
    is a JSON line on its stdin, its exit code a line back on a pipe of its own (the run's
    output goes to its ``worker.log``)."""

    def __init__(self, log: Path):
        read_fd, write_fd = os.pipe()
        # The worker starts with its output on the first run's log: an import error lands
        # there, as a run's own errors do.
        with open(log, "ab") as fh:
            self.proc = subprocess.Popen(
                [sys.executable, "-m", "ocbf_traffic.study.sweep", "--serve", str(write_fd)],
                stdin=subprocess.PIPE, stdout=fh, stderr=subprocess.STDOUT,
                pass_fds=(write_fd,))
        os.close(write_fd)
        self.replies = os.fdopen(read_fd)
        self.runs = 0

    def run(self, payload: str) -> int:
        """Execute one run; its exit code (that of the process if it died: a signal is
        negative, as :attr:`subprocess.Popen.returncode`)."""
        try:
            self.proc.stdin.write(payload.encode() + b"\n")
            self.proc.stdin.flush()
            line = self.replies.readline()
        except OSError:  # it died before reading the run
            line = ""
        if not line:
            self.close()
            return self.proc.returncode or 1
        self.runs += 1
        return int(line)

    @property
    def alive(self) -> bool:
        return self.proc.poll() is None and self.runs < RUNS_PER_WORKER

    def close(self) -> None:
        """End the worker (it exits when its stdin closes) and wait for it."""
        try:
            self.proc.stdin.close()
        except OSError:
            pass
        self.proc.wait()
        self.replies.close()


class _Workers:
    """One worker per executing thread (the local pool's threads, a dask worker's)."""

    def __init__(self) -> None:
        self._mine = threading.local()
        self._all: list[_Worker] = []
        self._lock = threading.Lock()

    def run(self, payload: str, log: Path) -> int:
        w = getattr(self._mine, "worker", None)
        if w is None or not w.alive:
            if w is not None:
                w.close()
            w = self._mine.worker = _Worker(log)
            with self._lock:
                self._all.append(w)
        code = w.run(payload)
        if code != 0:  # a failed run retires its worker: whatever it left, a fresh one
            w.close()
            self._mine.worker = None
        return code

    def close(self) -> None:
        with self._lock:
            workers, self._all = self._all, []
        for w in workers:
            if w.proc.returncode is None:
                w.close()


_WORKERS = _Workers()
atexit.register(_WORKERS.close)


def execute(spec_dict: dict[str, Any]) -> dict[str, Any]:
    """Execute one spec in this thread's worker process; returns ``{run_id, status, error,
    summary}``.

    Module-level and dependency-free so that it can be shipped to a dask worker.
    """
    spec = RunSpec(**spec_dict)
    out = Path(spec.out_dir)
    if out.exists():  # a failed or partial earlier attempt: start clean
        shutil.rmtree(out)
    out.mkdir(parents=True)
    (out / "worker.log").touch()
    payload = json.dumps({k: spec_dict[k] for k in ("scenario", "overrides", "cli", "out_dir",
                                                     "run_id")})
    started = time.time()
    code = _WORKERS.run(payload, out / "worker.log")
    res: dict[str, Any] = {"run_id": spec.run_id, "status": "failed", "error": None,
                           "summary": None, "started": started, "finished": time.time()}
    if code == 0 and is_complete(spec):
        res["status"] = "completed"
        res["summary"] = pd.read_parquet(out / "summary.parquet").iloc[0].to_dict()
        return res
    text = (out / "worker.log").read_text(errors="replace").splitlines()
    marked = [ln[len(ERROR_MARK):] for ln in text if ln.startswith(ERROR_MARK)]
    if marked:
        res["error"] = marked[-1]
    elif code < 0:
        res["error"] = f"worker process killed by {_signal_name(-code)}"
    else:
        tail = next((ln.strip() for ln in reversed(text) if ln.strip()), "no output")
        res["error"] = f"worker process exited with code {code}: {tail[:300]}"
    return res


def _install_crash_hook(run_id: str) -> None:
    """The test-only hook: SIGKILL this process at a given recorded step of ``run_id``."""
    target = os.environ.get(CRASH_ENV, "")
    if not target:
        return
    rid, _, step = target.partition(":")
    if rid != run_id:
        return
    from ocbf_traffic.cosim import recording

    at = int(step or 100)
    original = recording.Recorder.record
    count = itertools.count()

    def record(self, *args, **kwargs):
        if next(count) == at:
            os.kill(os.getpid(), signal.SIGKILL)
        return original(self, *args, **kwargs)

    recording.Recorder.record = record  # type: ignore[method-assign]


def serve_main(reply_fd: int) -> int:
    """Body of a worker subprocess: runs read from stdin, one JSON line each, executed one
    after another with this process's output (file descriptors 1 and 2, SUMO's too) on the
    run's ``worker.log``; each run's exit code goes back as a line on ``reply_fd``. Ends
    when stdin closes, or after a failed run."""
    replies = os.fdopen(reply_fd, "w", buffering=1)
    for line in sys.stdin:
        spec = json.loads(line)
        sys.stdout.flush()
        sys.stderr.flush()
        log = os.open(Path(spec["out_dir"]) / "worker.log",
                      os.O_WRONLY | os.O_APPEND | os.O_CREAT)
        os.dup2(log, 1)
        os.dup2(log, 2)
        os.close(log)
        code = worker_main(line)
        sys.stdout.flush()
        sys.stderr.flush()
        replies.write(f"{code}\n")
        if code != 0:
            break
    return 0


def worker_main(payload: str) -> int:
    """One run in a worker: resolve the scenario again and run it."""
    from ocbf_traffic.cosim.runner import run

    spec = json.loads(payload)
    try:
        sc = load_scenario(spec["scenario"], spec["overrides"], **spec["cli"])
        if config_hash(sc.to_dict()) != spec["run_id"]:
            raise UserError("configuration changed between planning and running")
        _install_crash_hook(spec["run_id"])
        run(sc, Path(spec["out_dir"]), progress=False)
    except Exception as exc:  # any failure is reported as the run's error, in one line
        msg = " ".join(str(exc).split()) or type(exc).__name__
        if not isinstance(exc, UserError):
            msg = f"{type(exc).__name__}: {msg}"
        print(ERROR_MARK + msg[:500], file=sys.stderr, flush=True)
        return 1
    return 0


# -- executors -------------------------------------------------------------------------------
ResultCallback = Callable[[RunSpec, dict[str, Any]], None]


def run_local(specs: Sequence[RunSpec], workers: int, on_result: ResultCallback) -> None:
    """The runs in at most ``workers`` worker processes at a time (one per thread)."""
    try:
        with ThreadPoolExecutor(max_workers=max(1, workers)) as pool:
            futures = {pool.submit(execute, asdict(s)): s for s in specs}
            for fut in as_completed(futures):
                on_result(futures[fut], _result_of(fut, futures[fut]))
    finally:
        _WORKERS.close()


def run_dask(specs: Sequence[RunSpec], workers: int, address: str | None,
             on_result: ResultCallback) -> None:
    """Each run as a dask task, executed by its dask worker thread's worker process."""
    try:
        from dask.distributed import Client, LocalCluster
        from dask.distributed import as_completed as dask_completed
    except ImportError:
        raise UserError("--executor dask needs dask[distributed]: pip install "
                        "'ocbf-traffic[dask]'") from None
    cluster = None
    try:
        if address:
            try:
                client = Client(address, timeout=20)
            except OSError as exc:
                raise UserError(f"cannot connect to the dask scheduler at {address!r}: "
                                f"{exc}") from None
        else:
            cluster = LocalCluster(n_workers=max(1, workers), threads_per_worker=1,
                                   processes=True, dashboard_address=None)
            client = Client(cluster)
        with client:
            futures = {client.submit(execute, asdict(s), key=f"run-{s.run_id}", pure=False): s
                       for s in specs}
            for fut in dask_completed(list(futures)):
                on_result(futures[fut], _result_of(fut, futures[fut]))
    finally:
        if cluster is not None:
            cluster.close()


def _result_of(fut: Any, spec: RunSpec) -> dict[str, Any]:
    """A future's result; an exception (e.g. a lost dask worker) makes a failed run."""
    try:
        return fut.result()
    except Exception as exc:
        return {"run_id": spec.run_id, "status": "failed", "summary": None,
                "error": f"executor error: {type(exc).__name__}: {' '.join(str(exc).split())}"}


def execute_all(specs: Sequence[RunSpec], *, executor: str = "local", workers: int | None = None,
                address: str | None = None, progress: bool = False,
                on_result: ResultCallback | None = None, log: Path | None = None,
                ) -> dict[str, dict[str, Any]]:
    """Execute the specs that are not complete yet; returns a result per run_id (all specs).

    Invalid specs give a failed result without running; complete ones are read back.
    """
    workers = workers or os.cpu_count() or 1
    results: dict[str, dict[str, Any]] = {}
    todo: list[RunSpec] = []
    for s in specs:
        if s.error is not None:
            results[s.run_id] = {"run_id": s.run_id, "status": "failed", "error": s.error,
                                 "summary": None}
        elif is_complete(s):
            summary = pd.read_parquet(Path(s.out_dir) / "summary.parquet").iloc[0].to_dict()
            results[s.run_id] = {"run_id": s.run_id, "status": "completed", "error": None,
                                 "summary": summary, "reused": True}
        else:
            todo.append(s)
    lock = threading.Lock()
    _log(log, f"sweep start: {len(specs)} runs, {len(todo)} to execute")
    for s in todo:
        _log(log, f"queued {s.run_id}")
    bar = _Progress(len(todo)) if progress and todo else None

    def done(spec: RunSpec, res: dict[str, Any]) -> None:
        with lock:
            results[spec.run_id] = res
            _log(log, f"{res['status']} {spec.run_id}"
                 + (f" error: {res['error']}" if res.get("error") else ""))
            if bar is not None:
                bar.advance(res["status"])
            if on_result is not None:
                on_result(spec, res)

    try:
        if todo:
            if executor == "local":
                run_local(todo, workers, done)
            elif executor == "dask":
                run_dask(todo, workers, address, done)
            else:
                raise UserError(f"--executor {executor!r}: allowed local, dask")
    finally:
        if bar is not None:
            bar.stop()
    _log(log, "sweep end")
    return results


def _log(path: Path | None, line: str) -> None:
    if path is not None:
        with open(path, "a") as fh:
            fh.write(f"{time.strftime('%Y-%m-%dT%H:%M:%S')} pid={os.getpid()} {line}\n")


class _Progress:
    """A rich progress bar with ETA on stderr."""

    def __init__(self, total: int):
        from rich.console import Console
        from rich.progress import (
            BarColumn,
            MofNCompleteColumn,
            Progress,
            TextColumn,
            TimeElapsedColumn,
            TimeRemainingColumn,
        )

        self.failed = 0
        self.bar = Progress(TextColumn("runs"), BarColumn(), MofNCompleteColumn(),
                            TextColumn("{task.fields[failed]} failed"), TimeElapsedColumn(),
                            TextColumn("ETA"), TimeRemainingColumn(),
                            console=Console(stderr=True))
        self.bar.start()
        self.task = self.bar.add_task("runs", total=total, failed=0)

    def advance(self, status: str) -> None:
        self.failed += status != "completed"
        self.bar.update(self.task, advance=1, failed=self.failed)

    def stop(self) -> None:
        self.bar.stop()


# -- sweep files -----------------------------------------------------------------------------
def parse_seeds(spec: Any, where: str = "--seeds") -> list[int]:
    """Seeds from ``1-10``, ``1,3,5``, a single number, or a list of integers."""
    if isinstance(spec, int) and not isinstance(spec, bool):
        items: list[Any] = [spec]
    elif isinstance(spec, list):
        items = spec
    elif isinstance(spec, str):
        items = []
        for part in spec.replace(" ", "").split(","):
            lo, dash, hi = part.partition("-")
            if not (lo.isdigit() and (not dash or hi.isdigit())):
                raise UserError(f"{where} {spec!r}: expected seeds like 1-10, 1,3,5 or 7")
            if dash and int(hi) < int(lo):
                raise UserError(f"{where} {spec!r}: range {part} is empty (end below start)")
            items.extend(range(int(lo), int(hi) + 1) if dash else [int(lo)])
    else:
        raise UserError(f"{where}: expected a list of integers or a string like 1-10")
    for s in items:
        if isinstance(s, bool) or not isinstance(s, int) or not 0 <= s <= 2**31 - 1:
            raise UserError(f"{where}: seed {s!r} is not an integer in [0, 2147483647]")
    if not items:
        raise UserError(f"{where}: no seeds given")
    if len(set(items)) != len(items):
        raise UserError(f"{where} {spec!r}: seeds repeat")
    return items


def _known_key(key: str) -> bool:
    keys = {k for k, *_ in describe_keys()}
    return key in keys or (key.startswith("demand.flows.") and len(key) > len("demand.flows."))


@dataclass
class Sweep:
    """A parsed sweep file."""

    path: Path
    scenario: str
    seeds: list[int]
    grid: dict[str, list[Any]]
    fixed: dict[str, Any]
    duration: float | None = None

    def specs(self, runs_dir: Path) -> list[RunSpec]:
        """Every grid point times every seed, in a deterministic order."""
        fixed = [f"{k}={toml_literal(v)}" for k, v in self.fixed.items()]
        keys = list(self.grid)
        out = []
        for values in itertools.product(*(self.grid[k] for k in keys)):
            point = dict(zip(keys, values, strict=True))
            sets = fixed + [f"{k}={toml_literal(v)}" for k, v in point.items()]
            for seed in self.seeds:
                out.append(RunSpec.resolve(self.scenario, sets, runs_dir=runs_dir,
                                           labels={**point, "seed": seed}, seed=seed,
                                           duration=self.duration))
        return out


def load_sweep(path: str | Path) -> Sweep:
    """Read and check a sweep file; any problem is a one-line :class:`UserError`."""
    p = Path(path)
    if not p.is_file():
        raise UserError(f"sweep file {str(path)!r} does not exist")
    data = read_toml(p)
    unknown = [k for k in data if k not in SWEEP_KEYS]
    if unknown:
        raise UserError(f"{p}: unknown key {unknown[0]!r}; allowed top-level keys: "
                        + ", ".join(SWEEP_KEYS))
    for key in ("scenario", "seeds", "grid"):
        if key not in data:
            raise UserError(f"{p}: missing key {key!r}")
    scenario = data["scenario"]
    if not isinstance(scenario, str):
        raise UserError(f"{p}: scenario must be a name or a path to a .toml file")
    if scenario.endswith(".toml") and not Path(scenario).is_absolute():
        local = p.parent / scenario
        if local.is_file():
            scenario = str(local)
    try:
        scenario_path(scenario)
    except UserError as exc:
        raise UserError(f"{p}: {exc}") from None
    duration = data.get("duration")
    if duration is not None and (isinstance(duration, bool)
                                 or not isinstance(duration, int | float)):
        raise UserError(f"{p}: duration = {duration!r} must be a number of seconds")
    seeds = parse_seeds(data["seeds"], f"{p}: seeds")
    grid, fixed = data["grid"], data.get("set", {})
    if not isinstance(grid, dict) or not isinstance(fixed, dict):
        raise UserError(f"{p}: [grid] and [set] must be tables")
    if not grid:
        raise UserError(f"{p}: [grid] is empty; give at least one key with a list of values")
    grid = _flatten_table(grid)
    fixed = _flatten_table(fixed)
    for where, table in (("grid", grid), ("set", fixed)):
        for key, values in table.items():
            if key == "seed":
                raise UserError(f"{p}: [{where}] seed: give seeds with the top-level 'seeds'")
            if key == "duration" and duration is not None:
                raise UserError(f"{p}: duration is given both at the top level and in [{where}]")
            if not _known_key(key):
                raise UserError(f"{p}: [{where}] unknown key {key!r}; see `ocbf-traffic run "
                                "--set` keys (e.g. controller, demand.scale, ocbf.alpha)")
            if where == "grid":
                if not isinstance(values, list):
                    raise UserError(f"{p}: [grid] {key} must be a list of values")
                if not values:
                    raise UserError(f"{p}: [grid] {key} is an empty list")
                for v in values:
                    toml_literal(v)
            else:
                toml_literal(values)
    try:  # the fixed part must be valid on its own, or every run would fail the same way
        load_scenario(scenario, [f"{k}={toml_literal(v)}" for k, v in fixed.items()],
                      duration=duration)
    except UserError as exc:
        raise UserError(f"{p}: [set]: {exc}") from None
    return Sweep(p, scenario, seeds, grid, fixed, float(duration) if duration else None)


def _flatten_table(table: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """``[grid.ocbf] alpha = [...]`` and ``"ocbf.alpha" = [...]`` mean the same key."""
    out: dict[str, Any] = {}
    for k, v in table.items():
        if isinstance(v, Mapping):
            out.update(_flatten_table(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


# -- the sweep summary -----------------------------------------------------------------------
def summary_frame(specs: Sequence[RunSpec], results: Mapping[str, Mapping[str, Any]],
                  label_keys: Sequence[str]) -> pd.DataFrame:
    """One row per finished run, in plan order: labels, run_id, status, error, summary."""
    rows = []
    for s in specs:
        res = results.get(s.run_id)
        if res is None:
            continue
        row: dict[str, Any] = {k: s.labels.get(k) for k in label_keys}
        row.update(run_id=s.run_id, status=res["status"], error=res.get("error"))
        for k, v in (res.get("summary") or {}).items():
            if k not in row:  # the labels and our status win over same-named summary keys
                row[k] = v
        rows.append(row)
    df = pd.DataFrame(rows)
    if "error" in df:
        df["error"] = df["error"].astype("string")
    return df


def run_sweep(sweep: Sweep | str | Path, out: str | Path, *, executor: str = "local",
              workers: int | None = None, address: str | None = None,
              progress: bool = False) -> pd.DataFrame:
    """Run a sweep (a :class:`Sweep` or the path of a sweep file) into ``out``, resuming
    what is there; ``executor``: ``"local"`` processes or ``"dask"`` (a LocalCluster, or
    the scheduler at ``address``). Returns the summary frame, one row per run."""
    if not isinstance(sweep, Sweep):
        sweep = load_sweep(sweep)
    out = Path(out)
    from ocbf_traffic.cosim.runner import prepare_out

    prepare_out(out)
    runs_dir = out / "runs"
    specs = sweep.specs(runs_dir)
    label_keys = [*sweep.grid, "seed"]
    seen: dict[str, RunSpec] = {}
    for s in specs:  # e.g. demand.scale = [1, 1.0]: one configuration, run once
        seen.setdefault(s.run_id, s)
    unique = list(seen.values())
    results: dict[str, dict[str, Any]] = {}
    shutil.copyfile(sweep.path, out / "sweep.toml")

    def write() -> None:
        write_parquet_atomic(summary_frame(specs, results, label_keys), out / "summary.parquet")

    def on_result(spec: RunSpec, res: dict[str, Any]) -> None:
        results[spec.run_id] = res
        write()

    results.update(execute_all(unique, executor=executor, workers=workers, address=address,
                               progress=progress, on_result=on_result, log=out / "sweep.log"))
    write()
    publish_study(out, unique, list(sweep.grid))
    df = summary_frame(specs, results, label_keys)
    write_sweep_report(out, df, sweep)
    return df


def publish_study(out: Path, specs: Sequence[RunSpec], swept: Sequence[str]) -> None:
    """The study's completed runs as one dataset per table (:mod:`.dataset`), keyed by
    run_id, controller, seed and the ``swept`` keys."""
    publish(out, [StudyRun(Path(s.out_dir).name, Path(s.out_dir),
                           run_keys(s.run_id, s.config or {}, swept, s.labels))
                  for s in specs if is_complete(s)])


#: Summary columns aggregated over seeds in the sweep report.
REPORT_METRICS = ("mean_travel_time_s", "mean_energy", "mean_fuel_mg", "throughput_veh_per_h",
                  "collisions", "collisions_cz_cav", "collisions_cz_hdv",
                  "collisions_outside_cz", "min_rear_end_margin_m", "min_lateral_margin_m",
                  "min_lateral_margin_at_cp_m", "infeasible_fraction",
                  # mixed traffic's figures per class, where the runs have them
                  "mean_travel_time_s_cav", "mean_travel_time_s_hdv", "mean_energy_cav",
                  "mean_energy_hdv", "min_rear_end_margin_m_cav",
                  "min_lateral_margin_at_cp_m_cav")


def aggregate(df: pd.DataFrame, grid_keys: Sequence[str]) -> pd.DataFrame:
    """Per grid point over its completed seeds: mean, min and max of the report metrics."""
    done = df[df["status"] == "completed"] if "status" in df else df
    cols = [c for c in REPORT_METRICS if c in done]
    if done.empty or not cols:
        return pd.DataFrame()
    g = done.groupby(list(grid_keys), dropna=False)[cols]
    agg = pd.concat({"mean": g.mean(), "min": g.min(), "max": g.max()}, axis=1)
    agg.columns = [f"{c}_{stat}" for stat, c in agg.columns]
    agg["seeds"] = g.size()
    return agg.reset_index()


#: The sweep report's table: (summary column, how the seeds are combined). ``ci``: mean and
#: 95 % Student-t interval; ``sum``, ``min``, ``max`` over the seeds. The ``*_cav`` and
#: ``*_hdv`` figures of mixed traffic, the ``ssm_*`` and the trip ones appear where the runs
#: have them.
REPORT_TABLE = (
    *[(f"{c}{cls}", "ci") for c in ("mean_travel_time_s", "mean_delay_s", "mean_energy",
                                     "mean_fuel_mg", "throughput_veh_per_h")
      for cls in ("", "_cav", "_hdv")],
    ("collisions", "sum"), ("collisions_with_cav", "sum"), ("collisions_hdv_only", "sum"),
    ("min_rear_end_margin_m", "min"), ("min_rear_end_margin_m_cav", "min"),
    ("min_lateral_margin_at_cp_m", "min"), ("min_lateral_margin_at_cp_m_cav", "min"),
    ("min_rear_end_margin_again_m", "min"), ("min_lateral_margin_at_cp_again_m", "min"),
    ("infeasible_fraction", "max"), ("lateral_capped_fraction", "max"),
    ("order_physics_overrides", "sum"),
    ("order_cycles_broken", "sum"),
    # DR (ocbf.sequencing = "dr"): reorders, the largest delay one vehicle took from them
    ("dr_reorders", "sum"), ("reorder_delay_max_s", "max"),
    ("stuck_at_end", "sum"), ("max_standstill_s", "max"),
    # SUMO's SSM device's conflicts (ssm.enabled), where the runs have them
    *[(f"ssm_{m}_per_1000_veh", "ci") for m in ("ttc", "ttc_1_5", "drac", "pet")],
    ("ssm_min_ttc_s", "min"), ("ssm_min_pet_s", "min"),
    # the trips of a route file's runs (sim/tripinfo.py): RESCO's delay, the whole map's
    *[(c, "ci") for c in TRIP_MEANS],
)


def report_table(df: pd.DataFrame, grid_keys: Sequence[str]) -> tuple[list[str], list[list[str]]]:
    """Header and rows of ``sweep.md``: one row per grid point over its completed seeds,
    the columns of :data:`REPORT_TABLE` that some completed run has."""
    from ocbf_traffic.study.report import mean_ci, number

    done = df[df["status"] == "completed"] if "status" in df else df
    cols = [(c, how) for c, how in REPORT_TABLE if c in done and done[c].notna().any()]
    header = [*grid_keys, "seeds"] + [f"{c} ({'mean [95 % CI]' if how == 'ci' else how})"
                                      for c, how in cols]
    rows = []
    for point, g in done.groupby(list(grid_keys), dropna=False, sort=True):
        point = point if isinstance(point, tuple) else (point,)
        cells = [str(v) for v in point] + [str(len(g))]
        for c, how in cols:
            x = pd.to_numeric(g[c], errors="coerce")
            if how == "ci":
                m, lo, hi, n = mean_ci(x)
                m, lo, hi = (number("{:.4g}", v) for v in (m, lo, hi))
                cells.append("–" if n == 0 else m if n == 1 else f"{m} [{lo}, {hi}]")
            else:
                v = getattr(x, how)()
                cells.append("–" if pd.isna(v) else number("{:.4g}", v))
        rows.append(cells)
    return header, rows


#: The per-movement fairness columns of DR's runs (``sweep.md``): vehicles.parquet's
#: column, how it is aggregated over the runs of a grid point, and its heading.
FAIRNESS = (("veh_id", "count", "passes / run"), ("delay_s", "mean", "mean delay s"),
            ("reorder_delay_s", "max", "largest reorder delay s (one vehicle)"),
            ("times_passed", "sum", "times passed / run"),
            ("places_moved_up", "sum", "places moved up / run"))


def fairness_table(out: Path, df: pd.DataFrame,
                   grid_keys: Sequence[str]) -> tuple[list[str], list[list[str]]] | None:
    """Per grid point whose runs DR reordered in, and per movement (path): the passes,
    their mean delay, the largest delay one vehicle took from being passed (the model's,
    ``reorder_delay_s``), how often its vehicles were passed and how many places they moved
    up, per run; from the study's ``vehicles`` dataset. None where DR reordered nowhere."""
    from ocbf_traffic.study.report import number

    done = df[df["status"] == "completed"] if "status" in df else df
    if "dr_reorders" not in done or not (done["dr_reorders"] > 0).any():
        return None
    runs = set(done.loc[done["dr_reorders"] > 0, "run_id"])
    cols = [c for c, _, _ in FAIRNESS]
    veh = pd.read_parquet(out / "vehicles", columns=[*grid_keys, "run_id", "path", *cols])
    veh = veh[veh["run_id"].isin(runs)]
    header = [*grid_keys, "movement", "runs"] + [h for _, _, h in FAIRNESS]
    rows = []
    for point, g in veh.groupby([*grid_keys, "path"], dropna=False, sort=True):
        n = g["run_id"].nunique()
        cells = [str(v) for v in point] + [str(n)]
        for c, how, _ in FAIRNESS:
            v = getattr(g[c], how)()
            cells.append(number("{:.3g}", v / n if how in ("count", "sum") else v))
        rows.append(cells)
    return header, rows


def write_sweep_report(out: Path, df: pd.DataFrame, sweep: Sweep) -> None:
    """``sweep.md`` (per grid point over the seeds: :func:`report_table`) and ``sweep.png``
    (metrics against the first numeric grid key); skipped when no run completed."""
    from ocbf_traffic.study.plots import sweep_figure
    from ocbf_traffic.study.report import markdown_table

    keys = list(sweep.grid)
    agg = aggregate(df, keys)
    if agg.empty:
        return
    numeric = [k for k in keys if all(isinstance(v, int | float) and not isinstance(v, bool)
                                       for v in sweep.grid[k])]
    x_key = numeric[0] if numeric else keys[0]
    header, rows = report_table(df, keys)
    lines = [f"# Sweep {sweep.path.name}: {sweep.scenario}, seeds "
             f"{', '.join(map(str, sweep.seeds))}", "",
             "Per grid point over its completed seeds: means with their 95 % Student-t "
             "interval, collisions summed, margins their minimum, infeasible fraction its "
             "maximum.", "",
             markdown_table(header, rows), ""]
    if numeric:
        sweep_figure(out, agg, x_key, [k for k in keys if k != x_key],
                     f"{sweep.path.name}: {sweep.scenario}")
        lines += ["![sweep](sweep.png)", ""]
    fair = fairness_table(out, df, keys)
    if fair is not None:
        lines += ["## DR's fairness per movement", "",
                  "The grid points whose runs DR reordered in (`ocbf.sequencing = \"dr\"`), "
                  "per movement: per run, the passes and how often their vehicles were "
                  "passed or moved up; over the runs, the passes' mean delay and the "
                  "largest delay one vehicle took from being passed (DR's model, "
                  "`reorder_delay_s`).", "", markdown_table(*fair), ""]
    write_text_atomic("\n".join(lines), out / "sweep.md")


def cmd_sweep(args: argparse.Namespace) -> int:
    """``ocbf-traffic sweep``: run a sweep file; exit 1 if any run failed."""
    sweep = load_sweep(args.sweep_file)
    if args.workers is not None and args.workers < 1:
        raise UserError(f"--workers {args.workers}: must be at least 1")
    out = Path(args.out) if args.out else Path("results") / "sweeps" / sweep.path.stem
    progress = sys.stderr.isatty() and not args.no_progress
    df = run_sweep(sweep, out, executor=args.executor, workers=args.workers,
                   address=args.address, progress=progress)
    failed = df[df["status"] != "completed"]
    print(f"{len(df) - len(failed)} of {len(df)} runs completed; summary in "
          f"{out / 'summary.parquet'}; the study as one dataset per table in {out}/steps/, "
          "vehicles/, summary/, ...")
    for _, row in failed.iterrows():
        point = ", ".join(f"{k}={row[k]}" for k in [*sweep.grid, "seed"])
        print(f"failed {row['run_id']} ({point}): {row['error']}")
    return 1 if len(failed) else 0


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Options of ``ocbf-traffic sweep``."""
    p.add_argument("sweep_file", help="sweep file (TOML; see scenarios/sweeps/)")
    p.add_argument("--executor", choices=["local", "dask"], default="local",
                   help="local process pool (default) or a dask.distributed cluster")
    p.add_argument("--address", help="dask scheduler address (default: start a LocalCluster)")
    p.add_argument("--workers", type=int, help="parallel runs (default: CPU count)")
    p.add_argument("--out", help="output folder (default: results/sweeps/<sweep file stem>)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def _main(argv: Iterable[str]) -> int:
    argv = list(argv)
    if len(argv) == 2 and argv[0] == "--serve" and argv[1].isdigit():
        return serve_main(int(argv[1]))
    print("usage: python -m ocbf_traffic.study.sweep --serve FD (internal; use "
          "`ocbf-traffic sweep`)", file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(_main(sys.argv[1:]))
