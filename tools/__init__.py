"""Where a person meets the system: the ``scara`` command, console, reports and figures.

The only layer that wires controller, hal and sim_backend together.
"""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("scara-vibration")
except PackageNotFoundError:  # a checkout run without installing it
    __version__ = "0+unknown"
