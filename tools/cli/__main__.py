"""``python3 -m tools.cli``: the ``scara`` command from a checkout (PYTHONPATH set to it)."""

import sys

from tools.cli import main

if __name__ == "__main__":
    sys.exit(main())
