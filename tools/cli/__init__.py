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
from tools.malloc import keep_freed_memory

limit_blas_threads()  # before any command module loads numpy
keep_freed_memory()  # large arrays freed are reused, not faulted in again

from tools import __version__, logs  # noqa: E402
from tools.errors import UserError  # noqa: E402
from tools.extras import missing_extra  # noqa: E402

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
    parser.add_argument(
        "-v",
        "--verbose",
        action="count",
        default=0,
        help="log more on standard error: -v what the links and runners do (link opened, PDO "
        "mapping, retries, fault latched), -vv their details and the protocol libraries' notes, "
        "-vvv everything (also after the command: scara run -v ...)",
    )
    parser.add_argument(
        "-q",
        "--quiet",
        dest="log_quiet",
        action="store_true",
        help="log errors only, and no progress lines",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for module in SUBCOMMANDS:
        if only is None or command_name(module) == only:
            importlib.import_module(module).register(sub)
        else:
            sub.add_parser(command_name(module), help=summary(module).replace("%", "%%"))
    for command in sub.choices.values():  # -v after the command too
        if "-v" not in command._option_string_actions:  # noqa: SLF001
            command.add_argument(
                "-v", "--verbose", action="count", default=argparse.SUPPRESS, help="as scara -v"
            )
    return parser


def verbosity(args: argparse.Namespace) -> int:
    """-1 with -q, else the count of -v (``tools.logs``)."""
    return -1 if getattr(args, "log_quiet", False) else getattr(args, "verbose", 0)


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    chosen = next((a for a in argv if not a.startswith("-")), "")
    known = {command_name(m) for m in SUBCOMMANDS}
    try:
        parser = build_parser(only=chosen if chosen in known else "")
    except ImportError as exc:  # a command module that needs an extra, at import
        if (missing := missing_extra(exc)) is None:
            raise
        print(f"scara {chosen}: error: {missing}", file=sys.stderr)
        return 2
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    if args.log_quiet and hasattr(args, "quiet"):  # the command's own --quiet: no progress lines
        args.quiet = True
    try:
        with logs.configured(verbosity(args)):
            return int(args.func(args) or 0)
    except UserError as exc:
        print(f"scara {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except ImportError as exc:  # an extra's module reached past the command's own check
        if (missing := missing_extra(exc)) is None:
            raise
        print(f"scara {args.command}: error: {missing}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"scara {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
