"""Junctions built with SUMO's own tools, for the test suite and the bench.

Real junctions are not our drawings: these are made the way users make theirs, by
``netgenerate`` (grids, spiders) and ``netconvert`` (plain XML with its guessing options:
roundabouts, joined clusters, internal junctions for left turns that wait inside), never
edited by hand afterwards. Each builder writes ``<name>.net.xml`` into a folder and returns
a :class:`Junction`: the net and the ids OCBF coordinates.

- ``t`` (netconvert, 3 nodes): a T-junction, one lane per direction, a priority road.
- ``merge_upstream`` (netconvert, 6 nodes): a T-junction whose west approach is fed by a
  merge node 60 m upstream.
- ``cross2`` (netgenerate grid 3x3): 4 arms, two-lane approaches with shared lanes
  (right+through, through+left), internal junctions for the left turns.
- ``spider5`` (netgenerate spider): 5 arms, two lanes each.
- ``cluster`` (netconvert --junctions.join): a dual carriageway crossing a road, two
  nodes 12 m apart joined into one cluster.
- ``pair`` (netgenerate grid 4x3): a CZ of two adjacent junctions 150 m apart.
- ``roundabout2`` (netconvert --roundabouts.guess and a connection file): a two-lane ring
  of 4 nodes, 4 two-lane arms, lanes kept from entry to exit.
- ``city`` (netgenerate grid 5x5): a real-size signalised junction (3 lanes, traffic
  lights) inside a grid (the bench).
"""

from __future__ import annotations

import math
import os
import subprocess
from dataclasses import dataclass
from pathlib import Path

from ocbf_traffic.errors import UserError


@dataclass(frozen=True)
class Junction:
    """A generated net and the junctions of its CZ."""

    name: str
    net_file: Path
    junctions: tuple[str, ...]
    cz_length_m: float


def _sumo_tool(name: str) -> Path:
    import sumo

    exe = Path(sumo.SUMO_HOME) / "bin" / name
    if not exe.exists():
        raise UserError(f"{name} not found at {exe}; install the 'eclipse-sumo' package")
    return exe


def _run(tool: str, args: list[str], cwd: Path) -> None:
    import sumo

    env = dict(os.environ, SUMO_HOME=sumo.SUMO_HOME)
    proc = subprocess.run([str(_sumo_tool(tool)), *args], cwd=cwd, env=env,
                          capture_output=True, text=True, check=False)
    errors = [ln for ln in (proc.stderr + proc.stdout).splitlines() if ln.startswith("Error")]
    if proc.returncode != 0 or errors:
        raise UserError(f"{tool} failed in {cwd}: " + " | ".join(errors or [proc.stderr.strip()]))


#: Options of every build: no U-turn connections, smooth internal lanes.
_COMMON = ["--no-turnarounds", "true", "--junctions.internal-link-detail", "10",
           "--output.original-names", "false"]


def _plain(folder: Path, name: str, nodes: list[tuple], edges: list[tuple],
           options: list[str]) -> Path:
    """netconvert from plain XML: nodes (id, x, y[, type]), edges (id, from, to, lanes,
    speed[, priority[, shape]])."""
    folder.mkdir(parents=True, exist_ok=True)
    nod = ["<nodes>"] + [
        f'  <node id="{n[0]}" x="{n[1]:.2f}" y="{n[2]:.2f}"'
        + (f' type="{n[3]}"' if len(n) > 3 else "") + "/>" for n in nodes] + ["</nodes>"]
    edg = ["<edges>"] + [
        f'  <edge id="{e[0]}" from="{e[1]}" to="{e[2]}" numLanes="{e[3]}" speed="{e[4]}"'
        + (f' priority="{e[5]}"' if len(e) > 5 else "")
        + (f' shape="{e[6]}"' if len(e) > 6 else "") + "/>" for e in edges] + ["</edges>"]
    (folder / f"{name}.nod.xml").write_text("\n".join(nod) + "\n")
    (folder / f"{name}.edg.xml").write_text("\n".join(edg) + "\n")
    out = f"{name}.net.xml"
    _run("netconvert", ["--node-files", f"{name}.nod.xml", "--edge-files", f"{name}.edg.xml",
                        *_COMMON, *options, "-o", out], folder)
    return folder / out


def _two_way(a: str, b: str, lanes: int, speed: float, priority: int = 1) -> list[tuple]:
    return [(f"{a}{b}", a, b, lanes, speed, priority), (f"{b}{a}", b, a, lanes, speed, priority)]


def t_junction(folder: Path) -> Junction:
    nodes = [("C", 0, 0, "priority"), ("W", -250, 0), ("E", 250, 0), ("S", 0, -250)]
    edges = (_two_way("W", "C", 1, 13.89, 2) + _two_way("C", "E", 1, 13.89, 2)
             + _two_way("S", "C", 1, 13.89, 1))
    return Junction("t", _plain(folder, "t", nodes, edges, []), ("C",), 200.0)


def merge_upstream(folder: Path) -> Junction:
    """A T-junction whose west approach is fed by a merge node 60 m upstream (two roads
    join there): the CZ goes on through the merge, whose merging point becomes a CP."""
    nodes = [("C", 0, 0, "priority"), ("M", -60, 0, "priority"), ("W1", -300, 40),
             ("W2", -300, -40), ("E", 250, 0), ("S", 0, -250)]
    edges = [("W1M", "W1", "M", 1, 13.89, 2), ("W2M", "W2", "M", 1, 13.89, 1),
             ("MC", "M", "C", 1, 13.89, 2), ("CW", "C", "W1", 1, 13.89, 2),
             *_two_way("C", "E", 1, 13.89, 2), *_two_way("S", "C", 1, 13.89, 1)]
    return Junction("merge_upstream", _plain(folder, "merge_upstream", nodes, edges, []),
                    ("C",), 150.0)


def cross2(folder: Path) -> Junction:
    folder.mkdir(parents=True, exist_ok=True)
    _run("netgenerate", ["--grid", "--grid.number", "3", "--grid.length", "300",
                         "--default.lanenumber", "2", "-j", "priority", *_COMMON,
                         "-o", "cross2.net.xml"], folder)
    return Junction("cross2", folder / "cross2.net.xml", ("B1",), 200.0)


def spider5(folder: Path) -> Junction:
    folder.mkdir(parents=True, exist_ok=True)
    _run("netgenerate", ["--spider", "--spider.arm-number", "5", "--spider.circle-number",
                         "1", "--spider.space-radius", "300", "--default.lanenumber", "2",
                         "-j", "priority", *_COMMON, "-o", "spider5.net.xml"], folder)
    return Junction("spider5", folder / "spider5.net.xml", ("A1",), 200.0)


def cluster(folder: Path) -> Junction:
    # a dual carriageway (N->S and S->N 12 m apart) crossing a two-way road: two nodes that
    # netconvert joins into one cluster
    nodes = [("Ja", -6, 0, "priority"), ("Jb", 6, 0, "priority"), ("N1", -6, 250),
             ("S1", -6, -250), ("N2", 6, 250), ("S2", 6, -250), ("W", -250, 0),
             ("E", 250, 0)]
    edges = [("N1Ja", "N1", "Ja", 2, 13.89, 2), ("JaS1", "Ja", "S1", 2, 13.89, 2),
             ("S2Jb", "S2", "Jb", 2, 13.89, 2), ("JbN2", "Jb", "N2", 2, 13.89, 2),
             *_two_way("W", "Ja", 1, 13.89, 1), *_two_way("Ja", "Jb", 1, 13.89, 1),
             *_two_way("Jb", "E", 1, 13.89, 1)]
    net = _plain(folder, "cluster", nodes, edges, ["--junctions.join", "true",
                                                   "--junctions.join-dist", "20"])
    return Junction("cluster", net, (_cluster_id(net),), 200.0)


def _cluster_id(net_file: Path) -> str:
    import sumolib

    net = sumolib.net.readNet(str(net_file))
    ids = [n.getID() for n in net.getNodes() if n.getID().startswith("cluster")]
    if len(ids) != 1:
        raise UserError(f"{net_file}: expected one joined cluster, found {ids}")
    return ids[0]


def pair(folder: Path) -> Junction:
    folder.mkdir(parents=True, exist_ok=True)
    _run("netgenerate", ["--grid", "--grid.x-number", "4", "--grid.y-number", "3",
                         "--grid.x-length", "150", "--grid.y-length", "300",
                         "--default.lanenumber", "1", "-j", "priority", *_COMMON,
                         "-o", "pair.net.xml"], folder)
    return Junction("pair", folder / "pair.net.xml", ("B1", "C1"), 200.0)


def roundabout2(folder: Path, radius: float = 30.0) -> Junction:
    """A two-lane ring, counter-clockwise, guessed as a roundabout by netconvert, with lane
    discipline written in a connection file (a vehicle keeps its lane from entry to exit:
    under OCBF nobody changes lanes): the right lane of an arm enters the outer ring lane
    and leaves at any exit by the exit's right lane; the left lane, the inner ring lane and
    the exit's left lane (crossing the outer ring lane there)."""
    ring = ["RE", "RN", "RW", "RS"]
    arms = {"RE": ("E", 0.0), "RN": ("N", 90.0), "RW": ("W", 180.0), "RS": ("S", 270.0)}
    nodes, edges, cons = [], [], []
    for i, r in enumerate(ring):
        arm, deg = arms[r]
        a = math.radians(deg)
        nodes.append((r, radius * math.cos(a), radius * math.sin(a), "priority"))
        nodes.append((arm, 280 * math.cos(a), 280 * math.sin(a)))
        edges += _two_way(arm, r, 2, 13.89, 1)
        nxt, prev = ring[(i + 1) % 4], ring[(i - 1) % 4]
        arc = " ".join(f"{radius * math.cos(a + k * math.pi / 16):.2f},"
                       f"{radius * math.sin(a + k * math.pi / 16):.2f}" for k in range(9))
        edges.append((f"{r}{nxt}", r, nxt, 2, 11.0, 2, arc))
        for lane in (0, 1):
            cons += [(f"{prev}{r}", f"{r}{arm}", lane, lane),   # leave the ring
                     (f"{prev}{r}", f"{r}{nxt}", lane, lane),   # go on round
                     (f"{arm}{r}", f"{r}{nxt}", lane, lane)]    # enter
    folder.mkdir(parents=True, exist_ok=True)
    con = ["<connections>"] + [
        f'  <connection from="{f}" to="{t}" fromLane="{a}" toLane="{b}"/>'
        for f, t, a, b in cons] + ["</connections>"]
    (folder / "roundabout2.con.xml").write_text("\n".join(con) + "\n")
    net = _plain(folder, "roundabout2", nodes, edges,
                 ["--roundabouts.guess", "true", "--connection-files", "roundabout2.con.xml"])
    return Junction("roundabout2", net, tuple(ring), 200.0)


def city(folder: Path) -> Junction:
    folder.mkdir(parents=True, exist_ok=True)
    _run("netgenerate", ["--grid", "--grid.number", "5", "--grid.length", "400",
                         "--default.lanenumber", "3", "-j", "traffic_light",
                         "--tls.default-type", "static", *_COMMON, "-o", "city.net.xml"],
         folder)
    return Junction("city", folder / "city.net.xml", ("C2",), 300.0)


def random_net(folder: Path, seed: int) -> Path:
    """A random network (netgenerate --rand, 60 iterations, one to two lanes per edge,
    priority junctions): junctions nobody here drew or chose. Returns the net file."""
    folder.mkdir(parents=True, exist_ok=True)
    name = f"rand{seed}.net.xml"
    _run("netgenerate", ["--rand", "--rand.iterations", "60", "--seed", str(seed),
                         "--default.lanenumber", "2", "--rand.random-lanenumber", "true",
                         *_COMMON, "-o", name], folder)
    return folder / name


BUILDERS = {"t": t_junction, "merge_upstream": merge_upstream, "cross2": cross2,
            "spider5": spider5, "cluster": cluster, "pair": pair, "roundabout2": roundabout2,
            "city": city}


def build(name: str, folder: Path) -> Junction:
    """Build the junction ``name`` (see the module's table) into ``folder/<name>/``."""
    if name not in BUILDERS:
        raise UserError(f"unknown junction {name!r}; allowed: {', '.join(BUILDERS)}")
    return BUILDERS[name](Path(folder) / name)
