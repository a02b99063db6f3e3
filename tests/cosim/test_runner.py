"""The step loop (cosim.runner.run): the garbage collector around a run, a run without
traffic."""

from __future__ import annotations

import pytest

from ocbf_traffic.cosim.runner import run
from ocbf_traffic.scenario.config import load_scenario


@pytest.mark.slow
@pytest.mark.parametrize("enabled", [True, False])
def test_the_collector_is_off_while_a_run_sets_up_and_as_it_was_after(enabled, tmp_path):
    """The run's set-up runs without Python's cyclic collector (its full collections walked
    every object of numba, pandas and the tables: ~0.1 s a run); its step loop with it as
    the caller had it and what the set-up made frozen (``gc.freeze``); after the run the
    collector is as it was and nothing stays frozen, also after a failed run."""
    import gc

    seen = []
    was = gc.isenabled()
    (gc.enable if enabled else gc.disable)()
    try:
        sc = load_scenario("merging", controller="sumo", duration=20.0, seed=1)
        run(sc, tmp_path / "ok",
            on_step=lambda sim: seen.append((gc.isenabled(), gc.get_freeze_count())))
        assert gc.isenabled() is enabled and gc.get_freeze_count() == 0
        assert seen and all(on is enabled and frozen > 10_000 for on, frozen in seen), seen[:3]

        def fail(sim):
            raise RuntimeError("a failing step")

        with pytest.raises(RuntimeError, match="a failing step"):
            run(sc, tmp_path / "bad", on_step=fail)
        assert gc.isenabled() is enabled and gc.get_freeze_count() == 0
        gc.freeze()  # a caller's own frozen objects stay frozen through a run
        try:
            mine = gc.get_freeze_count()
            run(sc, tmp_path / "frozen")
            # still frozen (unfrozen: 0); a few of them are freed by their refcount meanwhile
            assert gc.get_freeze_count() > 0.99 * mine and gc.isenabled() is enabled
        finally:
            gc.unfreeze()
    finally:
        (gc.enable if was else gc.disable)()


@pytest.mark.parametrize("controller", ["ocbf", "sumo"])
@pytest.mark.parametrize("overrides, duration", [(["demand.scale=0"], 30.0), ([], 3.0)])
def test_a_run_without_traffic_completes_with_empty_outputs(controller, overrides, duration,
                                                          tmp_path):
    """No vehicle at all (no demand, or a run shorter than the first departure): the run
    completes and writes its files, empty (it crashed in the step loop's first compiled
    call before: the session gave no vehicle codes for an empty demand)."""
    from ocbf_traffic.study.results import read_run

    sc = load_scenario("merging", overrides, controller=controller, duration=duration, seed=1)
    summary = run(sc, tmp_path / "o")
    assert summary["vehicles_entered"] == 0 and summary["vehicle_steps"] == 0
    r = read_run(tmp_path / "o")
    assert len(r.steps) == 0 and len(r.vehicles) == 0 and len(r.collisions) == 0
    assert r.meta["status"] == "completed" and r.meta["timings"]["steps"] == duration * 10
