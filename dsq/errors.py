"""The root of every error dsq raises for bad input.

A stage or the command line catches :class:`DsqError` (and the OS errors of the paths a user
gives it), prints its one-line message and exits with status 2. Anything else is a bug and
keeps its traceback. Each module raises its own subclass (:class:`dsq.config.ParamError`,
:class:`dsq.cloud.io.CloudError`, :class:`dsq.nets.model_file.ModelError`, …), so a caller
can catch one kind of problem or all of them.
"""

from __future__ import annotations

__all__ = ["DsqError"]


class DsqError(Exception):
    """Bad input (params, files, point clouds, model files) described in one line."""
