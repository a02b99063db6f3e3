"""What drives each vehicle, as a colour: one legend for the live GUI and the animations.

A vehicle outside the CZ (or in the SUMO arm) is driven by SUMO; a CAV in the CZ is driven
by OCBF, either tracking its reference or held by a constraint (the most urgent of its
active rows, in the order of :data:`CATEGORIES`), or by the fallback of an infeasible QP.
"""

from __future__ import annotations

import numpy as np

#: (name, RGBA 0-255) per category code; the code is the position in this tuple.
CATEGORIES: tuple[tuple[str, tuple[int, int, int, int]], ...] = (
    ("SUMO", (160, 160, 160, 255)),                    # 0 outside the CZ / SUMO's arm
    ("OCBF tracking", (40, 170, 70, 255)),            # 1 no constraint active
    ("rear-end", (230, 60, 50, 255)),                  # 2 rear-end or stopping row
    ("lateral", (40, 110, 230, 255)),                  # 3 lateral CBF or its feasibility row
    ("speed or curve", (250, 190, 30, 255)),           # 4 speed limits, comfort on a curve
    ("control bound", (150, 70, 200, 255)),            # 5 u at u_min or u_max
    ("infeasible (fallback)", (0, 0, 0, 255)),         # 6 no feasible u: the fallback
    ("human-driven", (120, 80, 40, 255)),              # 7 HDVs (mixed traffic)
)
SUMO, TRACKING, REAR_END, LATERAL, SPEED, BOUND, INFEASIBLE, HUMAN = range(len(CATEGORIES))

#: active_constraints bits (docs/outputs.md) of each constraint category
_BITS = ((REAR_END, 1 | 256), (LATERAL, 2 | 128), (SPEED, 4 | 8 | 16), (BOUND, 32 | 64))


def categories(qp_status: np.ndarray, active: np.ndarray) -> np.ndarray:
    """Category code per vehicle from the ``qp_status`` and ``active_constraints`` step
    columns (status -1: not controlled; NaN-free integer arrays)."""
    qp_status = np.asarray(qp_status)
    active = np.asarray(active).astype(np.int64)
    out = np.full(qp_status.shape, TRACKING, dtype=np.int8)
    for cat, bits in reversed(_BITS):  # the first in _BITS wins: written last
        out[(active & bits) != 0] = cat
    out[qp_status == 1] = INFEASIBLE
    out[qp_status < 0] = SUMO
    return out


def rgba(codes: np.ndarray) -> np.ndarray:
    """(n, 4) colours in [0, 1] (matplotlib's convention) of category codes."""
    table = np.array([c for _, c in CATEGORIES], dtype=float) / 255.0
    return table[np.asarray(codes, dtype=np.int64)]


class GuiPainter:
    """Keeps the colour each vehicle has in sumo-gui and asks for a change only where its
    category changed (a colour is one TraCI call per vehicle)."""

    def __init__(self) -> None:
        self.shown: dict[str, int] = {}

    def changes(self, ids: list[str], codes: np.ndarray) -> list[tuple[str, tuple[int, ...]]]:
        """``(vehicle, RGBA)`` for every vehicle whose category differs from its colour."""
        out = []
        for vid, c in zip(ids, codes.tolist(), strict=True):
            if self.shown.get(vid) != c:
                self.shown[vid] = c
                out.append((vid, CATEGORIES[c][1]))
        return out


#: Colours of the CZ's marks: its entry and exit lines, merging and crossing points.
CZ_ENTRY = (0, 150, 255, 255)
CZ_EXIT = (255, 120, 0, 255)
CP_COLORS = {"merge": (200, 0, 200, 255), "cross": (220, 0, 0, 255)}


def _bar(x: float, y: float, heading: float, width: float, depth: float = 1.5) -> list:
    """A rectangle across a lane at ``(x, y)``: ``width`` across, ``depth`` along it."""
    c, s = np.cos(heading), np.sin(heading)
    a = np.array([c, s]) * depth / 2      # along the lane
    b = np.array([-s, c]) * width / 2     # across it
    p = np.array([x, y])
    return [tuple(p + sa * a + sb * b) for sa, sb in ((-1, -1), (1, -1), (1, 1), (-1, 1))]


def cz_marks(geom, shapes) -> tuple[list, list]:
    """The CZ's boundary as polygons ``(id, shape, RGBA)`` (a bar across each entry lane at
    the CZ entry and across each exit lane at the CZ exit) and its conflict points as
    ``(id, x, y, RGBA)``; ``geom``: the run's Geometry, ``shapes``: its LaneShapes."""
    polys: dict[str, tuple] = {}
    points: dict[str, tuple] = {}
    for p in geom.paths.values():
        exit_lane = p.exit_lane or p.lane_sequence[-1]
        for kind, lane, pos, rgba in (
                ("cz_entry", p.entry_lane, p.entry_pos_m, CZ_ENTRY),
                ("cz_exit", exit_lane, p.exit_distance_m - p.lane_offsets[exit_lane], CZ_EXIT)):
            key = f"{kind}:{lane}"
            if key in polys or lane not in shapes.shapes:
                continue
            x, y, h = (float(z[0]) for z in shapes.place([lane], [pos]))
            polys[key] = (key, _bar(x, y, h, shapes.widths[lane]), rgba)
        for cp in p.conflict_points:
            if cp.cp_id not in points and cp.lane in shapes.shapes:
                x, y, _ = (float(z[0]) for z in shapes.place([cp.lane], [cp.lane_pos_m]))
                points[cp.cp_id] = (cp.cp_id, x, y, CP_COLORS.get(cp.kind, (0, 0, 0, 255)))
    return list(polys.values()), list(points.values())
