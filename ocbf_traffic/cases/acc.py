"""The book's adaptive cruise control case study (Sect. 4.3, QP 4.36, Table 4.1; Example 6.2).

The ego vehicle (mass ``M``, resistance ``F_r(v) = f0 sgn(v) + f1 v + f2 v^2``, driving force
``u`` in ``[-c_d(t) M g, c_a M g]``) follows a leader at constant ``v_p``; ``z`` is the gap:

    M v' = u - F_r(v),    z' = v_p - v.

The braking coefficient ``c_d(t)`` is a piecewise-linear :class:`Profile` (default the
constant 0.4 of Table 4.1): a road that turns slippery. Every ``dt`` one QP, then the dynamics
are integrated with ``solve_ivp`` under the held control (the book used ode45):

- ``cbf="hocbf"``: QP (4.36): minimise ``((u - F_r)/M)^2 + p_acc delta^2`` subject to the CLF
  row for ``v -> v_d`` (relaxed by ``delta``), the HOCBF (m = 2, linear class K with constant
  ``p1, p2``) for ``z - l0 >= 0`` and, optionally, the feasibility constraint (4.35) (for the
  Table 4.1 ``c_d = 0.4``) as a CBF row. An infeasible QP gets the documented fallback of
  :mod:`ocbf_traffic.control.qp` (here full braking, as only upper-bound rows can conflict).
- ``cbf="pacbf"``: the PACBF of Example 6.2 from :mod:`ocbf_traffic.control.adaptive`:
  ``p1(t)`` with ``p1' = nu1`` (``p1(0) = p1``), kept in ``[0, p_max]`` by HOCBFs and driven
  to ``p1*`` by a CLF relaxed by ``delta_p``; ``p2`` constant (or, with ``adapt_p2``, the
  undifferentiated decision variable of the book, pulled to ``p2``). The QP, in ``(u/M, nu1,
  [p2], delta_p, delta_v)``, minimises ``((u - F_r)/M)^2 + p_acc delta_v^2 + w_nu nu1^2 +
  w_p delta_p^2 [+ w_p2 (p2 - p2*)^2]`` (the cost (6.22) up to a factor) and is solved by
  piqp; an infeasible one gets full braking with ``nu1 = 0``.

Either way infeasible QPs are counted, never hidden.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
from scipy.integrate import solve_ivp

from ocbf_traffic.atomic import write_parquet_atomic
from ocbf_traffic.control.adaptive import PACBF, NormalisedCost, Profile
from ocbf_traffic.control.feasibility import acc_feasibility_row, acc_hocbf_row, acc_speed_bound
from ocbf_traffic.control.qp import PIQP_STUCK_RES, QPStatus, solve_ocbf_batch, tight_piqp
from ocbf_traffic.errors import UserError

__all__ = ["CBFS", "COLUMNS", "AccParams", "AccPacbf", "add_arguments", "parse_cd_profile",
           "plot", "run_acc", "run_cli", "summarize"]

#: The two controllers of :func:`run_acc`.
CBFS = ("hocbf", "pacbf")
#: Columns of the result (and of ``acc.parquet``).
COLUMNS = ["t_s", "z_m", "v_mps", "u_N", "b_m", "feasible", "p1_t", "p2_t", "nu1", "c_d",
           "u_min_N"]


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


@dataclass(frozen=True)
class AccPacbf:
    """Settings of the ACC's PACBF (Example 6.2); weights relative to ``((u - F_r)/M)^2``.

    ``w_nu`` weighs ``nu1^2`` (1/s^2): too small and the QP relaxes the constraint through
    ``nu1 b`` while ``b`` is large, so the ego brakes too late. ``w_p`` weighs the CLF slack
    ``delta_p^2`` of ``p1 -> p1*`` (``V' + eps_p V <= delta_p``, ``V = (p1 - p1*)^2``): it
    brings ``p1`` back once the braking is over, and also stiffens it. Defaults from the
    sweep in docs/results.md: ``w_nu = 1e6`` is the smallest decade with no infeasible QP in
    any case tried, ``w_p = 10 w_nu`` returns ``p1`` close to ``p1*`` (with ``w_p <= 1e3`` it stays
    where the braking left it; ``1e8`` pulls back so hard that QPs go infeasible).
    ``p1_star`` defaults to ``p1(0)``. ``p_max`` bounds ``p1`` (and ``p2`` if adaptive;
    Remark 6.2). ``adapt_p2`` makes ``p2`` the undifferentiated decision variable in
    ``[0, p_max]``, pulled to ``p2`` with ``w_p2`` (``<= 1e3`` lets it relax too cheaply).
    """

    w_nu: float = 1e6
    w_p: float = 1e7
    eps_p: float = 1.0
    p1_star: float | None = None
    p_max: float = 10.0
    adapt_p2: bool = False
    w_p2: float = 1e5


def _check_positive(name: str, value: float, upper: float | None = None) -> None:
    ok = np.isfinite(value) and value > 0 and (upper is None or value <= upper)
    if not ok:
        allowed = f"0 < {name} <= {upper:g}" if upper is not None else f"{name} > 0"
        raise UserError(f"{name} = {value!r} is out of range; allowed: {allowed} (finite)")


def parse_cd_profile(text: str) -> Profile:
    """``--cd-profile``: ``"T:C_D,T:C_D,..."`` (seconds, increasing) or one ``C_D``; ``0 < c_d
    <= 1``."""
    return Profile.parse(text, "--cd-profile", lo=0.0, hi=1.0)


def _check_pacbf(s: AccPacbf, p1: float, p2: float) -> None:
    for name, value in (("w_nu", s.w_nu), ("w_p", s.w_p), ("eps_p", s.eps_p),
                        ("w_p2", s.w_p2), ("p_max", s.p_max)):
        _check_positive(name, value, upper=1e12)
    if s.p1_star is not None:
        _check_positive("p1_star", s.p1_star, upper=s.p_max)
    for name, value in (("p1", p1), ("p2", p2)):
        if value > s.p_max:
            raise UserError(f"{name} = {value!r} is out of range for the PACBF; allowed: "
                            f"0 < {name} <= p_max = {s.p_max:g}")


def _pacbf_of(p1: float, p2: float, s: AccPacbf) -> PACBF:
    """The general PACBF (m = 2) the ACC uses: ``p1`` adaptive, ``p2`` constant or not."""
    p1_star = s.p1_star if s.p1_star is not None else p1
    return PACBF(m=2, p_star=(p1_star, p2), adaptive=(True, s.adapt_p2), p_max=s.p_max)


def _cost_of(pac: PACBF, s: AccPacbf, P: AccParams) -> NormalisedCost:
    """The cost (6.22) with the ACC's relative weights; ``u_lim = (max(c_a, c_d) g)^2`` bounds
    ``C(u) = ((u - F_r)/M)^2`` up to ``F_r/M``, ``nu_max = delta_max = 1``, ``p_m_max = p_max``."""
    return NormalisedCost.relative(
        u_lim=(max(P.c_a, P.c_d) * P.g) ** 2, w_nu=[s.w_nu], w_delta=[s.w_p],
        w_p_m=s.w_p2 if pac.adaptive[-1] else 0.0, p_m_max=pac.p_max,
    )


def _plant_step(P: AccParams, z: float, v: float, u: float) -> tuple[float, float]:
    """``(z, v)`` after ``dt`` under the held force ``u`` (``solve_ivp``; the book: ode45)."""

    def rhs(_t: float, y: np.ndarray) -> list[float]:
        return [P.v_p - y[1], (u - P.resistance(y[1])) / P.M]

    sol = solve_ivp(rhs, (0.0, P.dt), [z, v], method="RK45", rtol=1e-10, atol=1e-10)
    return float(sol.y[0, -1]), float(sol.y[1, -1])


def _solve_dense(
    Pd: np.ndarray, c: np.ndarray, G: np.ndarray, h: np.ndarray, lo: np.ndarray, hi: np.ndarray,
) -> tuple[QPStatus, np.ndarray]:
    """``min 1/2 x'Pd x + c'x`` s.t. ``G x <= h``, ``lo <= x <= hi`` with piqp (dense), with the
    tolerances and the infeasibility verdict of :mod:`ocbf_traffic.control.qp`."""
    import piqp

    solver = piqp.DenseSolver()
    tight_piqp(solver)
    solver.setup(np.asfortranarray(Pd), c, None, None, np.asfortranarray(G),
                 np.full(h.shape, -np.inf), h, lo, hi)
    status = solver.solve()
    if status == piqp.PIQP_SOLVED:
        return QPStatus.SOLVED, np.asarray(solver.result.x, dtype=float)
    stuck = (status == piqp.PIQP_MAX_ITER_REACHED
             and solver.result.info.primal_res > PIQP_STUCK_RES)
    if status == piqp.PIQP_PRIMAL_INFEASIBLE or stuck:
        return QPStatus.INFEASIBLE, np.zeros(c.shape)
    return QPStatus.SOLVER_ERROR, np.zeros(c.shape)


def run_acc(
    p1: float = 1.0,
    p2: float = 1.0,
    feasibility_constraint: bool = True,
    duration: float = 30.0,
    params: AccParams | None = None,
    cbf: str = "hocbf",
    cd_profile: Profile | None = None,
    pacbf: AccPacbf | None = None,
) -> pd.DataFrame:
    """Simulate the ACC for ``duration`` seconds; one row per QP (``t = k dt``).

    Columns (:data:`COLUMNS`): ``t_s, z_m, v_mps, u_N`` (the applied control, fallback if
    infeasible), ``b_m = z - l0``, ``feasible`` (the QP at that instant had a solution),
    ``p1_t, p2_t, nu1`` (the penalties and ``p1' = nu1`` applied; the constants and 0 for the
    HOCBF), ``c_d`` and ``u_min_N = -c_d M g`` (the braking bound in force).
    ``cd_profile``: ``c_d(t)`` (default the constant ``params.c_d``); the feasibility
    constraint (HOCBF only) is always computed for ``params.c_d``. ``pacbf``: settings of
    ``cbf="pacbf"`` (default :class:`AccPacbf`). Raises :class:`UserError` for non-positive or
    non-finite ``p1``, ``p2``, ``duration`` and PACBF settings, or an unknown ``cbf``.
    """
    _check_positive("p1", p1)
    _check_positive("p2", p2)
    _check_positive("duration", duration, upper=3600.0)
    if cbf not in CBFS:
        raise UserError(f"cbf = {cbf!r} is unknown; allowed: {', '.join(CBFS)}")
    P = params or AccParams()
    cd = cd_profile if cd_profile is not None else Profile.constant(P.c_d)
    if cbf == "pacbf":
        return _run_pacbf(p1, p2, duration, P, cd, pacbf or AccPacbf())
    n_steps = int(round(duration / P.dt))
    z, v = P.z0, P.v0
    out = {k: np.empty(n_steps + 1) for k in ("t_s", "z_m", "v_mps", "u_N", "c_d")}
    feas = np.empty(n_steps + 1, dtype=bool)
    M = P.M
    for k in range(n_steps + 1):
        F_r = P.resistance(v)
        c_d = cd(k * P.dt)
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
            p_s=P.p_acc, u_min=-c_d * P.g, u_max=P.c_a * P.g,
        )
        u = float(res.u[0]) * M
        feas[k] = res.status[0] == QPStatus.SOLVED
        out["t_s"][k], out["z_m"][k], out["v_mps"][k], out["u_N"][k] = k * P.dt, z, v, u
        out["c_d"][k] = c_d
        if k == n_steps:
            break
        z, v = _plant_step(P, z, v, u)
    out["p1_t"] = np.full(n_steps + 1, float(p1))
    out["p2_t"] = np.full(n_steps + 1, float(p2))
    out["nu1"] = np.zeros(n_steps + 1)
    return _frame(out, feas, P)


def _frame(out: dict[str, np.ndarray], feas: np.ndarray, P: AccParams) -> pd.DataFrame:
    df = pd.DataFrame(out)
    df["b_m"] = df["z_m"] - P.l0
    df["feasible"] = feas
    df["u_min_N"] = -df["c_d"] * P.M * P.g
    return df[COLUMNS]


def _run_pacbf(
    p1: float, p2: float, duration: float, P: AccParams, cd: Profile, s: AccPacbf,
) -> pd.DataFrame:
    """The PACBF loop of :func:`run_acc` (Example 6.2 on the Table 4.1 ACC)."""
    _check_pacbf(s, p1, p2)
    pac = _pacbf_of(p1, p2, s)
    w_C, (w_nu,), (w_dp,), w_p2 = _cost_of(pac, s, P).weights()
    # Decision vector x = (a = u/M, nu1, [p2], delta_p, delta_v): the PACBF's columns, then
    # the ACC's own CLF slack. Cost divided by w_C, so (a - F_r/M)^2 keeps weight 1.
    names = pac.names + ("delta_v",)
    n = len(names)
    weight = {"u1": 1.0, "nu1": w_nu / w_C, "p2": w_p2 / w_C, "delta1": w_dp / w_C,
              "delta_v": P.p_acc}
    Pd = np.diag([2.0 * weight[nm] for nm in names])
    i_a, i_dv = names.index("u1"), names.index("delta_v")
    i_p2 = names.index("p2") if "p2" in names else None
    n_steps = int(round(duration / P.dt))
    z, v, aux = P.z0, P.v0, pac.aux0([p1])
    out = {k: np.empty(n_steps + 1) for k in ("t_s", "z_m", "v_mps", "u_N", "c_d", "p1_t",
                                                "p2_t", "nu1")}
    feas = np.empty(n_steps + 1, dtype=bool)
    M = P.M
    for k in range(n_steps + 1):
        F_r = P.resistance(v)
        c_d = cd(k * P.dt)
        # b = z - l0 with the control a = u/M: L_f b = v_p - v, L_f^2 b = F_r/M, L_g L_f b = -1.
        rows, _ = pac.rows([z - P.l0, P.v_p - v, F_r / M], -1.0, aux)
        e = v - P.v_d
        clf = np.zeros(n)
        clf[i_a], clf[i_dv] = 2.0 * e, -1.0
        G = np.vstack([np.hstack([rows.A, np.zeros((rows.A.shape[0], 1))]), clf])
        h = np.concatenate([rows.B, [2.0 * e * F_r / M - P.eps * e * e]])
        c = np.zeros(n)
        c[i_a] = -2.0 * F_r / M
        lo, hi = np.full(n, -np.inf), np.full(n, np.inf)
        lo[i_a], hi[i_a] = -c_d * P.g, P.c_a * P.g
        if i_p2 is not None:
            c[i_p2] = -2.0 * weight["p2"] * pac.p_star[1]
            lo[i_p2], hi[i_p2] = pac.p_min, pac.p_max
        status, x = _solve_dense(Pd, c, G, h, lo, hi)
        feas[k] = status == QPStatus.SOLVED
        if feas[k]:
            a, nu1, p2_k = float(x[i_a]), pac.full_nu(x[:-1])[0], pac.p_m(x[:-1])
        else:  # full braking, p1 held
            a, nu1, p2_k = -c_d * P.g, 0.0, pac.p_star[1]
        u = a * M
        out["t_s"][k], out["z_m"][k], out["v_mps"][k], out["u_N"][k] = k * P.dt, z, v, u
        out["c_d"][k], out["p1_t"][k], out["p2_t"][k], out["nu1"][k] = c_d, aux.p[0], p2_k, nu1
        if k == n_steps:
            break
        z, v = _plant_step(P, z, v, u)
        aux = aux.step([nu1], P.dt)
    return _frame(out, feas, P)


def summarize(df: pd.DataFrame) -> dict[str, float | int]:
    """The figures the command prints."""
    return {
        "infeasible_qps": int((~df["feasible"]).sum()),
        "qps": len(df),
        "min_b_m": float(df["b_m"].min()),
        "max_v_mps": float(df["v_mps"].max()),
        "final_v_mps": float(df["v_mps"].iloc[-1]),
        "max_p1": float(df["p1_t"].max()),
    }


def plot(runs: dict[str, pd.DataFrame], target: Path) -> Path:
    """A figure like the book's: ``z - l0``, speed, control (with the braking bound) and the
    penalties over time, one column per run (e.g. HOCBF and PACBF side by side)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(4, len(runs), figsize=(5.0 * len(runs), 9.0), sharex=True,
                             sharey="row", squeeze=False)
    Mg = AccParams().M * AccParams().g
    for col, (title, df) in enumerate(runs.items()):
        t, bad = df["t_s"], ~df["feasible"]
        ax = axes[0, col]
        ax.plot(t, df["b_m"], color="C0")
        ax.axhline(0.0, color="k", lw=0.8)
        ax.plot(t[bad], df["b_m"][bad], "x", color="C3", ms=4,
                label=f"infeasible QP ({int(bad.sum())})")
        ax.set_title(title, fontsize=10)
        ax.legend(loc="upper right", fontsize=8)
        axes[1, col].plot(t, df["v_mps"], color="C0")
        axes[2, col].plot(t, df["u_N"] / Mg, color="C0", label="u/(Mg)")
        axes[2, col].plot(t, df["u_min_N"] / Mg, "--", color="C3", label="-c_d(t)")
        axes[2, col].legend(loc="lower right", fontsize=8)
        axes[3, col].plot(t, df["p1_t"], color="C0", label="p1(t)")
        axes[3, col].plot(t, df["p2_t"], color="C1", label="p2(t)")
        axes[3, col].legend(loc="upper right", fontsize=8)
        axes[3, col].set_xlabel("t (s)")
    for row, label in enumerate(["z - l0 (m)", "v (m/s)", "u / (M g)", "penalty"]):
        axes[row, 0].set_ylabel(label)
    for ax in axes.flat:
        ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(target, dpi=110)
    plt.close(fig)
    return target


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``ocbf-traffic acc``."""
    d = AccPacbf()
    parser.add_argument("--cbf", default="hocbf", metavar="hocbf|pacbf",
                        help="hocbf: constant penalties (QP 4.36); pacbf: p1(t) adapts "
                        "(Sect. 6.2, Example 6.2) (default hocbf)")
    parser.add_argument("--p1", type=float, default=1.0,
                        help="class-K gain p1; for pacbf p1(0) (default 1)")
    parser.add_argument("--p2", type=float, default=1.0, help="class-K gain p2 (default 1)")
    parser.add_argument(
        "--feasibility-constraint",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="hocbf: add the feasibility constraint (4.35) for c_d = 0.4 as a CBF row "
        "(default: on)",
    )
    parser.add_argument("--cd-profile", default="0.4", metavar="T:C_D,...",
                        help="braking coefficient c_d(t) in u >= -c_d M g, piecewise linear "
                        "through T:C_D breakpoints (s), constant beyond (default 0.4)")
    parser.add_argument("--p1-star", type=float, default=None,
                        help="pacbf: the CLF's target p1* (default p1)")
    parser.add_argument("--w-nu", type=float, default=d.w_nu,
                        help=f"pacbf: weight of nu1^2 relative to ((u - F_r)/M)^2 "
                        f"(default {d.w_nu:g})")
    parser.add_argument("--w-p", type=float, default=d.w_p,
                        help=f"pacbf: weight of the p1-CLF slack delta_p^2 (default {d.w_p:g})")
    parser.add_argument("--eps-p", type=float, default=d.eps_p,
                        help=f"pacbf: rate of the p1-CLF (default {d.eps_p:g})")
    parser.add_argument("--p-max", type=float, default=d.p_max,
                        help=f"pacbf: upper bound of the penalties (default {d.p_max:g})")
    parser.add_argument("--adapt-p2", action="store_true",
                        help="pacbf: p2 a decision variable in [0, p-max] pulled to --p2 "
                        "(default: constant)")
    parser.add_argument("--w-p2", type=float, default=d.w_p2,
                        help=f"pacbf with --adapt-p2: weight of (p2 - p2*)^2 (default {d.w_p2:g})")
    parser.add_argument("--duration", type=float, default=30.0, help="seconds (default 30)")
    parser.add_argument("--plot", action="store_true",
                        help="also run the other CBF and write OUT/acc.png, HOCBF and PACBF "
                        "side by side")
    parser.add_argument(
        "--out", type=Path, default=Path("results/acc"), help="output folder (default results/acc)"
    )


def _settings(args: argparse.Namespace) -> AccPacbf:
    return AccPacbf(w_nu=args.w_nu, w_p=args.w_p, eps_p=args.eps_p, p1_star=args.p1_star,
                    p_max=args.p_max, adapt_p2=args.adapt_p2, w_p2=args.w_p2)


def run_cli(args: argparse.Namespace) -> int:
    """Run the case study, write ``OUT/acc.parquet`` atomically (and ``acc.png`` with
    ``--plot``) and print the findings."""
    if args.cbf not in CBFS:
        raise UserError(f"--cbf {args.cbf!r} is unknown; allowed: {', '.join(CBFS)}")
    cd = parse_cd_profile(args.cd_profile)
    settings = _settings(args)

    def one(cbf: str) -> pd.DataFrame:
        return run_acc(args.p1, args.p2, args.feasibility_constraint, args.duration, cbf=cbf,
                       cd_profile=cd, pacbf=settings)

    df = one(args.cbf)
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
    if args.cbf == "hocbf":
        fc = "with" if args.feasibility_constraint else "without"
        print(f"ACC p1={args.p1:g} p2={args.p2:g} {fc} the feasibility constraint (4.35), "
              f"{args.duration:g} s")
    else:
        p1_star = settings.p1_star if settings.p1_star is not None else args.p1
        cost = _cost_of(_pacbf_of(args.p1, args.p2, settings), settings, P)
        p2 = f"p2*={args.p2:g} adaptive" if settings.adapt_p2 else f"p2={args.p2:g}"
        print(f"ACC PACBF p1(0)={args.p1:g} p1*={p1_star:g} {p2} w_nu={settings.w_nu:g} "
              f"w_p={settings.w_p:g}, {args.duration:g} s")
        print(f"  cost (6.22):      c0={cost.c0:.3g} W1={cost.W[0]:.3g} P1={cost.P[0]:.3g} "
              f"Q={cost.Q:.3g} (u_lim={cost.u_lim:.3g}, nu_max=delta_max=1)")
    print(f"  c_d(t):           {cd}")
    print(f"  infeasible QPs:   {s['infeasible_qps']} of {s['qps']}")
    print(f"  min(z - l0):      {s['min_b_m']:.6f} m")
    print(f"  max speed:        {s['max_v_mps']:.3f} m/s  (bound (4.35): {bound:.2f} m/s, "
          f"v_d = {P.v_d:g} m/s)")
    print(f"  final speed:      {s['final_v_mps']:.3f} m/s")
    if args.cbf == "pacbf":
        print(f"  max p1:           {s['max_p1']:.3f} (at the end {df['p1_t'].iloc[-1]:.3f})")
    print(f"  wrote {target}")
    if args.plot:
        other = one("pacbf" if args.cbf == "hocbf" else "hocbf")
        h, p = (df, other) if args.cbf == "hocbf" else (other, df)
        fc = "with (4.35)" if args.feasibility_constraint else "without (4.35)"
        runs = {f"HOCBF p1={args.p1:g} p2={args.p2:g} {fc}": h,
                f"PACBF p1(0)={args.p1:g}, w_nu={settings.w_nu:g}": p}
        print(f"  wrote {plot(runs, out_dir / 'acc.png')}")
    return 0
