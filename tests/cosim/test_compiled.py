"""The step loop's compiled code: a rerun of a seed gives the same bits, nothing compiles
inside the loop, a fresh process compiles nothing once the cache holds the kernels."""

from __future__ import annotations

import pandas as pd
import pytest

from ocbf_traffic.cosim.runner import run
from ocbf_traffic.scenario.config import load_scenario

#: Rerun by `make test` with numpy's SIMD dispatch reduced (see the Makefile).
pytestmark = pytest.mark.numerics


def test_a_rerun_of_the_same_seed_gives_the_same_bits(tmp_path):
    """The OCBF arm is deterministic: the same seed twice, every Parquet column equal."""


    frames = []
    for k in range(2):
        sc = load_scenario("intersection", ["demand.scale=3"], controller="ocbf",
                           duration=40.0, seed=5)
        run(sc, tmp_path / str(k))
        frames.append({f: pd.read_parquet(tmp_path / str(k) / f"{f}.parquet")
                       for f in ("steps", "vehicles", "summary")})
    assert frames[0]["steps"]["u"].notna().sum() > 500
    for f in ("steps", "vehicles"):
        pd.testing.assert_frame_equal(frames[0][f], frames[1][f])
    timing = [c for c in frames[0]["summary"] if "wall" in c or c.endswith("_per_s")]
    pd.testing.assert_frame_equal(frames[0]["summary"].drop(columns=timing),
                                  frames[1]["summary"].drop(columns=timing))


@pytest.mark.slow
def test_no_kernel_compiles_inside_the_step_loop(tmp_path):
    """A new signature (a read-only or differently typed argument) would compile inside the
    timed step loop: after runs of both arms, every compiled function of the package has
    only the signatures it had when the warm-ups (control's and the recorder's) ended."""
    import subprocess
    import sys

    from tests.conftest import ROOT

    code = f"""
import importlib, pkgutil
from pathlib import Path
import ocbf_traffic
from ocbf_traffic import control
from ocbf_traffic.scenario.config import load_scenario
from ocbf_traffic.cosim import recording, runner

def counts():
    out = {{}}
    for m in pkgutil.walk_packages(ocbf_traffic.__path__, "ocbf_traffic."):
        for n, f in vars(importlib.import_module(m.name)).items():
            if hasattr(f, "signatures") and getattr(f, "__module__", None) == m.name:
                out[m.name + "." + n] = len(f.signatures)
    return out

snap = {{}}
def after(warm):
    def wrapped(*a):
        warm(*a)
        snap.update(counts())
    return wrapped

control.warm_up = after(control.warm_up)
recording.Recorder._warm_up = after(recording.Recorder._warm_up)
new = {{}}
# merging-wet with piqp: a braking profile and the batch solver's kernels
for name, ctrl, extra in (("intersection", "ocbf", []), ("roundabout", "sumo", []),
                          ("merging", "ocbf", []),
                          ("merging-wet", "ocbf", ["ocbf.qp_solver=piqp", "ocbf.cbf=pacbf"])):
    sc = load_scenario(name, ["demand.scale=4", "noise.position_std_m=0.1", *extra],
                       controller=ctrl, duration=20.0, seed=2)
    runner.run(sc, Path({str(tmp_path)!r}) / (name + ctrl))
    new.update({{n: (snap.get(n, 0), c) for n, c in counts().items() if c > snap.get(n, 0)}})
print("SEEN", len(snap), "NEW", new)
"""
    proc = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True,
                          text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "NEW {}" in proc.stdout, proc.stdout
    assert int(proc.stdout.split("SEEN")[1].split()[0]) >= 20, proc.stdout


@pytest.mark.slow
def test_a_fresh_process_compiles_nothing(tmp_path):
    """Every run is a fresh process (the CLI, each sweep and bench run): once the cache holds
    the kernels, a second process running both arms compiles nothing, not even the
    constructors numba does not cache itself (a StructRef's, ``Dict.empty`` from Python),
    which cost about 1 s of every run's start-up (:mod:`ocbf_traffic.kernel_args`)."""
    import subprocess
    import sys

    from tests.conftest import ROOT

    code = f"""
from pathlib import Path
from numba.core import event
from ocbf_traffic.scenario.config import load_scenario
from ocbf_traffic.cosim import runner

seen = event.RecordingListener()
event.register("numba:compile", seen)
for name, ctrl in (("merging", "ocbf"), ("roundabout", "sumo"), ("intersection", "ocbf")):
    sc = load_scenario(name, [], controller=ctrl, duration=10.0, seed=3)
    runner.run(sc, Path({str(tmp_path)!r}) / (name + ctrl))
print("COMPILED", sorted({{str(e.data["dispatcher"]) for _, e in seen.buffer if e.is_start}}))
"""
    runs = [subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True,
                           text=True, timeout=600) for _ in range(2)]  # the first fills the cache
    for proc in runs:
        assert proc.returncode == 0, proc.stderr[-2000:]
    assert "COMPILED []" in runs[1].stdout, runs[1].stdout
