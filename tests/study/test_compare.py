"""compare: seeds and overrides refused in one line, Student-t intervals, the side-by-side
table's cells. The runs (both arms on identical traffic, the table, plots, report):
tests/e2e/test_compare.py."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from ocbf_traffic.study.report import mean_ci
from tests.conftest import cli


# each a fresh CLI process (about 1 s of imports): slow; parse_seeds is checked on all of
# them in-process (tests/study/test_sweep.py)
@pytest.mark.slow
@pytest.mark.parametrize("seeds", ["3-1", "a", "1,,2", "1.5", "-3"])
def test_bad_seed_specs_are_one_line_errors(seeds: str, tmp_path: Path) -> None:
    r = cli("compare", "merging", "--seeds", seeds, "--out", str(tmp_path), timeout=60)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "--seeds" in lines[0], r.stderr


def test_bad_override_is_a_user_error(tmp_path: Path) -> None:
    r = cli("compare", "merging", "--seeds", "1", "--set", "ocbf.phi=-2", "--out",
            str(tmp_path), timeout=60)
    assert r.returncode == 2 and "ocbf.phi = -2" in r.stderr
    assert not (tmp_path / "runs").exists()


def test_student_t() -> None:
    # 95 % half-widths of two samples against the t table (t_0.975 for 1, 2, 4, 9, 30 df)
    for df, q in [(1, 12.7062), (2, 4.3027), (4, 2.7764), (9, 2.2622), (30, 2.0423)]:
        x = np.arange(df + 1.0)
        m, lo, hi, n = mean_ci(x)
        assert hi - m == pytest.approx(q * x.std(ddof=1) / np.sqrt(n), rel=1e-4)
    m, lo, hi, n = mean_ci([1.0, 2.0, 3.0, np.nan])
    assert (m, n) == (2.0, 3)
    assert hi - m == pytest.approx(4.3027 * 1.0 / np.sqrt(3), abs=1e-3)
    assert np.isnan(mean_ci([5.0])[1]) and mean_ci([])[3] == 0


def _runs(seeds: list[int], **metrics: list[float]) -> pd.DataFrame:
    """A runs frame as run_compare builds it: both arms per seed, the given metrics (the
    OCBF arm's values, then the SUMO arm's, seed by seed)."""
    rows = [{"controller": arm, "seed": s, "status": "completed"} for s in seeds
            for arm in ("ocbf", "sumo")]
    for key, values in metrics.items():
        for row, v in zip(rows, values, strict=True):
            row[key] = v
    return pd.DataFrame(rows)


def test_one_seed_table_has_its_values_whole_counts_and_no_negative_zero() -> None:
    from ocbf_traffic.study.compare import comparison_frame, metric_header, table_rows

    comp = comparison_frame(_runs([1], mean_delay_s=[-0.001, 7.86],
                                  min_rear_end_margin_m=[-0.0, -10.4331],
                                  collisions=[0.0, 3.0]))
    assert metric_header(comp) == "metric"  # one seed: no interval
    rows = {label: (o, s) for label, o, s in table_rows(comp)}
    assert rows["completed seeds"] == ("1", "1")
    assert rows["mean delay vs free flow (s)"] == ("0.00", "7.86")  # not -0.00
    assert rows["min rear-end margin (m)"] == ("0.000", "-10.433")
    assert rows["collisions (SUMO, everywhere)"] == ("0", "3")
    assert rows["mean fuel (mg)"] == ("–", "–")  # not in the runs


def test_several_seeds_table_has_means_and_intervals() -> None:
    from ocbf_traffic.study.compare import comparison_frame, metric_header, table_rows

    comp = comparison_frame(_runs([1, 2], mean_delay_s=[1.0, 7.0, 3.0, 9.0],
                                  collisions=[0.0, 1.0, 1.0, 2.0]))
    assert metric_header(comp) == "metric (mean [95 % CI])"
    rows = {label: (o, s) for label, o, s in table_rows(comp)}
    half = 12.7062 * np.std([1.0, 3.0], ddof=1) / np.sqrt(2)
    assert rows["mean delay vs free flow (s)"][0] == f"2.00 [{2 - half:.2f}, {2 + half:.2f}]"
    assert rows["collisions (SUMO, everywhere)"][0].startswith("0.5 [")  # a mean of counts
