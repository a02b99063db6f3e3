"""The control layer: the math of OCBF and the coordinator and controller built on it.

Pure computation on arrays, no SUMO: the unconstrained optimal control (:mod:`.optimal`),
the barrier functions (:mod:`.barriers`), the QP (:mod:`.qp`), feasibility constraints and
the book's ACC instance (:mod:`.feasibility`), the coordinator (:mod:`.coordinator`), the
OCBF controller (:mod:`.controller`), sensing and actuation noise (:mod:`.noise`), and the
step interface the runner talks to it through (:mod:`.interface`).
"""

from __future__ import annotations


def warm_up(qp_solver: str | None = None) -> None:
    """Load (or compile) the kernels the OCBF arm's step loop calls from Python, with their
    argument types, so the first simulation step does not pay for it (a few ms each from
    numba's cache, some seconds to compile after an install or an edit). ``qp_solver``: those
    of that ``ocbf.qp_solver`` path only (``"exact"``: the admission check, the fused call
    being loaded when the controller is built); None: every kernel of the package's step
    loops, both paths and the traffic state's (the tests load them all once). The runner
    calls it before the OCBF arm's loop, so the loop time does not include it; the traffic
    state's kernels (:func:`ocbf_traffic.sim.traffic.warm_up`) it loads in both arms."""
    from ocbf_traffic.control import controller, coordinator, optimal, qp
    from ocbf_traffic.sim import traffic

    if qp_solver == "exact":
        controller.warm_up(qp_solver)
        return
    for module in (traffic, optimal, qp, coordinator, controller):
        module.warm_up()
