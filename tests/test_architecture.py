"""The package's shape: layers that import downwards only, no import circles, one SUMO module.

The import graph is read from the source files (nothing is imported), so a cycle through a
lazy import inside a function counts as much as one at the top of a module.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

from tests.conftest import ROOT

PACKAGE = ROOT / "ocbf_traffic"

#: Layers from the bottom up. A module may import its own layer's modules only within its
#: own subpackage, and any module of a lower layer; never a higher layer's. Layers of equal
#: rank (``cases`` and ``study``) do not import each other.
LAYERS = {
    "ocbf_traffic.errors": 0, "ocbf_traffic.paths": 0, "ocbf_traffic._version": 0,
    "ocbf_traffic.atomic": 0,     # the base: errors, data paths, the version, atomic files
    "ocbf_traffic.kernel_args": 0,  # and the compiled kernels' argument objects
    "ocbf_traffic.kernel_cache": 0,  # and numba's cache kept to the sources
    "ocbf_traffic.sim": 1,        # the SUMO session, network geometry, path coordinates
    "ocbf_traffic.scenario": 2,   # configuration, demand, the built-in networks
    "ocbf_traffic.control": 3,    # optimal control, CBFs, QP, coordinator, controller
    "ocbf_traffic.cosim": 4,      # the co-simulation: the step loop and its recorder
    "ocbf_traffic.cases": 5,      # the book's case studies
    "ocbf_traffic.study": 5,      # compare, sweep, suite, bench, plots, animations
    "ocbf_traffic.cli": 6, "ocbf_traffic": 6,   # the command line and the package's face
}


def module_name(path: Path) -> str:
    rel = path.relative_to(ROOT).with_suffix("")
    parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
    return ".".join(parts)


def modules() -> dict[str, Path]:
    return {module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}


def imports_of(name: str, path: Path, known: set[str]) -> set[str]:
    """Package modules imported anywhere in ``path`` (``from a import b`` counts ``a.b``
    where that is a module, else ``a``)."""
    is_pkg = path.name == "__init__.py"
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = name.split(".")
                base = base[: len(base) - node.level + (1 if is_pkg else 0)]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            targets = [f"{mod}.{a.name}" if f"{mod}.{a.name}" in known else mod
                       for a in node.names]
        else:
            continue
        for t in targets:
            # the innermost package module named by the import
            while t and t not in known:
                t = t.rpartition(".")[0]
            if t and t != name:
                out.add(t)
    return out


def graph() -> dict[str, set[str]]:
    mods = modules()
    known = set(mods)
    return {m: imports_of(m, p, known) for m, p in mods.items()}


def layer_of(mod: str) -> tuple[str, int] | None:
    """(layer key, rank) of ``mod``: the longest key of :data:`LAYERS` it falls under (the
    package itself only as ``ocbf_traffic``: a module beside the subpackages has none)."""
    keys = [k for k in LAYERS if mod == k or (k != "ocbf_traffic" and mod.startswith(k + "."))]
    if not keys:
        return None
    best = max(keys, key=len)
    return best, LAYERS[best]


def test_every_module_has_a_layer():
    assert [m for m in modules() if layer_of(m) is None] == []


def test_imports_go_down_the_layers():
    bad = []
    for mod, deps in graph().items():
        key, rank = layer_of(mod)
        for dep in deps:
            dkey, drank = layer_of(dep)
            if dkey == key or rank == LAYERS["ocbf_traffic"]:
                continue  # within one subpackage, or the top (cli, the package's face)
            if drank >= rank:
                bad.append(f"{mod} (layer {key}) imports {dep} (layer {dkey})")
    assert not bad, "\n".join(bad)


def test_no_import_cycles():
    g = graph()
    cycles: list[list[str]] = []
    state: dict[str, int] = {}  # 1 on the stack, 2 done
    stack: list[str] = []

    def visit(m: str) -> None:
        state[m] = 1
        stack.append(m)
        for d in sorted(g[m]):
            if state.get(d) == 1:
                cycles.append(stack[stack.index(d):] + [d])
            elif d not in state:
                visit(d)
        stack.pop()
        state[m] = 2

    for m in sorted(g):
        if m not in state:
            visit(m)
    assert not cycles, "\n".join(" -> ".join(c) for c in cycles)


def test_only_the_session_talks_to_sumo():
    talk = set()
    for mod, path in modules().items():
        for node in ast.walk(ast.parse(path.read_text())):
            names = ([a.name for a in node.names] if isinstance(node, ast.Import) else
                     [node.module or ""] if isinstance(node, ast.ImportFrom) else [])
            if any(n.split(".")[0] in ("libsumo", "traci") for n in names):
                talk.add(mod)
    assert talk == {"ocbf_traffic.sim.session"}


@pytest.mark.parametrize("src, expect", [
    ("import ocbf_traffic.sim.session\n", {"ocbf_traffic.sim.session"}),
    ("from ocbf_traffic.control import qp\n", {"ocbf_traffic.control.qp"}),
    ("from ..sim.traffic import PathTable\n", {"ocbf_traffic.sim.traffic"}),
    ("def f():\n    from ocbf_traffic.cosim.runner import run\n", {"ocbf_traffic.cosim.runner"}),
])
def test_the_graph_sees_every_kind_of_import(tmp_path, src, expect):
    """The checker itself: absolute, relative and lazy (in-function) imports all count."""
    known = {"ocbf_traffic", "ocbf_traffic.sim", "ocbf_traffic.sim.session",
             "ocbf_traffic.sim.traffic", "ocbf_traffic.control", "ocbf_traffic.control.qp",
             "ocbf_traffic.cosim.runner", "ocbf_traffic.control.x"}
    f = tmp_path / "x.py"
    f.write_text(src)
    assert imports_of("ocbf_traffic.control.x", f, known) == expect
