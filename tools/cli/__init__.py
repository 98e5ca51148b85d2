"""The ``scara`` command: one console script, one module per subcommand.

Each module in ``SUBCOMMANDS`` exposes ``register(subparsers)`` which adds its parser and sets
``func`` to a callable taking the parsed args and returning an exit code.  The command's name is
the module's (``diagnose_io`` is ``diagnose-io``).  ``main`` imports only the module of the
command it runs (``scara --help`` lists the others from their docstrings without importing them),
so a command does not pay for every other command's libraries at start-up.
"""

from __future__ import annotations

import argparse
import ast
import importlib
import importlib.util
import sys

from tools.blas import limit_blas_threads

limit_blas_threads()  # before any command module loads numpy

from tools import __version__  # noqa: E402
from tools.errors import UserError  # noqa: E402

SUBCOMMANDS = [
    "tools.cli.table2",
    "tools.cli.frontier",
    "tools.cli.paperfit",
    "tools.cli.figures",
    "tools.cli.model",
    "tools.cli.bench",
    "tools.cli.run",
    "tools.cli.stops",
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


def command_name(module: str) -> str:
    return module.rsplit(".", 1)[1].replace("_", "-")


def summary(module: str) -> str:
    """The first line of a command module's docstring, read without importing the module."""
    spec = importlib.util.find_spec(module)
    if spec is None or spec.origin is None:
        return ""
    with open(spec.origin, encoding="utf-8") as fh:
        doc = ast.get_docstring(ast.parse(fh.read())) or ""
    first = doc.split("\n\n")[0].replace("\n", " ")
    return first.split(":", 1)[1].strip() if first.startswith("``scara") and ":" in first else first


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """The parser of every command (``only=None``) or of the command ``only`` alone, the others
    listed by name and summary (``only=""``: none imported)."""
    parser = argparse.ArgumentParser(
        prog="scara",
        description="Belt-driven SCARA motion control, simulation and vibration analysis.",
    )
    parser.add_argument("--version", action="version", version=f"scara-vibration {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for module in SUBCOMMANDS:
        if only is None or command_name(module) == only:
            importlib.import_module(module).register(sub)
        else:
            sub.add_parser(command_name(module), help=summary(module).replace("%", "%%"))
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    chosen = next((a for a in argv if not a.startswith("-")), "")
    known = {command_name(m) for m in SUBCOMMANDS}
    parser = build_parser(only=chosen if chosen in known else "")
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
