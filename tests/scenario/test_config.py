"""Scenario configuration: loading, --set overrides and rejection of bad values."""

from __future__ import annotations

import dataclasses

import pytest

from ocbf_traffic.errors import UserError
from ocbf_traffic.scenario.config import describe_keys, list_scenarios, load_scenario


def test_shipped_scenarios_load():
    names = {p.stem for p in list_scenarios()}
    assert {"merging", "roundabout", "intersection"} <= names
    for n in ("merging", "roundabout", "intersection"):
        sc = load_scenario(n)
        assert sc.network == n and sc.dt == 0.1 and sc.demand.flows


def test_set_overrides_any_key_and_cli_options():
    sc = load_scenario("merging", ["ocbf.phi=1.2", "demand.scale=2", "demand.flows.ramp_out=50",
                                   "ocbf.scale_delta=false"], seed=7, duration=30.0)
    assert sc.ocbf.phi == 1.2 and sc.demand.scale == 2.0 and sc.seed == 7
    assert sc.demand.flows["ramp_out"] == 50.0 and sc.demand.flows["main_out"] == 400.0
    assert sc.ocbf.scale_delta is False and sc.duration == 30.0
    with pytest.raises(dataclasses.FrozenInstanceError):
        sc.ocbf.phi = 3.0  # type: ignore[misc]


@pytest.mark.parametrize("override, fragment", [
    ("ocbf.phi=-1", "ocbf.phi = -1 is not allowed; expected a number in [0, 10]"),
    ("ocbf.delta=-0.5", "ocbf.delta = -0.5"),
    ("ocbf.alpha=1", "ocbf.alpha = 1 is not allowed; expected a number in [0, 1)"),
    ("vehicle.u_min=0.5", "vehicle.u_min = 0.5"),
    ("vehicle.u_max=0", "vehicle.u_max = 0"),
    ("vehicle.v_max=0", "vehicle.v_max = 0"),
    ("dt=0", "dt = 0"),
    ("duration=-5", "duration = -5"),
    ("demand.scale=-1", "demand.scale = -1"),
    ("demand.flows.main_out=1e9", "demand.flows.main_out = 1000000000.0"),
    ("ocbf.phi=abc", "ocbf.phi = 'abc'"),
    ("controller=mpc", "controller = 'mpc' is not allowed; expected one of ocbf, sumo"),
    ("ocbf.bogus=1", "unknown key 'ocbf.bogus'"),
    ("bogus=1", "unknown key 'bogus'"),
    ("seed=1.5", "seed = 1.5"),
])
def test_bad_values_name_key_value_and_range(override, fragment):
    with pytest.raises(UserError) as err:
        load_scenario("merging", [override])
    msg = str(err.value)
    assert fragment in msg and "\n" not in msg
    assert "merging.toml" in msg  # where it came from


def test_malformed_and_unknown_files(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("network = 'merging'\n[ocbf\nphi = 1\n")
    with pytest.raises(UserError, match="malformed TOML"):
        load_scenario(str(bad))
    with pytest.raises(UserError, match="unknown scenario 'nowhere'"):
        load_scenario("nowhere")
    inconsistent = tmp_path / "inc.toml"
    inconsistent.write_text("network = 'merging'\n[demand]\nspeed_min_mps = 15.0\n"
                            "speed_max_mps = 12.0\n")
    with pytest.raises(UserError, match="speed_min_mps = 15 must not exceed"):
        load_scenario(str(inconsistent))


def test_every_key_is_documented_with_a_source():
    rows = describe_keys()
    keys = {r[0] for r in rows}
    assert {"ocbf.phi", "vehicle.v_max", "demand.scale", "cz.length_m", "dt"} <= keys
    for key, _default, _allowed, doc, source in rows:
        assert doc and source, key


def test_junction_ids_that_read_as_numbers_are_ids():
    """OpenStreetMap's junction ids are digits: ``--set cz.junctions=243749571`` (TOML reads
    a whole number) and ``[243749571, "J2"]`` in a file are those ids, as strings; a
    fraction or a bool is not an id."""
    sc = load_scenario("merging", ["cz.junctions=243749571"])
    assert sc.cz.junctions == ("243749571",)
    sc = load_scenario("merging", {"cz.junctions": [243749571, "J2"]})
    assert sc.cz.junctions == ("243749571", "J2")
    assert load_scenario("merging", ["cz.junctions=signalised"]).cz.junctions == ("signalised",)
    for bad in ("1.5", "true"):
        with pytest.raises(UserError, match="expected a list of strings"):
            load_scenario("merging", [f"cz.junctions={bad}"])


def test_a_zone_of_its_own_length_from_toml_and_set():
    """Per junction lengths are tables of junction = m, in a file or by ``--set``; their
    values are checked like cz.length_m's."""
    sc = load_scenario("merging", ["cz.junction_length_m.243749571=250",
                                   "cz.junction_exit_length_m.J2=20"])
    assert dict(sc.cz.junction_length_m) == {"243749571": 250.0}
    assert dict(sc.cz.junction_exit_length_m) == {"J2": 20.0}
    with pytest.raises(UserError, match=r"cz.junction_length_m.J = -5"):
        load_scenario("merging", ["cz.junction_length_m.J=-5"])
    with pytest.raises(UserError, match="must be a table of junction = m"):
        load_scenario("merging", ["cz.junction_length_m=5"])
