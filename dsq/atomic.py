"""Write-then-rename helpers, so an interrupted run never leaves a half-written output.

Output folders are owned: every folder :func:`atomic_dir` makes holds a marker file
(:data:`MARKER`, JSON naming the writer), and an existing folder is replaced only when it is
empty or carries the same writer's marker; anything else is refused with :class:`OutputError`
(:func:`check_output_dir` runs the same check up front, before a stage's expensive work).
Temporary folders are named ``.<name>.<pid>.<random>.tmp`` (``.old`` for the previous output
during the swap) and hold a marker naming this host and process; the next :func:`atomic_dir`
for the same folder removes those whose process is gone.
"""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import json
import os
import re
import shutil
import socket
import tempfile
from pathlib import Path
from typing import Any, Iterator

from dsq.errors import DsqError

MARKER = ".dsq-output"
"""The file that marks a folder as written by dsq (JSON: ``{"writer": <stage>, …}``)."""

_NOTE = "written by dsq; the next run of this stage replaces this folder"
_RESULTS_NOTE = "a dsq results folder: dsq stages write their result files into it"


class OutputError(DsqError):
    """An output path dsq will not write to (a user's folder, a file, the working folder)."""


def current_umask() -> int:
    """The process's umask (read by setting and restoring it)."""
    mask = os.umask(0)
    os.umask(mask)
    return mask


@contextlib.contextmanager
def atomic_file(final: str | Path) -> Iterator[Path]:
    """Yield a temporary path beside ``final``; on success rename it onto ``final``.

    On any exception the temporary file is removed and ``final`` is left untouched.
    """
    final = Path(final)
    final.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp_name = tempfile.mkstemp(prefix=f".{final.name}.", suffix=".tmp", dir=final.parent)
    os.close(fd)
    tmp = Path(tmp_name)
    os.chmod(tmp, 0o666 & ~current_umask())  # mkstemp makes files private; outputs get the usual mode
    try:
        yield tmp
        os.replace(tmp, final)
    finally:
        if tmp.exists():
            tmp.unlink()


# --------------------------------------------------------------------------- output folders


def _read_marker(folder: Path) -> dict[str, Any] | None:
    """The marker of ``folder`` when it holds a valid one, else None."""
    try:
        data = json.loads((folder / MARKER).read_text())
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) and isinstance(data.get("writer"), str) else None


def _write_marker(folder: Path, writer: str, owner: bool = False) -> None:
    """The marker; ``owner`` adds this host and process (temporary folders only: a finished
    output's marker is the same on every run, so the output's bytes are too)."""
    note = _RESULTS_NOTE if writer == RESULTS_WRITER else _NOTE
    data: dict[str, Any] = {"writer": writer, "note": note}
    if owner:
        data.update(host=socket.gethostname(), pid=os.getpid())
    (folder / MARKER).write_text(json.dumps(data, sort_keys=True) + "\n")


def _fail(shown: str, problem: str, hint: str = "") -> OutputError:
    return OutputError(f"{shown}: {problem}; give --out an empty or new folder, "
                       f"or a folder an earlier run of this stage wrote{hint}")


#: The writer named by the marker of a *results folder*: one that several stages write fixed
#: file names into (``reports/``, ``reports/eval``, ``data/models``, …), as opposed to a folder
#: that one stage replaces whole (:func:`atomic_dir`).
RESULTS_WRITER = "results"

# Held output locks, by resolved path: released when the process ends (flock), so a killed
# run never leaves a folder locked.
_LOCKS: dict[str, int] = {}


def lock_output(final: str | Path) -> None:
    """Hold an exclusive lock on the output path ``final`` for the rest of this process, or
    raise :class:`OutputError` (one line) when another process holds it.

    The lock is a file in the system's temporary folder named by a hash of the resolved
    path, so nothing is written beside the user's files. Taking a lock this process already
    holds is a no-op.
    """
    key = str(Path(os.path.abspath(final)).resolve())
    if key in _LOCKS:
        return
    folder = Path(tempfile.gettempdir()) / "dsq-output-locks"
    folder.mkdir(mode=0o1777, exist_ok=True)
    name = folder / (hashlib.sha256(key.encode()).hexdigest()[:32] + ".lock")
    fd = os.open(name, os.O_RDWR | os.O_CREAT, 0o666)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        os.close(fd)
        raise OutputError(f"{Path(final).as_posix()}: another dsq run is writing this output now; "
                          "wait for it to finish, or give another --out") from None
    _LOCKS[key] = fd


def claim_results_dir(folder: str | Path) -> Path:
    """Check, before any work, that stages may write their fixed file names into ``folder``
    and take its output lock (:func:`lock_output`); writes nothing (:func:`open_results_dir`
    does, just before the first output). Allowed: a new or empty folder, or one with the
    results marker; refused with :class:`OutputError`: a folder with files dsq did not write,
    one that a stage replaces whole, a file. Returns ``folder``."""
    folder = Path(folder)
    check_output_dir(folder, RESULTS_WRITER)
    lock_output(folder)
    return folder


def open_results_dir(folder: str | Path) -> Path:
    """:func:`claim_results_dir`, then create ``folder`` if needed and give it the results
    marker, so the next run may write into it again. Returns ``folder``."""
    folder = claim_results_dir(folder)
    created = [p for p in (folder, *Path(os.path.abspath(folder)).parents) if not os.path.lexists(p)]
    folder.mkdir(parents=True, exist_ok=True)
    # Folders made here are dsq's: the new parents too (reports/ for reports/train), so that
    # a later stage may write into them.
    for made in created:
        _write_marker(Path(made), RESULTS_WRITER)
    if _read_marker(folder) is None:
        _write_marker(folder, RESULTS_WRITER)
    return folder


_PLAIN_NAME = re.compile(r"^[A-Za-z0-9_][A-Za-z0-9_.+@=, -]{0,99}$")


def check_plain_name(name: Any, what: str) -> str:
    """``name`` if it is a plain file name (letters, digits and ``_.+@=,-`` and spaces, 1–100
    characters, not starting with a dot or a dash): no folder separator, no ``..``, nothing
    hidden, so a path built from it stays in its folder. :class:`OutputError` otherwise."""
    if not isinstance(name, str) or not _PLAIN_NAME.match(name) or name.endswith((" ", ".")):
        raise OutputError(f"{what} {name!r} is not a plain name (letters, digits, '_.+@=,-' and spaces, "
                          "at most 100, not starting with '.' or '-')")
    return name


def path_inside(folder: str | Path, name: str, what: str) -> Path:
    """``folder / name`` after checking that ``name`` is a plain name and that the path
    resolves directly inside ``folder`` (:class:`OutputError` otherwise)."""
    path = Path(folder) / check_plain_name(name, what)
    if path.resolve().parent != Path(folder).resolve():
        raise OutputError(f"{what} {name!r} leads out of {Path(folder).as_posix()}")
    return path


def check_output_dir(final: str | Path, writer: str = "dsq") -> None:
    """Raise :class:`OutputError` (one line) unless :func:`atomic_dir` may replace ``final``:
    it does not exist yet, or it is an empty folder, or a folder ``writer`` wrote before.

    Cheap and read-only: stages call it before any expensive work.
    """
    final = Path(final)
    shown = final.as_posix()
    absolute = Path(os.path.abspath(final))
    if not absolute.name:
        raise _fail(shown, "is the root folder")
    resolved, cwd = absolute.resolve(), Path.cwd().resolve()
    if resolved == cwd or resolved in cwd.parents:
        raise _fail(shown, "is the working folder or holds it")
    ancestor = absolute.parent
    while not os.path.lexists(ancestor):
        ancestor = ancestor.parent
    if not ancestor.is_dir():
        raise _fail(shown, f"{ancestor.as_posix()} is a file, not a folder")
    if os.path.islink(final):
        raise _fail(shown, "is a symbolic link, not a folder dsq wrote")
    if not os.path.lexists(final):
        return
    if not final.is_dir():
        raise _fail(shown, "is a file, not a folder")
    try:
        entries = sorted(os.listdir(final))
    except OSError as exc:
        raise _fail(shown, f"cannot be read ({exc.strerror or exc})") from None
    if not entries:
        return
    marker = _read_marker(final)
    if marker is not None:
        if marker["writer"] == writer:
            return
        raise _fail(shown, f"was written by dsq stage {marker['writer']}, not {writer}")
    others = [e for e in entries if e != MARKER]
    listing = ", ".join(others[:3]) + (", …" if len(others) > 3 else "") or f"a {MARKER} dsq cannot read"
    raise _fail(shown, f"holds files dsq did not write ({listing})",
                f" (a folder from a dsq without {MARKER} markers: delete it first)")


def _temp_pattern(name: str) -> re.Pattern[str]:
    return re.compile(rf"^\.{re.escape(name)}\.(\d+)\.[A-Za-z0-9_]+\.(?:tmp|old)$")


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:  # someone else's process: alive
        return True
    return True


def _remove_tree(folder: Path) -> None:
    """Remove ``folder``, its marker last: an interrupted removal leaves the marker in place
    while anything else is left, so the next cleanup can still tell the folder is dsq's."""
    for entry in os.scandir(folder):
        if entry.name == MARKER:
            continue
        if entry.is_dir(follow_symlinks=False):
            shutil.rmtree(entry.path)
        else:
            os.unlink(entry.path)
    with contextlib.suppress(FileNotFoundError):
        os.unlink(folder / MARKER)
    os.rmdir(folder)


def remove_stale_temps(final: str | Path) -> list[Path]:
    """Remove the temporary folders of ``final`` left by killed runs; returns those removed.

    A sibling is removed only when its name is ``.<name>.<pid>.<random>.tmp`` or ``.old``, it
    holds a marker naming this host and that pid, and that process no longer runs: never a
    folder dsq did not write, nor one of a stage still running (here or on another machine).
    """
    final = Path(os.path.abspath(final))
    pattern, host = _temp_pattern(final.name), socket.gethostname()
    removed = []
    try:
        siblings = list(os.scandir(final.parent))
    except OSError:
        return removed
    for entry in siblings:
        match = pattern.match(entry.name)
        if not match or not entry.is_dir(follow_symlinks=False):
            continue
        pid, path = int(match.group(1)), Path(entry.path)
        marker = _read_marker(path)
        if (marker is None or marker.get("host") != host or marker.get("pid") != pid
                or pid == os.getpid() or _alive(pid)):
            continue
        with contextlib.suppress(OSError):  # best effort: a leftover never fails the stage
            _remove_tree(path)
            removed.append(path)
    return removed


@contextlib.contextmanager
def atomic_dir(final: str | Path, writer: str = "dsq") -> Iterator[Path]:
    """Yield a new temporary directory beside ``final``; on success it replaces ``final``.

    Refuses (:class:`OutputError`, before yielding and again before the swap) unless ``final``
    is new, empty or an earlier output of ``writer`` (:func:`check_output_dir`). The yielded
    folder holds only the marker file :data:`MARKER`, which stays in the output. The previous
    ``final`` (if any) is removed only after the new one is complete; stale temporary folders
    of ``final`` from killed runs are removed on entry (:func:`remove_stale_temps`).
    """
    final = Path(final)
    check_output_dir(final, writer)
    lock_output(final)
    final.parent.mkdir(parents=True, exist_ok=True)
    remove_stale_temps(final)
    tmp = Path(tempfile.mkdtemp(prefix=f".{final.name}.{os.getpid()}.", suffix=".tmp", dir=final.parent))
    try:
        os.chmod(tmp, 0o777 & ~current_umask())  # mkdtemp makes folders private; outputs get the usual mode
        _write_marker(tmp, writer, owner=True)
        yield tmp
        check_output_dir(final, writer)  # the folder may have changed during the run
        _write_marker(tmp, writer)
        if os.path.lexists(final):
            old = tmp.with_name(tmp.name[: -len(".tmp")] + ".old")
            os.replace(final, old)
            try:
                _write_marker(old, writer, owner=True)
                os.replace(tmp, final)
            except BaseException:
                os.replace(old, final)  # keep the previous output
                raise
            _remove_tree(old)
        else:
            os.replace(tmp, final)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp)


def write_json(data: Any, final: str | Path) -> None:
    """``data`` as JSON (indented, keys sorted, a final newline) at ``final``, atomically."""
    with atomic_file(final) as tmp:
        tmp.write_text(json.dumps(data, indent=2, sort_keys=True) + "\n")


def save_png(fig: Any, final: str | Path, dpi: int = 90, tight: bool = True) -> None:
    """A matplotlib figure as a PNG at ``final`` (atomically), laid out tight unless the caller
    placed its axes itself (``tight=False``); then closed."""
    import matplotlib.pyplot as plt

    if tight:
        fig.tight_layout()
    with atomic_file(final) as tmp:
        fig.savefig(tmp, format="png", dpi=dpi)
    plt.close(fig)
