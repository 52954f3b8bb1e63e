"""``python -m dsq``: the command line (DESIGN.md §6)."""

from dsq.cli import run

run()
