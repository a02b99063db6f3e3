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
