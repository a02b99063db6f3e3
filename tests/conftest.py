"""Shared helpers: run the real CLI in a subprocess, run scenarios into temp folders."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def cli(*args: str, timeout: float = 600) -> subprocess.CompletedProcess:
    """Run ``ocbf-traffic ARGS`` as a user would (the installed console script's module)."""
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    return subprocess.run([sys.executable, "-m", "ocbf_traffic.cli", *args], cwd=ROOT,
                          capture_output=True, text=True, timeout=timeout, env=env)


@pytest.fixture(scope="session", autouse=True)
def compiled_kernels():
    """Compile (or load) the numba kernels once, before any test starts a subprocess, so
    that parallel runs on a fresh clone do not each compile them."""
    from ocbf_traffic import control

    control.warm_up()


@pytest.fixture
def run_cli():
    return cli


@pytest.fixture(scope="session")
def display():
    """An X display for sumo-gui: $DISPLAY if set, else a virtual one (Xvfb, Debian's
    package xvfb) started here. Without either the GUI tests skip, saying so, unless
    OCBF_REQUIRE_DISPLAY is set (CI sets it: there a missing display is a failure)."""
    import shutil

    if os.environ.get("DISPLAY"):
        yield os.environ["DISPLAY"]
        return
    xvfb = shutil.which("Xvfb")
    if xvfb is None:
        msg = "no display: DISPLAY is unset and Xvfb is not installed (apt-get install xvfb)"
        if os.environ.get("OCBF_REQUIRE_DISPLAY"):
            pytest.fail(msg)
        pytest.skip(msg)
    r, w = os.pipe()
    proc = subprocess.Popen([xvfb, "-displayfd", str(w), "-screen", "0", "1280x1024x24",
                             "-nolisten", "tcp"], pass_fds=(w,), stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    os.close(w)
    with os.fdopen(r) as f:
        number = f.readline().strip()
    if not number:
        proc.kill()
        pytest.fail("Xvfb started but gave no display number")
    os.environ["DISPLAY"] = f":{number}"
    try:
        yield os.environ["DISPLAY"]
    finally:
        del os.environ["DISPLAY"]
        proc.terminate()
        proc.wait(timeout=10)


def same_vehicles(routes: str) -> str:
    """A run's route file without its vehicle types: the vehicles both arms get (ids,
    routes, departures). The types say who drives them: the OCBF arm's CAVs and HDVs, the
    SUMO arm's human drivers only."""
    import re

    lines = [ln for ln in routes.splitlines() if "<vType " not in ln]
    return re.sub(r' type="[^"]*"', "", "\n".join(lines))
