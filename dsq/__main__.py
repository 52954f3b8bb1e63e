"""``python -m dsq``: the command line (DESIGN.md §6)."""

import sys

from dsq.cli import main

sys.exit(main())
