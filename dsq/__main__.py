"""``python -m dsq``: the command line (DESIGN.md §6)."""

from dsq.cli import exit_with, main

exit_with(main())
