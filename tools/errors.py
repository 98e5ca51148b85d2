"""Errors a person can act on: printed by ``scara`` as one line with a non-zero exit."""


class UserError(Exception):
    """Bad input from the person at the keyboard: printed as one line, exit code 2."""
