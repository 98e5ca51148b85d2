"""The package's optional parts (its extras, pyproject.toml) and the one-line refusal when one is missing.

A controller on a cell installs the core (the firmware, the links, the simulator, the analysis);
the tuning console, the plots and the peer system-identification packages are extras, so that a
cell does not pull a TUI.  A command that needs an extra checks for it before doing any work
(``require``); ``scara`` turns any import of a missing extra's module that slipped past such a
check into the same one-line message (``missing_extra``), never a traceback.
"""

from __future__ import annotations

import importlib

from tools.errors import UserError

DIST = "scara-vibration"

# extra -> the top-level modules it brings (the names `import` sees, not the PyPI names)
EXTRAS: dict[str, tuple[str, ...]] = {
    "console": ("textual", "rich"),
    "plots": ("matplotlib",),
    "sysid": ("nfoursid", "pandas", "sdypy"),
    "fast": ("numba",),  # optional even for its user: the diagnosis falls back to NumPy
}
MODULE_EXTRA = {module: extra for extra, modules in EXTRAS.items() for module in modules}


class MissingExtra(UserError):
    """An optional part is not installed: the message names the extra and the pip command."""

    def __init__(self, what: str, module: str, extra: str) -> None:
        self.what, self.module, self.extra = what, module, extra
        who = f"{what} needs" if what else "needs"
        super().__init__(f"{who} {module} (the {extra} extra): {install_hint(extra)}")


def install_hint(extra: str) -> str:
    return f"pip install '{DIST}[{extra}]'"


def require(extra: str, what: str = "", modules: tuple[str, ...] | None = None) -> None:
    """Refuse ``what`` (an option, for the message; "" the command itself) unless ``extra``'s
    modules import.

    ``modules`` narrows the check to the ones ``what`` uses (default: all of the extra's).
    """
    for module in modules or EXTRAS[extra]:
        try:
            importlib.import_module(module)
        except ImportError:
            raise MissingExtra(what, module, extra) from None


def missing_extra(exc: ImportError, what: str = "") -> MissingExtra | None:
    """The refusal for an ImportError of an extra's module, None for any other ImportError."""
    name = (exc.name or "").split(".", 1)[0]
    extra = MODULE_EXTRA.get(name)
    return MissingExtra(what, name, extra) if extra else None
