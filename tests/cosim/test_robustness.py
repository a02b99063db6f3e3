"""Robustness: interrupted runs keep readable outputs, an unwritable output folder is one
line, an interruption inside compiled code is recognised. Noise and infeasible QPs over
whole runs: tests/e2e/test_robustness.py."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import pandas as pd
import pytest

from tests.conftest import ROOT, cli


@pytest.mark.slow
@pytest.mark.parametrize("sig, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_interrupted_run_stops_and_keeps_readable_outputs(tmp_path, sig, code):
    out = tmp_path / "run"
    proc = subprocess.Popen(
        # ten simulated hours, so that the signal lands mid-run: one hour of merging now
        # runs in about 3.5 s, close to the 3 s this waits
        [sys.executable, "-m", "ocbf_traffic.cli", "run", "merging", "--duration", "36000",
         "--no-progress", "--out", str(out)], cwd=ROOT, stdout=subprocess.PIPE,
        stderr=subprocess.PIPE, text=True, env=dict(os.environ, PYTHONUNBUFFERED="1"))
    deadline = time.monotonic() + 60
    while not (out / "steps.parquet.part").exists() and time.monotonic() < deadline:
        time.sleep(0.1)
    time.sleep(3.0)  # let it record a few hundred steps
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == code, err
    assert "Traceback" not in err and "interrupted" in err and len(err.strip().splitlines()) == 1
    meta = json.loads((out / "run.json").read_text())
    assert meta["status"] == "interrupted"
    steps = pd.read_parquet(out / "steps.parquet")
    assert 0 < steps["time_s"].max() < 36000 and len(steps) > 100
    summ = pd.read_parquet(out / "summary.parquet").iloc[0]
    assert summ["status"] == "interrupted" and summ["vehicle_steps"] == len(steps)
    assert len(pd.read_parquet(out / "vehicles.parquet")) == summ["vehicles_entered"]
    assert not list(out.glob("*.part")) and not list(out.glob("*.tmp"))


@pytest.mark.slow
def test_unwritable_output_folder_is_one_line(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    r = cli("run", "merging", "--duration", "1", "--out", str(blocker / "sub"))
    assert r.returncode == 2 and "cannot be written" in r.stderr
    assert "Traceback" not in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert blocker.read_text() == "x"  # nothing already there was touched


def test_an_interruption_inside_a_compiled_call_is_recognised():
    """A signal landing inside a numba kernel surfaces as a SystemError chained to the
    KeyboardInterrupt / Interrupted; the runner finds it in the chain (and nothing else)."""
    from ocbf_traffic.cosim.runner import _interruption
    from ocbf_traffic.errors import Interrupted

    for cause in (KeyboardInterrupt(), Interrupted("SIGTERM")):
        try:
            try:
                try:
                    raise cause
                except BaseException as inner:
                    raise SystemError("_numba_unpickle returned a result") from inner
            except SystemError as mid:
                raise SystemError("CPUDispatcher(ocbf_step) returned a result") from mid
        except SystemError as exc:
            assert _interruption(exc) is cause
    assert _interruption(SystemError("a real failure")) is None
