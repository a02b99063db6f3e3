"""The command line as a user meets it: listings, and bad input refused in one line."""

from __future__ import annotations

import pytest

from tests.conftest import cli


def test_scenarios_lists_each_with_a_description():
    r = cli("scenarios")
    assert r.returncode == 0
    lines = r.stdout.strip().splitlines()
    names = [ln.split()[0] for ln in lines]
    assert {"merging", "roundabout", "intersection"} <= set(names)
    assert all(len(ln.split()) > 3 for ln in lines)


def _slow(*values):
    """A case that only ``make test`` runs: each is a fresh CLI process (about 1 s of imports),
    and the fast run keeps two kinds (an unknown scenario, a junction the net lacks); the
    values themselves are checked in-process by tests/scenario/test_config.py."""
    return pytest.param(*values, marks=pytest.mark.slow)


@pytest.mark.parametrize("args, fragment", [
    (["run", "nowhere"], "unknown scenario 'nowhere'"),
    _slow(["run", "merging", "--set", "ocbf.bogus=1"], "unknown key 'ocbf.bogus'"),
    _slow(["run", "merging", "--set", "ocbf.alpha=1.5"], "ocbf.alpha = 1.5 is not allowed"),
    _slow(["run", "merging", "--duration", "-10"], "duration = -10.0 is not allowed"),
    _slow(["run", "merging", "--set", "noequals"], "expected KEY=VALUE"),
    _slow(["run", "merging", "--set", "ocbf.phi=fast"], "ocbf.phi = 'fast' is not allowed"),
    _slow(["run", "merging", "--set", "ocbf.phi=-0.5"], "expected a number in [0, 10]"),
    _slow(["run", "merging", "--set", "ocbf.delta=-1"], "ocbf.delta = -1 is not allowed"),
    _slow(["run", "merging", "--set", "ocbf.alpha=-0.1"], "expected a number in [0, 1)"),
    _slow(["run", "merging", "--set", "vehicle.u_min=0"], "vehicle.u_min = 0 is not allowed"),
    _slow(["run", "merging", "--set", "vehicle.u_max=-1"], "vehicle.u_max = -1 is not allowed"),
    _slow(["run", "merging", "--set", "vehicle.v_max=0"], "vehicle.v_max = 0 is not allowed"),
    _slow(["run", "merging", "--set", "dt=0"], "dt = 0 is not allowed"),
    _slow(["run", "merging", "--set", "demand.flows.main_out=-5"], "demand.flows.main_out = -5"),
    _slow(["run", "merging", "--set", "demand.flows.main_out=100000"],
          "expected a number in [0, 3600]"),
    _slow(["run", "merging", "--set", "demand.flows.nowhere=100", "--duration", "1"],
          "demand.flows.nowhere names no path"),
    _slow(["run", "merging", "--set", "demand.scale=-2"], "demand.scale = -2 is not allowed"),
    _slow(["run", "merging", "--set", "ocbf.scale_delta=maybe"], "expected true or false"),
    (["run", "merging", "--controller", "sumo", "--set", "cz.junctions=nope",
      "--duration", "1"], "junction 'nope' is not in network 'merging'; junctions with "
     "conflicts: M"),
    _slow(["run", "merging", "--controller", "sumo", "--set", "cz.junctions=main_start",
           "--duration", "1"], "no conflicting vehicle movements there"),
    _slow(["run", "merging", "--controller", "sumo", "--set", "cz.length_m=0.5",
           "--duration", "1"], "leaves approach 'main_0' only 0.50 m"),
])
def test_bad_input_one_line_exit_2(args, fragment, tmp_path):
    r = cli(*args, "--out", str(tmp_path / "o"))
    assert r.returncode == 2, r.stderr
    assert fragment in r.stderr
    assert "Traceback" not in r.stderr and len(r.stderr.strip().splitlines()) == 1


@pytest.mark.slow
def test_malformed_toml_and_missing_network(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("network = 'merging'\nduration = = 3\n")
    r = cli("run", str(bad), "--out", str(tmp_path / "o1"))
    assert r.returncode == 2 and "malformed TOML" in r.stderr and "Traceback" not in r.stderr
    missing = tmp_path / "missing.toml"
    missing.write_text("network = 'merging'\n")
    r = cli("run", str(missing), "--controller", "sumo", "--duration", "1",
            "--set", f"network='{tmp_path}/nothere.net.xml'", "--out", str(tmp_path / "o2"))
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert "nothere.net.xml" in r.stderr
    corrupt = tmp_path / "corrupt.net.xml"
    corrupt.write_text("<net><edge id='x'")
    r = cli("run", str(missing), "--controller", "sumo", "--duration", "1",
            "--set", f"network='{corrupt}'", "--out", str(tmp_path / "o3"))
    assert r.returncode == 2 and "corrupt.net.xml" in r.stderr and "Traceback" not in r.stderr


@pytest.mark.slow
def test_a_command_imports_only_its_own_modules():
    """`run` parses its command line without importing what the other commands need
    (matplotlib for animate, scipy.integrate for acc: ~0.7 s of every run's start-up),
    and every command still has its own options and help."""
    import subprocess
    import sys

    from tests.conftest import ROOT

    code = """
import sys
from ocbf_traffic.cli import COMMANDS, build_parser
args = build_parser("run").parse_args(["run", "merging", "--duration", "5"])
print("RUN", args.scenario, args.duration, args.func.__name__)
print("HEAVY", sorted(m for m in ("matplotlib", "scipy.integrate", "dask") if m in sys.modules))
sub = build_parser()._subparsers._group_actions[0].choices
print("NAMES", [n for n, _, _ in COMMANDS] == list(sub))
"""
    r = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0, r.stderr
    assert "RUN merging 5.0 _cmd_run" in r.stdout and "HEAVY []" in r.stdout, r.stdout
    assert "NAMES True" in r.stdout, r.stdout
    for name, option in (("animate", "--start"), ("acc", "--cbf"), ("bench", "--quick"),
                         ("sweep", "--executor"), ("compare", "--seeds"),
                         ("inspect", "--cz-length")):
        h = cli(name, "--help")
        assert h.returncode == 0 and f"usage: ocbf-traffic {name}" in h.stdout, h.stderr
        assert f"  {option}" in h.stdout, h.stdout
    top = cli("--help")
    assert top.returncode == 0 and all(n in top.stdout for n in ("run", "animate", "bench"))
    bad = cli("run", "merging", "--fps", "3")  # another command's option: refused
    assert bad.returncode == 2 and "--fps" in bad.stderr


@pytest.mark.slow
def test_gui_options_are_checked():
    r = cli("run", "merging", "--gui-screenshot", "x.png", "--duration", "5")
    assert r.returncode == 2 and "needs --gui" in r.stderr
    for cmd in (["compare", "merging"], ["sweep", "scenarios/sweeps/demand-merging.toml"]):
        r = cli(*cmd, "--gui")
        assert r.returncode == 2 and "run SCENARIO --gui" in r.stderr, r.stderr
        assert "Traceback" not in r.stderr
