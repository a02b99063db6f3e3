"""Shared helpers: run the real CLI in a subprocess, run scenarios into temp folders, the
junctions built with SUMO's tools, the RESCO maps; every test under ``tests/e2e/`` is
``slow`` (``make test-fast`` leaves them out)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
E2E = Path(__file__).resolve().parent / "e2e"


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """The end-to-end folder is slow as a whole (whole runs, sweeps, suites, studies)."""
    for item in items:
        if E2E in item.path.parents:
            item.add_marker(pytest.mark.slow)


def _resco() -> Path | None:
    for p in (os.environ.get("OCBF_RESCO_DIR"), ROOT.parent / "shared/nets/resco",
              "/work/shared/nets/resco"):
        if p and (Path(p) / "cologne3").is_dir():
            return Path(p)
    return None


#: The RESCO maps (real junctions with their real demand), read from ../shared/nets/resco
#: or $OCBF_RESCO_DIR, never copied into the project; tests that need them skip without.
RESCO = _resco()
needs_maps = pytest.mark.skipif(
    RESCO is None, reason="the RESCO maps are absent: set OCBF_RESCO_DIR to the folder holding "
    "cologne3/, cologne8/, ingolstadt7/, ingolstadt21/ (../shared/nets/resco)")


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
def junctions(tmp_path_factory: pytest.TempPathFactory) -> dict:
    """Every junction of ``scenario.junctions.BUILDERS``, built once with SUMO's tools."""
    from ocbf_traffic.scenario.junctions import BUILDERS, build

    root = tmp_path_factory.mktemp("junctions")
    return {n: build(n, root) for n in BUILDERS}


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
