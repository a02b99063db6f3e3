"""The ``ocbf-traffic`` command line.

Every subcommand lives in the module that owns its concern; this module only parses
arguments, dispatches, and turns :class:`UserError` into one line on stderr and exit code 2.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from ocbf_traffic import __version__
from ocbf_traffic.errors import UserError


def _cmd_build_networks(args: argparse.Namespace) -> int:
    from ocbf_traffic import networks

    for path in networks.build_all(args.names or None):
        print(f"built {path}")
    return 0


def _cmd_acc(args: argparse.Namespace) -> int:
    from ocbf_traffic import acc

    return acc.run_cli(args)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="ocbf-traffic",
        description="OCBF coordination of connected automated vehicles, co-simulated with SUMO.",
    )
    parser.add_argument("--version", action="version", version=f"ocbf-traffic {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser("build-networks", help="regenerate the SUMO networks with netconvert")
    p.add_argument("names", nargs="*", help="networks to build (default: all)")
    p.set_defaults(func=_cmd_build_networks)

    p = sub.add_parser("acc", help="the book's adaptive cruise control case study (Sect. 4.3)")
    from ocbf_traffic import acc

    acc.add_arguments(p)
    p.set_defaults(func=_cmd_acc)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the console script; returns the process exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except UserError as exc:
        print(f"ocbf-traffic: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("ocbf-traffic: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
