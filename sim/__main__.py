"""``python -m sim`` is the ``suspension`` command."""

import sys

from sim.cli import main

sys.exit(main())
