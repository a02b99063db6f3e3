"""Performance work must not change results: the vectorised kernels against their loops."""

from __future__ import annotations

import numpy as np
import pytest

from ocbf_traffic.geometry import load_geometry
from ocbf_traffic.traffic import PathTable, rear_end_leaders, rear_end_leaders_loop

SCENARIOS = {"merging": (384.64, 50.0), "intersection": (300.0, 50.0),
             "roundabout": (250.0, 50.0)}


@pytest.fixture(scope="module", params=sorted(SCENARIOS))
def table(request) -> PathTable:
    cz, exit_m = SCENARIOS[request.param]
    return PathTable.from_geometry(load_geometry(request.param, cz, exit_m))


def _random_state(table: PathTable, rng: np.random.Generator, n: int):
    """Vehicles on random paths and lanes of their path; some off path, some tied."""
    n_lanes = table.offsets.shape[1] - 1
    path = rng.integers(0, len(table.names), n)
    lane = np.empty(n, dtype=np.int64)
    for i, p in enumerate(path):
        on = np.flatnonzero(np.isfinite(table.offsets[p, :n_lanes]))
        lane[i] = rng.choice(on) if rng.random() > 0.05 else rng.integers(0, n_lanes + 1)
    lane_pos = rng.uniform(0.0, 120.0, n)
    if n > 4:  # exact ties in position
        lane_pos[1], lane[1], path[1] = lane_pos[0], lane[0], path[0]
        lane_pos[3] = lane_pos[2]
    x = table.offsets[path, lane] + lane_pos
    return path, lane, lane_pos, x


@pytest.mark.parametrize("n", [0, 1, 2, 7, 40, 150])
def test_rear_end_leaders_match_the_loop(table: PathTable, n: int):
    rng = np.random.default_rng(n)
    for _ in range(20):
        path, lane, lane_pos, x = _random_state(table, rng, n)
        followers = np.flatnonzero(np.isfinite(x) & (rng.random(n) < 0.8))
        got = rear_end_leaders(table, path, lane, lane_pos, x, followers)
        want = rear_end_leaders_loop(table, path, lane, lane_pos, x, followers)
        np.testing.assert_array_equal(got[0], want[0])
        np.testing.assert_array_equal(got[1], want[1])
