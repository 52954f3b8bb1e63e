"""All-or-nothing output files for one command.

A command that writes several files (``--out``, ``--mesh``, ``--png``) checks every target
before it does any work, and at the end writes them all to temporary files beside their
targets before renaming any of them, so a failure leaves either every output or none.
"""

from __future__ import annotations

import os
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from dsq.atomic import current_umask
from dsq.errors import DsqError

#: A function that writes one output's content to the (temporary) path it is given.
Writer = Callable[[Path], None]


class OutputPathError(DsqError):
    """An output path that cannot be written; the message is one line naming it."""


def _describe(exc: OSError) -> str:
    return exc.strerror or type(exc).__name__


@dataclass
class OutputSet:
    """The output files of one command run, keyed by the option that named them.

    ``inputs`` are paths that must never be overwritten (the command's input files).
    """

    inputs: tuple[Path, ...] = ()
    targets: dict[str, Path] = field(default_factory=dict)
    _writers: dict[str, Writer] = field(default_factory=dict)

    def add(self, option: str, path: Path | None, suffixes: tuple[str, ...] | None = None) -> None:
        """Check ``path`` (None: option not given) and reserve it for ``option``.

        Refused, with one line: a suffix outside ``suffixes``, an input file, a path given
        twice, an existing folder, and a folder that does not exist or cannot be written
        (checked by creating and removing a probe file in it).
        """
        if path is None:
            return
        path = Path(path)
        if suffixes is not None and path.suffix.lower() not in suffixes:
            raise OutputPathError(f"{option} {path}: unsupported file type '{path.suffix}' "
                                  f"(use one of {', '.join(suffixes)})")
        resolved = path.resolve()
        if any(resolved == Path(p).resolve() for p in self.inputs):
            raise OutputPathError(f"{option} {path}: is the input file; choose another output path")
        for other, taken in self.targets.items():
            if resolved == taken.resolve():
                raise OutputPathError(f"{option} {path}: the same path as {other}")
        if path.is_dir():
            raise OutputPathError(f"{option} {path}: is an existing folder; give a file path")
        parent = path.parent
        if not parent.is_dir():
            raise OutputPathError(f"{option} {path}: folder {parent} does not exist")
        try:
            fd, probe = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=parent)
        except OSError as exc:
            raise OutputPathError(f"{option} {path}: cannot write in {parent} ({_describe(exc)})") from None
        os.close(fd)
        os.unlink(probe)
        self.targets[option] = path

    def set(self, option: str, writer: Writer) -> None:
        """Give the content of a reserved output: ``writer(tmp_path)`` writes it at commit time."""
        if option not in self.targets:
            raise KeyError(option)
        self._writers[option] = writer

    def commit(self) -> list[Path]:
        """Write every output to a temporary file beside it, then rename them all into place.

        Returns the written paths. On any failure no target is touched, the temporary files
        are removed and :class:`OutputPathError` names the output that failed.
        """
        missing = sorted(set(self.targets) - set(self._writers))
        if missing:
            raise KeyError(f"no content for {missing}")
        temporary: dict[str, Path] = {}
        umask = current_umask()
        try:
            for option, path in self.targets.items():
                try:
                    fd, name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
                    os.close(fd)
                    temporary[option] = Path(name)
                    os.chmod(name, 0o666 & ~umask)
                    self._writers[option](Path(name))
                except OSError as exc:
                    raise OutputPathError(f"{option} {path}: cannot write ({_describe(exc)}); nothing was written") \
                        from None
            for option, path in self.targets.items():
                os.replace(temporary.pop(option), path)
        finally:
            for tmp in temporary.values():
                tmp.unlink(missing_ok=True)
        return list(self.targets.values())
