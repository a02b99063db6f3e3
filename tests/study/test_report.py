"""The summary table printed after a run, and the numbers in every table: no negative zero."""

from __future__ import annotations

import pytest

from ocbf_traffic.study.report import number, print_summary


@pytest.mark.parametrize("fmt, value, text", [
    ("{:.2f}", -0.0, "0.00"), ("{:.2f}", -0.004, "0.00"), ("{:.3f}", -0.0004, "0.000"),
    ("{:.0f}", -0.4, "0"), ("{:.4%}", -1e-9, "0.0000%"), ("{:.4g}", -0.0, "0"),
    ("{:.2f}", -0.005001, "-0.01"), ("{:.2f}", -10.4, "-10.40"), ("{:.4g}", -1e-20, "-1e-20"),
    ("{:.2f}", float("-inf"), "-inf"), ("{}", -3, "-3"), ("{}", "merging", "merging"),
])
def test_a_negative_zero_prints_as_zero(fmt: str, value: object, text: str) -> None:
    assert number(fmt, value) == text


def test_the_run_summary_prints_no_negative_zero(capsys: pytest.CaptureFixture[str]) -> None:
    print_summary({"scenario": "merging", "mean_delay_s": 1.61, "mean_entry_delay_s": -1e-12,
                   "min_rear_end_margin_m": -0.0})
    out = capsys.readouterr().out
    assert "-0.0" not in out
    assert "0.00" in out and "1.61" in out and "0.000" in out
