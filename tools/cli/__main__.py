"""``python -m tools.cli``: the ``scara`` command without the installed console script."""

import sys

from tools.cli import main

sys.exit(main())
