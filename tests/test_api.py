"""The package's face: the Python API names, the README's example (run as it is), diff_runs
and the ``diff`` command."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys

import pandas as pd
import pytest

import ocbf_traffic as ot
from tests.conftest import ROOT


def test_every_public_name_resolves_and_is_listed():
    from ocbf_traffic import _API

    assert set(ot.__all__) == {"__version__", *_API}
    for name in ot.__all__:
        assert getattr(ot, name) is not None, name
    assert ot.run.__doc__ and ot.load_scenario.__doc__ and ot.read_run.__doc__
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        _ = ot.nope


def test_importing_the_package_is_cheap():
    """``import ocbf_traffic`` loads neither numba nor pandas (the CLI's --help stays fast)."""
    code = "import sys, ocbf_traffic; print(sorted({'numba', 'pandas'} & set(sys.modules)))"
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True,
                         text=True, check=True).stdout
    assert out.strip() == "[]"


def test_overrides_as_a_mapping_equal_the_set_strings():
    a = ot.load_scenario("roundabout", {"demand.scale": 1.5, "ocbf.phi": 1.2}, seed=4)
    b = ot.load_scenario("roundabout", ["demand.scale=1.5", "ocbf.phi=1.2"], seed=4)
    assert a == b and a.ocbf.phi == 1.2 and a.seed == 4
    with pytest.raises(ot.UserError, match="ocbf.nope"):
        ot.load_scenario("roundabout", {"ocbf.nope": 1})


def _readme_example() -> str:
    text = (ROOT / "README.md").read_text()
    start = text.index("## Python API")
    section = text[start:text.index("\n## ", start)]  # up to the next section
    blocks = re.findall(r"```python\n(.*?)```", section, re.S)
    assert len(blocks) == 1
    return blocks[0]


@pytest.mark.slow
def test_the_readme_example_runs(tmp_path):
    """The README's Python API example, executed unchanged in a scratch folder."""
    proc = subprocess.run([sys.executable, "-c", _readme_example()], cwd=tmp_path,
                          capture_output=True, text=True, timeout=600,
                          env=dict(os.environ, PYTHONPATH=str(ROOT)))
    assert proc.returncode == 0, proc.stderr[-3000:]
    res = ot.read_run(tmp_path / "results" / "api-merging")
    assert res.summary["seed"] == 2 and res.config["demand"]["scale"] == 1.5
    assert len(res.steps) > 1000 and res.vehicles["travel_time_s"].notna().any()
    comp = pd.read_parquet(tmp_path / "results" / "api-compare" / "comparison.parquet")
    assert set(comp.loc[comp["row"] == "run", "seed"]) == {1, 2}
    assert "mean_travel_time_s" in proc.stdout or "ocbf" in proc.stdout


@pytest.mark.slow
def test_diff_runs_finds_a_changed_value_and_the_command_exits_1(tmp_path):
    sc = ot.load_scenario("merging", duration=20.0, seed=3)
    ot.run(sc, tmp_path / "a")
    shutil.copytree(tmp_path / "a", tmp_path / "b")
    assert ot.diff_runs(tmp_path / "a", tmp_path / "b").empty
    steps = pd.read_parquet(tmp_path / "b" / "steps.parquet")
    steps.loc[7, "speed_mps"] += 1e-9
    steps.to_parquet(tmp_path / "b" / "steps.parquet", index=False)
    d = ot.diff_runs(tmp_path / "a", tmp_path / "b")
    assert list(d["column"]) == ["speed_mps"] and d["differing"].iloc[0] == 1
    assert d["max_abs"].iloc[0] == pytest.approx(1e-9, rel=1e-3)
    assert ot.diff_runs(tmp_path / "a", tmp_path / "b", atol=1e-8).empty

    def cli(*args):
        return subprocess.run([sys.executable, "-m", "ocbf_traffic.cli", "diff", *args],
                              cwd=ROOT, capture_output=True, text=True)

    same, differ = cli(str(tmp_path / "a"), str(tmp_path / "a")), cli(str(tmp_path / "a"),
                                                                     str(tmp_path / "b"))
    assert same.returncode == 0 and "same results to the last bit" in same.stdout
    assert differ.returncode == 1 and "speed_mps" in differ.stdout
    missing = cli(str(tmp_path / "a"), str(tmp_path / "nope"))
    assert missing.returncode == 2 and "does not exist" in missing.stderr
    assert "Traceback" not in missing.stderr
