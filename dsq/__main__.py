"""``python -m dsq``: the command line (DESIGN.md §6)."""

import gc

if gc.isenabled():
    gc.disable()  # for the imports, until the networks are loaded: see dsq.cli.resume_collector_later
    from dsq.cli import resume_collector_later

    resume_collector_later()

from dsq.cli import exit_with, main  # noqa: E402

exit_with(main())
