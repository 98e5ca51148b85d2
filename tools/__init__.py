"""Where a person meets the system: the ``scara`` command, console, reports and figures.

The only layer that wires controller, hal and sim_backend together.
"""
