"""The ``scara`` command: one console script, one module per subcommand.

Each module in ``SUBCOMMANDS`` exposes ``register(subparsers)`` which adds its parser and sets
``func`` to a callable taking the parsed args and returning an exit code.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from tools.errors import UserError

SUBCOMMANDS = [
    "tools.cli.table2",
    "tools.cli.frontier",
    "tools.cli.paperfit",
    "tools.cli.figures",
    "tools.cli.model",
    "tools.cli.bench",
    "tools.cli.run",
    "tools.cli.emulate",
    "tools.cli.replay",
    "tools.cli.compare",
    "tools.cli.calibrate",
    "tools.cli.diagnose_io",
    "tools.cli.record",
    "tools.cli.identify",
    "tools.cli.diagnose",
    "tools.cli.console",
]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="scara",
        description="Belt-driven SCARA motion control, simulation and vibration analysis.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in SUBCOMMANDS:
        importlib.import_module(name).register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except UserError as exc:
        print(f"scara {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"scara {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
