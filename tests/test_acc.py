"""The book's ACC case study (Sect. 4.3): feasibility with and without constraint (4.35)."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from ocbf_traffic.cases import acc
from ocbf_traffic.control.feasibility import acc_speed_bound, penalty_method
from ocbf_traffic.errors import UserError

#: Rerun by `make test` with numpy's SIMD dispatch reduced (see the Makefile).
pytestmark = pytest.mark.numerics

P = acc.AccParams()


@pytest.mark.parametrize("p1,p2", [(1.0, 1.0), (0.5, 1.0), (2.0, 2.0), (1.0, 2.0), (4.0, 4.0),
                                   (0.25, 4.0)])
def test_with_feasibility_constraint_always_feasible_and_safe(p1: float, p2: float) -> None:
    df = acc.run_acc(p1, p2, feasibility_constraint=True, duration=30.0)
    assert df["feasible"].all()
    assert df["b_m"].min() >= 0.0
    # the speed respects the bound (4.35), up to the inter-sampling effect
    assert df["v_mps"].max() <= acc_speed_bound(P.v_p, P.c_d, P.g, p1, p2) + 1e-3


def test_without_feasibility_constraint_some_gains_infeasible() -> None:
    counts = {}
    for p1, p2 in [(2.0, 2.0), (1.0, 2.0), (4.0, 4.0)]:
        df = acc.run_acc(p1, p2, feasibility_constraint=False, duration=30.0)
        counts[(p1, p2)] = int((~df["feasible"]).sum())
        assert counts[(p1, p2)] > 0
        # and the same gains with the constraint are all feasible
        assert acc.run_acc(p1, p2, True, 30.0)["feasible"].all()
    # the fallback (full braking) cannot keep the distance: the constraint is violated
    df = acc.run_acc(2.0, 2.0, feasibility_constraint=False, duration=30.0)
    assert df["b_m"].min() < 0.0
    assert np.allclose(df.loc[~df["feasible"], "u_N"], -P.c_d * P.M * P.g)


def test_p1_p2_one_capped_below_bound_p1_half_reaches_vd() -> None:
    capped = acc.run_acc(1.0, 1.0, True, 30.0)
    bound = acc_speed_bound(P.v_p, P.c_d, P.g, 1.0, 1.0)
    assert bound == pytest.approx(21.74, abs=5e-3)
    assert capped["v_mps"].max() <= 21.74
    assert capped["v_mps"].max() > bound - 0.05  # it rides the bound: v_d is out of reach
    free = acc.run_acc(0.5, 1.0, True, 30.0)
    assert acc_speed_bound(P.v_p, P.c_d, P.g, 0.5, 1.0) > P.v_d  # 25.66 m/s
    # reaches v_d up to the slow tail of the relaxed CLF (see the module report)
    assert free["v_mps"].max() >= P.v_d - 0.1
    assert free["v_mps"].max() > 21.74 + 2.0
    # both end up following the leader at v_p with z - l0 >= 0
    for df in (capped, free):
        assert df["v_mps"].iloc[-1] == pytest.approx(P.v_p, abs=0.05)


def test_penalty_method_finds_feasible_gains() -> None:
    def feasible(p: list[float]) -> bool:
        return bool(acc.run_acc(p[0], p[1], False, 30.0)["feasible"].all())

    def initial_ok(p: list[float]) -> bool:  # x(0) in C_1 and C_2
        return P.z0 - P.l0 >= 0 and (P.v_p - P.v0) + p[0] * (P.z0 - P.l0) >= 0

    found = penalty_method(feasible, initial_ok, [4.0, 4.0])
    assert found is not None and found[0] < 4.0
    df = acc.run_acc(found[0], found[1], False, 30.0)
    assert df["feasible"].all() and df["b_m"].min() >= 0


def test_cli_writes_parquet_and_prints(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    parser = argparse.ArgumentParser()
    acc.add_arguments(parser)
    args = parser.parse_args(["--p1", "2", "--p2", "2", "--no-feasibility-constraint",
                              "--duration", "20", "--out", str(tmp_path / "o")])
    assert acc.run_cli(args) == 0
    df = pd.read_parquet(tmp_path / "o" / "acc.parquet")
    assert list(df.columns) == ["t_s", "z_m", "v_mps", "u_N", "b_m", "feasible"]
    assert df["feasible"].dtype == bool and len(df) == 201
    out = capsys.readouterr().out
    n_inf = int((~df["feasible"]).sum())
    assert n_inf > 0 and f"infeasible QPs:   {n_inf} of 201" in out
    assert f"{df['b_m'].min():.6f} m" in out
    assert not list((tmp_path / "o").glob("*.tmp"))
    defaults = parser.parse_args([])
    assert defaults.feasibility_constraint is True and defaults.duration == 30.0
    assert defaults.out == Path("results/acc")


@pytest.mark.parametrize("kw,name", [({"p1": 0.0}, "p1"), ({"p2": -1.0}, "p2"),
                                     ({"p1": float("nan")}, "p1"), ({"duration": 0.0}, "duration")])
def test_bad_input_is_user_error(kw: dict, name: str) -> None:
    with pytest.raises(UserError, match=rf"^{name} = .* allowed"):
        acc.run_acc(**kw)


def test_cli_exit_code_2(capsys: pytest.CaptureFixture[str]) -> None:
    cli = pytest.importorskip("ocbf_traffic.cli")
    assert cli.main(["acc", "--p1", "-1"]) == 2
    assert "p1 = -1.0" in capsys.readouterr().err
