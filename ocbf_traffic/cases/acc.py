"""The book's adaptive cruise control case study (Sect. 4.3, QP 4.36, Table 4.1).

The ego vehicle (mass ``M``, resistance ``F_r(v) = f0 sgn(v) + f1 v + f2 v^2``, driving force
``u`` in ``[-c_d M g, c_a M g]``) follows a leader at constant ``v_p``; ``z`` is the gap:

    M v' = u - F_r(v),    z' = v_p - v.

Every ``dt`` it solves QP (4.36): minimise ``((u - F_r)/M)^2 + p_acc delta^2`` subject to the
CLF row for ``v -> v_d`` (relaxed by ``delta``), the HOCBF (m = 2, linear class K with
``p1, p2``) for ``z - l0 >= 0`` and, optionally, the feasibility constraint (4.35) as a CBF
row; then integrates the dynamics with ``solve_ivp`` under the held control (the book used
ode45). An infeasible QP gets the documented fallback of :mod:`ocbf_traffic.control.qp`
(here that is full braking, as only upper-bound rows can conflict), and is counted.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
from scipy.integrate import solve_ivp

from ocbf_traffic.atomic import write_parquet_atomic
from ocbf_traffic.control.feasibility import acc_feasibility_row, acc_hocbf_row, acc_speed_bound
from ocbf_traffic.control.qp import QPStatus, solve_ocbf_batch
from ocbf_traffic.errors import UserError

__all__ = ["AccParams", "add_arguments", "run_acc", "run_cli", "summarize"]


@dataclass(frozen=True)
class AccParams:
    """Table 4.1 of the book (SI units)."""

    v0: float = 6.0  # m/s
    z0: float = 100.0  # m
    v_p: float = 13.89  # m/s
    v_d: float = 24.0  # m/s
    M: float = 1650.0  # kg
    g: float = 9.81  # m/s^2
    f0: float = 0.1  # N
    f1: float = 5.0  # N s/m
    f2: float = 0.25  # N s^2/m
    l0: float = 10.0  # m
    dt: float = 0.1  # s
    eps: float = 10.0
    c_a: float = 0.4
    c_d: float = 0.4
    p_acc: float = 1.0

    def resistance(self, v: float) -> float:
        """``F_r(v) = f0 sgn(v) + f1 v + f2 v^2`` in N."""
        return self.f0 * float(np.sign(v)) + self.f1 * v + self.f2 * v * v


def _check_positive(name: str, value: float, upper: float | None = None) -> None:
    ok = np.isfinite(value) and value > 0 and (upper is None or value <= upper)
    if not ok:
        allowed = f"0 < {name} <= {upper:g}" if upper is not None else f"{name} > 0"
        raise UserError(f"{name} = {value!r} is out of range; allowed: {allowed} (finite)")


def run_acc(
    p1: float = 1.0,
    p2: float = 1.0,
    feasibility_constraint: bool = True,
    duration: float = 30.0,
    params: AccParams | None = None,
) -> pd.DataFrame:
    """Simulate the ACC for ``duration`` seconds; one row per QP (``t = k dt``).

    Columns: ``t_s, z_m, v_mps, u_N`` (the applied control, fallback if infeasible),
    ``b_m = z - l0``, ``feasible`` (the QP at that instant had a solution).
    Raises :class:`UserError` for non-positive or non-finite ``p1``, ``p2``, ``duration``.
    """
    _check_positive("p1", p1)
    _check_positive("p2", p2)
    _check_positive("duration", duration, upper=3600.0)
    P = params or AccParams()
    n_steps = int(round(duration / P.dt))
    z, v = P.z0, P.v0
    out = {k: np.empty(n_steps + 1) for k in ("t_s", "z_m", "v_mps", "u_N")}
    feas = np.empty(n_steps + 1, dtype=bool)
    M = P.M
    for k in range(n_steps + 1):
        F_r = P.resistance(v)
        # QP (4.36) in w = u/M: cost (w - F_r/M)^2 + p_acc delta^2 is twice ours.
        rows = [acc_hocbf_row(z, v, P.v_p, F_r, M, P.l0, p1, p2)]
        if feasibility_constraint:
            rows.append(acc_feasibility_row(v, P.v_p, F_r, M, p1, p2, P.c_d, P.g))
        A = np.array([[r.a * M for r in rows]])
        B = np.array([[r.b for r in rows]])
        # CLF V = (v - v_d)^2: L_g V u - delta <= -L_f V - eps V, with v' = (u - F_r)/M.
        e = v - P.v_d
        res = solve_ocbf_batch(
            u_ref=[F_r / M], A=A, B=B, c_u=[2.0 * e], c_b=[2.0 * e * F_r / M - P.eps * e * e],
            p_s=P.p_acc, u_min=-P.c_d * P.g, u_max=P.c_a * P.g,
        )
        u = float(res.u[0]) * M
        feas[k] = res.status[0] == QPStatus.SOLVED
        out["t_s"][k], out["z_m"][k], out["v_mps"][k], out["u_N"][k] = k * P.dt, z, v, u
        if k == n_steps:
            break

        def rhs(_t: float, y: np.ndarray, u: float = u) -> list[float]:
            return [P.v_p - y[1], (u - P.resistance(y[1])) / M]

        sol = solve_ivp(rhs, (0.0, P.dt), [z, v], method="RK45", rtol=1e-10, atol=1e-10)
        z, v = float(sol.y[0, -1]), float(sol.y[1, -1])
    df = pd.DataFrame(out)
    df["b_m"] = df["z_m"] - P.l0
    df["feasible"] = feas
    return df[["t_s", "z_m", "v_mps", "u_N", "b_m", "feasible"]]


def summarize(df: pd.DataFrame) -> dict[str, float | int]:
    """The figures the command prints."""
    return {
        "infeasible_qps": int((~df["feasible"]).sum()),
        "qps": len(df),
        "min_b_m": float(df["b_m"].min()),
        "max_v_mps": float(df["v_mps"].max()),
        "final_v_mps": float(df["v_mps"].iloc[-1]),
    }


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``ocbf-traffic acc``."""
    parser.add_argument("--p1", type=float, default=1.0, help="class-K gain p1 (default 1)")
    parser.add_argument("--p2", type=float, default=1.0, help="class-K gain p2 (default 1)")
    parser.add_argument(
        "--feasibility-constraint",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="add the feasibility constraint (4.35) as a CBF row (default: on)",
    )
    parser.add_argument("--duration", type=float, default=30.0, help="seconds (default 30)")
    parser.add_argument(
        "--out", type=Path, default=Path("results/acc"), help="output folder (default results/acc)"
    )


def run_cli(args: argparse.Namespace) -> int:
    """Run the case study, write ``OUT/acc.parquet`` atomically and print the findings."""
    df = run_acc(args.p1, args.p2, args.feasibility_constraint, args.duration)
    out_dir = Path(args.out)
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UserError(f"--out {out_dir}: cannot create the folder ({exc.strerror})") from exc
    target = out_dir / "acc.parquet"
    write_parquet_atomic(df, target)
    s = summarize(df)
    P = AccParams()
    bound = acc_speed_bound(P.v_p, P.c_d, P.g, args.p1, args.p2)
    fc = "with" if args.feasibility_constraint else "without"
    print(f"ACC p1={args.p1:g} p2={args.p2:g} {fc} the feasibility constraint (4.35), "
          f"{args.duration:g} s")
    print(f"  infeasible QPs:   {s['infeasible_qps']} of {s['qps']}")
    print(f"  min(z - l0):      {s['min_b_m']:.6f} m")
    print(f"  max speed:        {s['max_v_mps']:.3f} m/s  (bound (4.35): {bound:.2f} m/s, "
          f"v_d = {P.v_d:g} m/s)")
    print(f"  final speed:      {s['final_v_mps']:.3f} m/s")
    print(f"  wrote {target}")
    return 0
