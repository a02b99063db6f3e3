"""The ``ocbf-traffic`` command line.

Every subcommand lives in the module that owns its concern; this module only parses
arguments, dispatches, and turns :class:`UserError` into one line on stderr and exit code 2.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

from ocbf_traffic._version import __version__
from ocbf_traffic.errors import Interrupted, SumoError, UserError


def _cmd_scenarios(args: argparse.Namespace) -> int:
    from ocbf_traffic.scenario.config import list_scenarios, load_scenario

    for path in list_scenarios():
        sc = load_scenario(str(path))
        print(f"{path.stem:<14} {sc.description}")
    return 0


def _cmd_run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from ocbf_traffic.scenario.config import load_scenario

    # The scenario is checked before the loop's modules load (numba, pandas: about 1 s),
    # so that a refusal is immediate.
    sc = load_scenario(args.scenario, args.set, controller=args.controller,
                       duration=args.duration, seed=args.seed)
    out = Path(args.out) if args.out else Path("results") / f"{sc.name}-{sc.controller}-s{sc.seed}"
    from ocbf_traffic.cosim.runner import geometry_of, run
    from ocbf_traffic.study import report

    zone = geometry_of(sc).zone
    short = [a for a in zone.approaches if a.shortened]
    if short:
        print(f"ocbf-traffic: note: {len(short)} of {len(zone.approaches)} approaches are "
              f"shorter than cz.length_m = {sc.cz.length_m:g} ({short[0].shortened}; "
              "`ocbf-traffic inspect` shows them, run.json lists them)", file=sys.stderr)
    summary = run(sc, out, progress=sys.stderr.isatty() and not args.no_progress,
                  gui=args.gui, gui_delay_ms=args.gui_delay_ms,
                  screenshot=Path(args.gui_screenshot) if args.gui_screenshot else None)
    report.print_summary(summary, out)
    return 0


def _add_scenario_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("scenario", help="scenario name (see `ocbf-traffic scenarios`) or .toml path")
    p.add_argument("--duration", type=float, help="simulated seconds (default: the scenario's)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override any scenario key, e.g. --set ocbf.phi=1.5 (repeatable)")


#: The marks around the generated table in a Markdown file (``ocbf-traffic keys --write``).
KEYS_BEGIN, KEYS_END = "<!-- keys:begin -->", "<!-- keys:end -->"


def _cmd_keys(args: argparse.Namespace) -> int:
    from ocbf_traffic.scenario.config import keys_markdown

    if args.write is None:
        print(keys_markdown(), end="")
        return 0
    from pathlib import Path

    from ocbf_traffic.atomic import write_text_atomic

    path = Path(args.write)
    try:
        text = path.read_text()
    except OSError as exc:
        raise UserError(f"keys --write {path}: cannot read it ({exc.strerror})") from None
    begin, end = text.find(KEYS_BEGIN), text.find(KEYS_END)
    if begin < 0 or end < begin:
        raise UserError(f"keys --write {path}: no {KEYS_BEGIN} ... {KEYS_END} block in it "
                        "(the table goes between the two marks, each on a line of its own)")
    head = text[:begin + len(KEYS_BEGIN)]
    write_text_atomic(f"{head}\n\n{keys_markdown()}\n{text[end:]}", path)
    print(f"wrote the keys table into {path}")
    return 0


def _args_keys(p: argparse.ArgumentParser) -> None:
    p.add_argument("--write", metavar="PATH",
                   help="replace the table between <!-- keys:begin --> and <!-- keys:end --> "
                        "in the Markdown file PATH (docs/configuration.md) instead of printing")
    p.set_defaults(func=_cmd_keys)


def _cmd_build_networks(args: argparse.Namespace) -> int:
    from ocbf_traffic.scenario import networks

    for path in networks.build_all(args.names or None):
        print(f"built {path}")
    return 0


def _cmd_diff(args: argparse.Namespace) -> int:
    from ocbf_traffic.study.results import OPTIONAL_TABLES, TABLES, diff_runs

    for name, value in (("--rtol", args.rtol), ("--atol", args.atol)):
        if not value >= 0:
            raise UserError(f"{name} {value}: must be >= 0")
    diff = diff_runs(args.run_a, args.run_b, rtol=args.rtol, atol=args.atol)
    tol = "to the last bit" if args.rtol == args.atol == 0 else (
        f"within atol {args.atol:g} + rtol {args.rtol:g}")
    if diff.empty:
        tables = [t for t in TABLES if t not in OPTIONAL_TABLES
                  or (Path(args.run_a) / f"{t}.parquet").is_file()]
        print(f"{args.run_a} and {args.run_b}: the same results {tol} "
              f"({', '.join(tables)}; timing columns left out)")
        return 0
    print(f"{args.run_a} and {args.run_b} differ ({tol}):")
    print(diff.to_string(index=False))
    return 1


def _cmd_acc(args: argparse.Namespace) -> int:
    from ocbf_traffic.cases import acc

    return acc.run_cli(args)


def _refuse_gui(p: argparse.ArgumentParser) -> None:
    """``--gui`` on a command of many runs: refused with one line (exit 2)."""
    p.add_argument("--gui", action="store_true", help=argparse.SUPPRESS)


def _args_run(p: argparse.ArgumentParser) -> None:
    _add_scenario_options(p)
    p.add_argument("--controller", choices=["ocbf", "sumo"],
                   help="ocbf (default) or sumo (SUMO's own Krauss car-following)")
    p.add_argument("--seed", type=int, help="seed of demand and SUMO (default: the scenario's)")
    p.add_argument("--out", help="output folder (default: results/<scenario>-<controller>-s<seed>)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--gui", action="store_true",
                   help="watch the run live in sumo-gui (needs a display; same outputs)")
    p.add_argument("--gui-delay-ms", type=float, default=0.0, metavar="MS",
                   help="with --gui: wait MS milliseconds per step (default 0)")
    p.add_argument("--gui-screenshot", metavar="FILE.png",
                   help="with --gui: save the view at the end of the run")
    p.set_defaults(func=_cmd_run)


def _args_build_networks(p: argparse.ArgumentParser) -> None:
    p.add_argument("names", nargs="*", help="networks to build (default: all)")
    p.set_defaults(func=_cmd_build_networks)


def _args_diff(p: argparse.ArgumentParser) -> None:
    p.add_argument("run_a")
    p.add_argument("run_b")
    p.add_argument("--rtol", type=float, default=0.0, help="relative tolerance (default 0)")
    p.add_argument("--atol", type=float, default=0.0, help="absolute tolerance (default 0)")
    p.set_defaults(func=_cmd_diff)


def _args_inspect(p: argparse.ArgumentParser) -> None:
    from ocbf_traffic.study import zone

    zone.add_arguments(p)
    p.set_defaults(func=zone.cmd_inspect)


def _args_animate(p: argparse.ArgumentParser) -> None:
    from ocbf_traffic.study import animate

    animate.add_arguments(p)
    p.set_defaults(func=animate.cmd_animate)


def _args_acc(p: argparse.ArgumentParser) -> None:
    from ocbf_traffic.cases import acc

    acc.add_arguments(p)
    p.set_defaults(func=_cmd_acc)


def _args_compare(p: argparse.ArgumentParser) -> None:
    from ocbf_traffic.study import compare

    compare.add_arguments(p)
    _refuse_gui(p)
    p.set_defaults(func=compare.cmd_compare)


def _args_sweep(p: argparse.ArgumentParser) -> None:
    from ocbf_traffic.study import sweep

    sweep.add_arguments(p)
    _refuse_gui(p)
    p.set_defaults(func=sweep.cmd_sweep)


def _args_suite(p: argparse.ArgumentParser) -> None:
    from ocbf_traffic.study import suite

    suite.add_arguments(p)
    p.set_defaults(func=suite.cmd_suite)


def _args_bench(p: argparse.ArgumentParser) -> None:
    from ocbf_traffic.study import bench

    bench.add_arguments(p)
    p.set_defaults(func=bench.cmd_bench)


#: The subcommands in the order ``--help`` lists them: (name, help, what adds its arguments).
COMMANDS: tuple[tuple[str, str, Callable[[argparse.ArgumentParser], None]], ...] = (
    ("scenarios", "list the scenarios", lambda p: p.set_defaults(func=_cmd_scenarios)),
    ("run", "run one scenario and print its summary", _args_run),
    ("keys", "every scenario key with default, range and source (Markdown)", _args_keys),
    ("build-networks", "regenerate the SUMO networks with netconvert", _args_build_networks),
    ("diff", "compare two run folders value for value (exit 1 if they differ)", _args_diff),
    ("inspect", "the control zone of a scenario or a SUMO net: printed, cz.png and cz.json",
     _args_inspect),
    ("animate", "a recorded run as a top-down animation (GIF or MP4)", _args_animate),
    ("acc", "the book's adaptive cruise control case study (Sect. 4.3)", _args_acc),
    ("compare", "OCBF vs SUMO default on identical traffic, over seeds", _args_compare),
    ("sweep", "run a parameter sweep file (local processes or dask)", _args_sweep),
    ("suite", "every signalised junction of a map as its own CZ, both arms (a sweep)",
     _args_suite),
    ("bench", "cost per vehicle-step of both arms, split, TraCI, memory", _args_bench),
)


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The parser of every subcommand; with ``command``, the arguments of that one only
    (the others listed by name and help): each subcommand's module, and what it imports
    (matplotlib, scipy), is imported only to parse its own command line, about 0.7 s of
    every run's start-up otherwise."""
    parser = argparse.ArgumentParser(
        prog="ocbf-traffic",
        description="OCBF coordination of connected automated vehicles, co-simulated with SUMO.",
    )
    parser.add_argument("--version", action="version", version=f"ocbf-traffic {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, text, add in COMMANDS:
        p = sub.add_parser(name, help=text)
        if command is None or command == name:
            add(p)
    return parser


def _command_of(argv: Sequence[str]) -> str | None:
    """The subcommand ``argv`` names (its first word that is one), None if none."""
    names = {name for name, _, _ in COMMANDS}
    return next((a for a in argv if a in names), None)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the console script; returns the process exit code."""
    argv = sys.argv[1:] if argv is None else list(argv)
    command = _command_of(argv)
    # A command's options are parsed by the parser of all of them if it names none.
    parser = build_parser(command)
    args = parser.parse_args(argv)
    try:
        if args.command in ("compare", "sweep") and args.gui:
            raise UserError(f"{args.command} --gui: {args.command} runs many processes at once; "
                            "watch one run with: ocbf-traffic run SCENARIO --gui")
        return int(args.func(args) or 0)
    except UserError as exc:
        print(f"ocbf-traffic: error: {exc}", file=sys.stderr)
        return 2
    except SumoError as exc:
        print(f"ocbf-traffic: SUMO error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("ocbf-traffic: interrupted (SIGINT); partial outputs were kept", file=sys.stderr)
        return 130
    except Interrupted as exc:
        print(f"ocbf-traffic: interrupted ({exc}); partial outputs were kept", file=sys.stderr)
        return 143


if __name__ == "__main__":
    sys.exit(main())
