"""``ocbf-traffic inspect``: the control zone of a scenario or a net, printed, drawn, as JSON.

What a user checks before a run on a network of their own: which junctions are
coordinated, where each approach's CZ starts (and why it is shorter than asked), the
lane-level paths with their lengths and conflict points, what was left out (sidewalks,
bike lanes, U-turns) and the traffic lights the OCBF arm switches off.
"""

from __future__ import annotations

import argparse
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np

from ocbf_traffic.atomic import replacing, write_json_atomic
from ocbf_traffic.errors import UserError
from ocbf_traffic.scenario.config import ControlZone, Vehicle, load_scenario
from ocbf_traffic.sim.geometry import Geometry, lane_shapes, load_geometry

#: Marker and colour of each kind of point in ``cz.png``.
KIND_STYLE = {"merge": ("^", "#d62728"), "cross": ("X", "#1f1f1f"), "diverge": ("v", "#2ca02c")}


def diverges(geom: Geometry) -> dict[str, tuple[str, ...]]:
    """Diverging points: a lane that the paths through it leave by different lanes
    (``diverge:<lane>`` -> those paths)."""
    succ: dict[str, dict[str, str]] = {}
    for name, p in geom.paths.items():
        seq = p.lane_sequence
        for a, b in zip(seq, seq[1:], strict=False):
            succ.setdefault(a, {})[name] = b
    return {f"diverge:{lane}": tuple(sorted(by)) for lane, by in sorted(succ.items())
            if len(set(by.values())) >= 2}


def describe(geom: Geometry) -> dict[str, Any]:
    """The CZ as plain data (``cz.json``): run.json's ``cz`` record
    (:func:`ocbf_traffic.cosim.runner.zone_record`) with the paths in detail, the counts of
    points by kind and the diverging points."""
    from ocbf_traffic.cosim.runner import zone_record

    div = diverges(geom)
    kinds = Counter(cp.split(":", 1)[0] for cp in geom.conflict_partners)
    kinds["diverge"] = len(div)
    return {
        "network": geom.network,
        "net_file": str(geom.net_file),
        "cz_length_m": geom.cz_length_m,
        "exit_length_m": geom.exit_length_m,
        **zone_record(geom),
        "points": dict(sorted(kinds.items())),
        "paths": [{"name": n, "entry_lane": p.entry_lane, "exit_lane": p.exit_lane,
                   "route_edges": list(p.route_edges), "length_m": p.exit_distance_m,
                   "stop_line_m": p.junction_entry_m,
                   "conflict_points": [{"id": c.cp_id, "kind": c.kind,
                                        "distance_m": c.distance_m}
                                       for c in p.conflict_points]}
                  for n, p in geom.paths.items()],
        "diverging_points": {k: list(v) for k, v in div.items()},
    }


def print_zone(d: dict[str, Any]) -> None:
    """The CZ for a terminal."""
    print(f"network {d['network']}  ({d['net_file']})")
    print(f"CZ junctions: {', '.join(d['junctions'])}; cz.length_m = {d['cz_length_m']:g}, "
          f"cz.exit_length_m = {d['exit_length_m']:g}")
    if len(d["zones"]) > 1:
        print(f"zones ({len(d['zones'])}; SUMO drives between them):")
        for k, z in enumerate(d["zones"], 1):
            joined = len(z["junctions"]) - 1
            print(f"  {k:>2}. {z['label']}" + (f" +{joined} joined" if joined else "")
                  + f": {len(z['paths'])} paths")
    print(f"traffic lights at the CZ (off in the OCBF arm): {', '.join(d['signals']) or 'none'}")
    ignored = ", ".join(f"{v} {k}" for k, v in d["ignored_lanes"].items())
    print(f"left out: {ignored or 'no other lanes'}; {d['loops_left_out']} lane routes "
          "through a CZ junction twice")
    print(f"approaches ({len(d['approaches'])}):")
    for a in d["approaches"]:
        note = f"  shortened: {a['shortened']}" if a["shortened"] else ""
        print(f"  {a['stop_lane']:<24} from {a['entry_lane']} at {a['entry_pos_m']:.2f} m: "
              f"{a['length_m']:.2f} m{note}")
    short = [e for e in d["exits"] if e["shortened"]]
    print(f"exits ({len(d['exits'])})" + (": " + ", ".join(
        f"{e['lane']} {e['length_m']:.2f} m ({e['shortened']})" for e in short) if short else ""))
    pts = ", ".join(f"{v} {k}" for k, v in d["points"].items())
    print(f"paths ({len(d['paths'])}), points: {pts}")
    for p in d["paths"]:
        cps = Counter(c["kind"] for c in p["conflict_points"])
        print(f"  {p['name']:<28} {p['length_m']:8.2f} m  stop line at {p['stop_line_m']:.2f} m"
              f"  {cps.get('merge', 0)} merge, {cps.get('cross', 0)} cross")


def _tracks(geom: Geometry, shapes) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Per path, its centreline from the CZ entry to the exit (x, y)."""
    out = {}
    for name, p in geom.paths.items():
        xs = np.linspace(0.0, p.exit_distance_m, max(int(2 * p.exit_distance_m), 2))
        lanes = [_lane_at(p, x) for x in xs]
        pos = np.array([x - p.lane_offsets[ln] for x, ln in zip(xs, lanes, strict=True)])
        x, y, _ = shapes.place(lanes, pos)
        out[name] = (x, y)
    return out


def _points(geom: Geometry, shapes) -> list[tuple[float, float, str, str]]:
    """The conflict and diverging points: (x, y, kind, a path through it)."""
    points = []
    for cp_id, partners in geom.conflict_partners.items():
        cp = next(c for c in geom.paths[partners[0][0]].conflict_points if c.cp_id == cp_id)
        x, y, _ = shapes.place([cp.lane], np.array([cp.lane_pos_m]))
        points.append((x[0], y[0], cp.kind, partners[0][0]))
    for div_id, by in diverges(geom).items():
        x, y, _ = shapes.place([div_id.split(":", 1)[1]], np.array([1e9]))  # the lane's end
        points.append((x[0], y[0], "diverge", by[0]))
    return points


def _panel(ax, shapes, tracks, colours, points, box, pad) -> None:
    """One map panel: the net's lanes, the ``tracks`` in their ``colours`` with a bar at
    each CZ entry, the ``points`` by kind, framed on ``box`` (points, m) plus ``pad``."""
    for pts in shapes.junctions:
        ax.fill(pts[:, 0], pts[:, 1], color="#eeeeee", zorder=0)
    for pts in shapes.shapes.values():
        ax.plot(pts[:, 0], pts[:, 1], color="#c8c8c8", lw=0.8, zorder=1)
    for (x, y), c in zip(tracks, colours, strict=True):
        ax.plot(x, y, color=c, lw=1.6, alpha=0.85, zorder=2)
        ax.plot(x[:1], y[:1], "|", color=c, ms=10, mew=2, zorder=3)
    for kind, (marker, colour) in KIND_STYLE.items():
        sel = [(px, py) for px, py, k, _ in points if k == kind]
        if sel:
            ax.scatter(*zip(*sel, strict=True), marker=marker, color=colour, s=40,
                       zorder=4, label=f"{kind} ({len(sel)})")
    lo, hi = np.nanmin(box, axis=0) - pad, np.nanmax(box, axis=0) + pad
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")


def _core(geom: Geometry, shapes, names, points) -> np.ndarray:
    """The points that frame the junctions of the paths ``names``: their internal lanes
    and ``points``."""
    inner = [ln for n in names for ln in geom.paths[n].lane_sequence if ln.startswith(":")]
    return np.concatenate([shapes.shapes[ln] for ln in inner if ln in shapes.shapes]
                          + [np.array([(px, py) for px, py, _, _ in points]).reshape(-1, 2)])


def draw(geom: Geometry, path: Path) -> Path:
    """``cz.png``: the whole CZ (left) and its junctions (right): the lanes, each path in
    colour from its CZ entry (a bar) to its exit (with several zones: coloured by zone and
    numbered as :func:`print_zone` lists them), the conflict points marked by kind."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    shapes = lane_shapes(geom.net_file)
    fig, axes = plt.subplots(1, 2, figsize=(15, 7.5), dpi=110)
    cmap = plt.get_cmap("tab20")
    tracks = _tracks(geom, shapes)
    points = _points(geom, shapes)
    zones = geom.zones
    if len(zones) > 1:
        zk = {n: k for k, z in enumerate(zones) for n in z.paths}
        colours = [cmap(zk[n] % 20) for n in tracks]
    else:
        colours = [cmap(k % 20) for k in range(len(tracks))]
    core = _core(geom, shapes, list(geom.paths), points)
    whole = np.concatenate([np.column_stack(t) for t in tracks.values()])
    for ax, box, pad in ((axes[0], whole, 15.0), (axes[1], core, 12.0)):
        _panel(ax, shapes, list(tracks.values()), colours, points, box, pad)
    if len(zones) > 1:
        for k, z in enumerate(zones, 1):
            c = _core(geom, shapes, z.paths, [])
            axes[0].annotate(str(k), c.mean(axis=0), fontsize=9, weight="bold",
                             ha="center", va="center", zorder=5,
                             bbox={"boxstyle": "round", "fc": "white", "alpha": 0.8})
    z = geom.zone
    short = sum(1 for a in z.approaches if a.shortened)
    what = (", ".join(z.junctions) if len(z.junctions) <= 3 else
            f"{len(z.junctions)} junctions" + (f" in {len(zones)} zones (numbered)"
                                               if len(zones) > 1 else ""))
    axes[0].set_title(f"{Path(geom.network).name}: CZ of {what}, "
                      f"{len(geom.paths)} paths, L = {geom.cz_length_m:g} m"
                      + (f" ({short} approaches shorter)" if short else "")
                      + "\nbars: CZ entries; colours: "
                      + ("zones" if len(zones) > 1 else "paths to the CZ exit"), fontsize=10)
    axes[1].set_title("the CZ junctions: conflict points by kind", fontsize=10)
    axes[1].legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    with replacing(path) as tmp:
        fig.savefig(tmp, format="png")
    plt.close(fig)
    return path


def draw_zones(geom: Geometry, path: Path) -> Path:
    """``zones.png`` (a CZ of several zones): each zone's junctions in a panel of its own,
    numbered and coloured as in ``cz.png``, its paths and conflict points."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    shapes = lane_shapes(geom.net_file)
    tracks = _tracks(geom, shapes)
    points = _points(geom, shapes)
    zones = geom.zones
    ncol = min(4, len(zones))
    nrow = -(-len(zones) // ncol)
    fig, axes = plt.subplots(nrow, ncol, figsize=(4.2 * ncol, 4.2 * nrow), dpi=100,
                             squeeze=False)
    cmap = plt.get_cmap("tab20")
    for k, (ax, z) in enumerate(zip(axes.flat, zones, strict=False)):
        mine = set(z.paths)
        pts = [p for p in points if p[3] in mine]
        _panel(ax, shapes, [tracks[n] for n in z.paths], [cmap(k % 20)] * len(z.paths), pts,
               _core(geom, shapes, z.paths, pts), 25.0)
        joined = len(z.junctions) - 1
        label = z.label if len(z.label) <= 28 else z.label[:27] + "…"
        ax.set_title(f"{k + 1}. {label}" + (f" +{joined}" if joined else "")
                     + f", {len(z.paths)} paths", fontsize=9)
    for ax in list(axes.flat)[len(zones):]:
        ax.axis("off")
    fig.tight_layout()
    with replacing(path) as tmp:
        fig.savefig(tmp, format="png")
    plt.close(fig)
    return path


def _lane_at(p, x: float) -> str:
    current = p.lane_sequence[0]
    for ln in p.lane_sequence:
        if p.lane_offsets[ln] <= x:
            current = ln
        else:
            break
    return current


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("target", metavar="SCENARIO_OR_NET",
                   help="a scenario (name or .toml) or a SUMO .net.xml")
    p.add_argument("--junctions", help="CZ junction ids, comma-separated (default: the "
                   "scenario's, or the net's only junction with conflicts)")
    p.add_argument("--cz-length", type=float, metavar="M", help="cz.length_m (default: the "
                   "scenario's, or %(default)s for a net)")
    p.add_argument("--exit-length", type=float, metavar="M", help="cz.exit_length_m")
    p.add_argument("--out", help="folder for cz.png and cz.json (default: "
                   "results/inspect-<name>)")


def cmd_inspect(args: argparse.Namespace) -> int:
    """Print the CZ, write ``cz.png`` and ``cz.json``."""
    target = args.target
    junctions = tuple(j.strip() for j in args.junctions.split(",") if j.strip()) \
        if args.junctions else None
    if target.endswith(".xml") or (Path(target).is_file() and not target.endswith(".toml")):
        net = Path(target)
        if not net.is_file():
            raise UserError(f"net file {target!r} does not exist")
        defaults = ControlZone()
        length = defaults.length_m if args.cz_length is None else args.cz_length
        exit_len = defaults.exit_length_m if args.exit_length is None else args.exit_length
        name = net.name.removesuffix(".net.xml")
        try:
            # as a run checks it (the default vehicle): an approach at least one vehicle
            # long, and long enough to stop on, or the junction upstream joins
            geom = load_geometry(net, junctions or (), length, exit_len, name=str(net),
                                 min_approach_m=Vehicle().length_m,
                                 stop_decel=-float(Vehicle().u_min_weakest))
        except UserError as exc:
            if junctions is None and "set cz.junctions" in str(exc):
                raise UserError(f"{exc} (inspect: --junctions J1,J2)") from None
            raise
    else:
        over = {}
        if junctions is not None:
            over["cz.junctions"] = list(junctions)
        if args.cz_length is not None:
            over["cz.length_m"] = args.cz_length
        if args.exit_length is not None:
            over["cz.exit_length_m"] = args.exit_length
        sc = load_scenario(target, over)
        name = sc.name
        from ocbf_traffic.cosim.runner import geometry_of

        geom = geometry_of(sc)
    out = Path(args.out) if args.out else Path("results") / f"inspect-{name}"
    from ocbf_traffic.cosim.runner import prepare_out

    prepare_out(out)
    d = describe(geom)
    print_zone(d)
    write_json_atomic(d, out / "cz.json")
    draw(geom, out / "cz.png")
    if len(geom.zones) > 1:
        draw_zones(geom, out / "zones.png")
        print(f"wrote {out / 'cz.png'}, {out / 'zones.png'} and {out / 'cz.json'}")
    else:
        print(f"wrote {out / 'cz.png'} and {out / 'cz.json'}")
    return 0


