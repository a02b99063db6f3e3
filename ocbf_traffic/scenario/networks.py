"""Build the three SUMO networks from their plain-XML sources with netconvert.

Each network lives in ``networks/<name>/`` as ``<name>.nod.xml``, ``<name>.edg.xml`` and
``<name>.con.xml`` (written by ``networks/make_plain_xml.py``) plus the generated, committed
``<name>.net.xml``. netconvert runs with the sources' folder as working directory and
relative file names, so the configuration it echoes into the net's header comment does not
depend on where the checkout lives; the header still carries a date and SUMO's version,
which is why :func:`strip_header` exists for comparisons.

:func:`build_variant` writes and builds a variant with longer approach lanes (same node and
edge ids, same junction) into any folder; ``ocbf-traffic bench`` uses it for control zones
longer than the committed approaches allow.
"""

from __future__ import annotations

import importlib.util
import math
import os
import re
import subprocess
from collections.abc import Sequence
from pathlib import Path

from ocbf_traffic.errors import UserError
from ocbf_traffic.paths import NETWORKS_DIR

NETWORK_NAMES: tuple[str, ...] = ("merging", "roundabout", "intersection")

#: Options shared by all builds. Why each:
#: - offset.disable-normalization: keep the sources' coordinates (junction at the origin)
#: - output.original-names false: no source-name params in the output (smaller, stable)
#: - no-turnarounds: no U-turn connections (the .con.xml lists every wanted connection)
#: - junctions.internal-link-detail 10: smoother internal-lane curves, so crossing points
#:   computed from shapes move less with the sampling
_COMMON_OPTIONS: tuple[str, ...] = (
    "--offset.disable-normalization", "true",
    "--output.original-names", "false",
    "--no-turnarounds", "true",
    "--junctions.internal-link-detail", "10",
)

#: netconvert warnings that mean the net is not what the sources describe
_FATAL_WARNING = re.compile(
    r"(could not|not be|unknown|removed|dropped|discard|invalid|ignor|unconnected|no connection"
    r"|not connected|not known|does not exist|missing|overlap|failed)",
    re.IGNORECASE,
)

_HEADER = re.compile(r"<!--.*?-->\s*", re.DOTALL)


class NetworkBuildError(UserError):
    """netconvert failed (or warned about something that matters) for one network."""


def netconvert_binary() -> Path:
    """The netconvert executable shipped in the ``eclipse-sumo`` wheel."""
    import sumo

    exe = Path(sumo.SUMO_HOME) / "bin" / "netconvert"
    if not exe.exists():
        raise UserError(f"netconvert not found at {exe}; install the 'eclipse-sumo' package")
    return exe


def net_file(name: str, networks_dir: Path | None = None) -> Path:
    """Path of the generated ``<name>.net.xml`` (checked name, file need not exist)."""
    _check_names([name])
    return (networks_dir or NETWORKS_DIR) / name / f"{name}.net.xml"


def strip_header(text: str) -> str:
    """The net XML without its first comment (netconvert's date/version/config header).

    The committed net and a fresh build are compared on this: everything else, including
    every coordinate and length, must match byte for byte.
    """
    start = text.find("<!--")
    if start < 0:
        return text
    return text[:start] + _HEADER.sub("", text[start:], count=1)


def _check_names(names: Sequence[str]) -> None:
    unknown = [n for n in names if n not in NETWORK_NAMES]
    if unknown:
        raise UserError(
            f"unknown network {', '.join(repr(n) for n in unknown)}; "
            f"allowed: {', '.join(NETWORK_NAMES)}"
        )


def build(name: str, source_dir: Path | None = None, out_dir: Path | None = None) -> Path:
    """Run netconvert for one network and return the written ``<name>.net.xml``.

    ``source_dir`` holds the plain XML (default ``networks/<name>``), ``out_dir`` receives
    the net (default: ``source_dir``). The net is written to a temporary file in ``out_dir``
    and renamed only on success, so a failed build never leaves a broken net behind.
    Raises :class:`NetworkBuildError` with netconvert's messages on failure or on a
    warning matching a dropped/unknown/invalid element.
    """
    _check_names([name])
    src = (source_dir or NETWORKS_DIR / name).resolve()
    dst_dir = (out_dir or src).resolve()
    sources = [src / f"{name}.{kind}.xml" for kind in ("nod", "edg", "con")]
    missing = [str(p) for p in sources if not p.exists()]
    if missing:
        raise NetworkBuildError(f"network {name!r}: missing source file(s) {', '.join(missing)}")
    dst_dir.mkdir(parents=True, exist_ok=True)
    target = dst_dir / f"{name}.net.xml"
    # a fixed temporary name (not mkstemp's random one): netconvert echoes it in the header
    tmp = dst_dir / f"{name}.net.xml.part"
    exe = netconvert_binary()
    import sumo

    env = dict(os.environ, SUMO_HOME=sumo.SUMO_HOME)
    cmd = [
        str(exe),
        "--node-files", sources[0].name,
        "--edge-files", sources[1].name,
        "--connection-files", sources[2].name,
        *_COMMON_OPTIONS,
        # relative to the sources' folder when possible, so the header is location-free
        "--output-file", os.path.relpath(tmp, src),
    ]
    try:
        proc = subprocess.run(cmd, cwd=src, env=env, capture_output=True, text=True, check=False)
        messages = [ln.strip() for ln in (proc.stderr + proc.stdout).splitlines() if ln.strip()]
        errors = [ln for ln in messages if ln.startswith("Error")]
        bad_warnings = [
            ln for ln in messages if ln.startswith("Warning") and _FATAL_WARNING.search(ln)
        ]
        if proc.returncode != 0 or errors or bad_warnings:
            detail = errors + bad_warnings or messages or [f"exit code {proc.returncode}"]
            raise NetworkBuildError(
                f"netconvert failed for network {name!r} (sources in {src}):\n"
                + "\n".join(detail)
            )
        os.replace(tmp, target)
    finally:
        tmp.unlink(missing_ok=True)
    return target


def build_all(names: list[str] | None = None, out_root: Path | None = None) -> list[Path]:
    """Build the named networks (default all three) and return the written net files.

    ``out_root`` (default ``NETWORKS_DIR``) receives ``<name>/<name>.net.xml``; the sources
    are always read from ``NETWORKS_DIR/<name>``. Unknown names raise :class:`UserError`
    before anything is built.
    """
    selected = list(names) if names else list(NETWORK_NAMES)
    _check_names(selected)
    built = []
    for name in selected:
        out_dir = None if out_root is None else Path(out_root) / name
        built.append(build(name, out_dir=out_dir))
    return built


def _plain_xml_writer():
    """``networks/make_plain_xml.py`` as a module (it lives beside the nets, not in the
    package)."""
    path = NETWORKS_DIR / "make_plain_xml.py"
    spec = importlib.util.spec_from_file_location("_ocbf_make_plain_xml", path)
    if spec is None or spec.loader is None or not path.exists():
        raise UserError(f"network source writer {path} not found")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def default_approach_m(name: str) -> float:
    """Length (m) of the committed network's approach lanes (as laid out by the writer)."""
    _check_names([name])
    return float(_plain_xml_writer().APPROACH[name])


def build_variant(name: str, approach_m: float, out_root: Path) -> Path:
    """Write and build ``name`` with approach lanes of ``approach_m`` metres.

    The plain XML goes to ``out_root/<name>/`` (from ``networks/make_plain_xml.py``), and
    netconvert builds ``out_root/<name>/<name>.net.xml`` with the options of the committed
    nets (:func:`build`, which raises :class:`NetworkBuildError` on netconvert errors).
    Node and edge ids, the junction, internal lanes and exits are those of the committed
    net; only the approach edges are longer (or shorter). Returns the net file.
    """
    _check_names([name])
    if not (isinstance(approach_m, int | float) and math.isfinite(approach_m)
            and 50.0 <= approach_m <= 10000.0):
        raise UserError(f"approach length {approach_m!r} m of network {name!r}: expected a "
                        "number in [50, 10000]")
    src = Path(out_root).resolve() / name
    _plain_xml_writer().write(name, src, float(approach_m))
    return build(name, source_dir=src)
