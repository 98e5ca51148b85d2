"""``python -m tools``: the ``scara`` command without its console script."""

import sys

from tools.cli import main

sys.exit(main())
