"""The book's ACC case study (Sect. 4.3): feasibility with and without constraint (4.35); the
PACBF of Example 6.2 (Sect. 6.2) under a braking bound that drops over time."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from ocbf_traffic.cases import acc
from ocbf_traffic.control.adaptive import Profile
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


@pytest.mark.slow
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
    assert list(df.columns) == ["t_s", "z_m", "v_mps", "u_N", "b_m", "feasible", "p1_t", "p2_t",
                                "nu1", "c_d", "u_min_N"]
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


# --- PACBF (Sect. 6.2, Example 6.2) with a time-varying braking bound (6.17) ----------------

#: The issue's case: c_d drops from 0.4 to 0.25 between 12 and 13 s.
DROP = Profile.parse("12:0.4,13:0.25", "--cd-profile", lo=0.0, hi=1.0)


def test_hocbf_columns_hold_the_constants_and_the_bound_in_force() -> None:
    df = acc.run_acc(1.0, 1.0, False, 20.0, cd_profile=DROP)
    assert (df["p1_t"] == 1.0).all() and (df["p2_t"] == 1.0).all() and (df["nu1"] == 0).all()
    np.testing.assert_allclose(df["c_d"], DROP(df["t_s"].to_numpy()))
    np.testing.assert_allclose(df["u_min_N"], -df["c_d"] * P.M * P.g)
    assert df["c_d"].iloc[0] == 0.4 and df["c_d"].iloc[-1] == 0.25
    # the fallback is full braking under the bound in force at that instant
    bad = ~df["feasible"]
    assert bad.any()
    np.testing.assert_allclose(df.loc[bad, "u_N"], df.loc[bad, "u_min_N"], rtol=1e-12)
    # and no control ever goes below the bound in force
    assert (df["u_N"] >= df["u_min_N"] - 1e-6).all()


def test_done_when_hocbf_infeasible_pacbf_feasible_and_safe() -> None:
    """Issue 17: Table 4.1, p1 = p2 = 1, c_d 0.4 -> 0.25 between 12 and 13 s."""
    hocbf = {fc: acc.run_acc(1.0, 1.0, fc, 30.0, cd_profile=DROP) for fc in (False, True)}
    for fc, df in hocbf.items():  # (4.35) computed for the Table 4.1 c_d = 0.4
        assert (~df["feasible"]).sum() > 0, f"feasibility constraint {fc}"
    pac = acc.run_acc(1.0, 1.0, False, 30.0, cbf="pacbf", cd_profile=DROP)
    assert pac["feasible"].all()
    assert (pac["b_m"] >= 0.0).all()
    assert (pac["u_N"] >= pac["u_min_N"] - 1e-6).all()
    # it got there by adapting p1: up while braking, and back towards p1* = 1 afterwards
    assert pac["p1_t"].min() >= 0.0 and pac["p1_t"].max() > 1.05
    assert pac["p1_t"].iloc[-1] < pac["p1_t"].max() - 0.03
    assert (pac["p2_t"] == 1.0).all()
    # p1' = nu1 (the auxiliary dynamics, integrated exactly)
    np.testing.assert_allclose(np.diff(pac["p1_t"]), pac["nu1"].iloc[:-1] * P.dt, atol=1e-12)
    # before the PACBF row gets active the controllers agree (nu1 = 0, p1 = p1*)
    early = pac["t_s"] < 5.0
    assert (pac.loc[early, "nu1"].abs() < 1e-7).all()
    np.testing.assert_allclose(pac.loc[early, "u_N"], hocbf[False].loc[early, "u_N"], rtol=1e-6,
                               atol=1e-3)


def test_pacbf_weights_matter() -> None:
    """A cheap nu1 (w_nu = 1e4) with a weak p1-CLF relaxes the constraint through nu1 b
    while b is large: the ego brakes too late (design §11); the defaults do not."""
    cheap = acc.run_acc(1.0, 1.0, False, 30.0, cbf="pacbf", cd_profile=DROP,
                        pacbf=acc.AccPacbf(w_nu=1e4, w_p=1e3))
    assert (~cheap["feasible"]).sum() > 0 and cheap["b_m"].min() < -0.5


def test_pacbf_cannot_save_a_too_late_start_a_smaller_p1_star_does() -> None:
    """c_d 0.4 -> 0.15 at 10-11 s: with p1 = 1 the braking starts too late for any variant;
    with p1(0) = p1* = 0.3 the PACBF has no infeasible QP and keeps z >= l0."""
    drop = Profile.parse("10:0.4,11:0.15", "--cd-profile")
    late = acc.run_acc(1.0, 1.0, False, 30.0, cbf="pacbf", cd_profile=drop)
    assert (~late["feasible"]).sum() > 0 and late["b_m"].min() < -10.0
    early = acc.run_acc(0.3, 1.0, False, 30.0, cbf="pacbf", cd_profile=drop)
    assert early["feasible"].all() and (early["b_m"] >= 0.0).all()


def test_pacbf_with_adaptive_p2_stays_feasible() -> None:
    """p2 as the book's undifferentiated penalty: a decision variable in [0, p_max]."""
    df = acc.run_acc(1.0, 1.0, False, 30.0, cbf="pacbf", cd_profile=DROP,
                     pacbf=acc.AccPacbf(adapt_p2=True))
    assert df["feasible"].all() and (df["b_m"] >= 0.0).all()
    assert df["p2_t"].max() > 1.01 and df["p2_t"].min() >= 0.0


def test_pacbf_without_a_drop_tracks_like_the_hocbf() -> None:
    """Constant c_d = 0.4: nothing to adapt to; p1 stays near p1* and the run is safe."""
    df = acc.run_acc(1.0, 1.0, False, 30.0, cbf="pacbf")
    assert df["feasible"].all() and (df["b_m"] >= 0.0).all()
    assert df["p1_t"].max() < 1.1
    assert df["v_mps"].iloc[-1] == pytest.approx(P.v_p, abs=0.05)


@pytest.mark.slow
def test_cli_pacbf_writes_parquet_and_figure(tmp_path: Path,
                                             capsys: pytest.CaptureFixture[str]) -> None:
    cli = pytest.importorskip("ocbf_traffic.cli")
    out = tmp_path / "o"
    assert cli.main(["acc", "--cbf", "pacbf", "--cd-profile", "12:0.4,13:0.25", "--w-nu",
                     "1e6", "--duration", "20", "--plot", "--out", str(out)]) == 0
    df = pd.read_parquet(out / "acc.parquet")
    assert list(df.columns) == acc.COLUMNS and len(df) == 201
    assert df["feasible"].all() and df["nu1"].abs().max() > 0
    assert df["c_d"].iloc[-1] == 0.25
    text = capsys.readouterr().out
    assert "infeasible QPs:   0 of 201" in text and f"{df['b_m'].min():.6f} m" in text
    assert f"max p1:           {df['p1_t'].max():.3f}" in text
    assert "c_d(t):           12:0.4,13:0.25" in text
    png = out / "acc.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 20_000


@pytest.mark.parametrize("argv,msg", [
    (["--cbf", "cbf"], "--cbf 'cbf' is unknown; allowed: hocbf, pacbf"),
    (["--cd-profile", "12:0.4,11:0.25"], "breakpoint 11 does not follow 12"),
    (["--cd-profile", "12:0.4,13:-1"], "value -1 is out of range"),
    (["--cd-profile", "12:abc"], "value 'abc' is not a finite number"),
    (["--cbf", "pacbf", "--w-nu", "0"], "w_nu = 0.0 is out of range"),
    (["--cbf", "pacbf", "--p1", "20"], "p1 = 20.0 is out of range for the PACBF"),
])
def test_cli_bad_pacbf_input_exits_2_with_one_line(argv: list[str], msg: str,
                                                   capsys: pytest.CaptureFixture[str],
                                                   tmp_path: Path) -> None:
    cli = pytest.importorskip("ocbf_traffic.cli")
    assert cli.main(["acc", *argv, "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert msg in err and "allowed" in err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert not (tmp_path / "o").exists()
