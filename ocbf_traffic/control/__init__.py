"""The control layer: the math of OCBF and the coordinator and controller built on it.

Pure computation on arrays, no SUMO: the unconstrained optimal control (:mod:`.optimal`),
the barrier functions (:mod:`.barriers`), the QP (:mod:`.qp`), feasibility constraints and
the book's ACC instance (:mod:`.feasibility`), the coordinator (:mod:`.coordinator`), the
OCBF controller (:mod:`.controller`), sensing and actuation noise (:mod:`.noise`), and the
step interface the runner talks to it through (:mod:`.interface`).
"""

from __future__ import annotations


def warm_up() -> None:
    """Load (or compile) every kernel the step loop calls, with its argument types, so the
    first simulation step does not pay for it (about 0.3 s from numba's cache, some seconds
    to compile after an install or an edit). The runner calls it before the OCBF arm's step
    loop, so the loop time does not include it (the SUMO arm loads only what its loop calls:
    :func:`ocbf_traffic.sim.traffic.warm_up`)."""
    from ocbf_traffic.control import controller, coordinator, optimal, qp
    from ocbf_traffic.sim import traffic

    for module in (traffic, optimal, qp, coordinator, controller):
        module.warm_up()
