"""The Python environment the results depend on: the pinned lock, and the versions installed.

``requirements-dev.lock`` and ``requirements-dev-cluster.lock`` (repository root) pin every
distribution, direct and transitive, with its hashes (``bash bootstrap.sh lock`` compiles
them from ``pyproject.toml``'s ranges; ``docs/environment.md``). :func:`check_lock` compares
what is installed with a lock, and ``python -m dsq.environment check LOCK`` is the check the
test command runs first: one line and exit 1 when they differ.

:func:`package_versions` is what the results record of the environment (the trial logs,
``reports/*/metrics.json``, REPORT.md).
"""

from __future__ import annotations

import argparse
import platform
import re
import sys
from importlib import metadata as importlib_metadata
from pathlib import Path
from typing import Any

from dsq.errors import DsqError

__all__ = [
    "RESULT_PACKAGES",
    "LockError",
    "check_lock",
    "installed_versions",
    "normalise",
    "package_versions",
    "read_lock",
    "run_record",
]

#: The distributions whose versions shape the numbers (the rest only move bytes around).
RESULT_PACKAGES: tuple[str, ...] = (
    "torch", "numpy", "scipy", "trimesh", "manifold3d", "open3d", "mujoco", "mink", "pybullet",
    "python-fcl", "coacd", "pyarrow", "mcap", "zstandard",
)

# Installed with the project, never pinned: the project itself and the installer.
_UNPINNED = frozenset({"dsq", "pip"})

_PIN = re.compile(r"^([A-Za-z0-9][A-Za-z0-9._-]*)(?:\[[^\]]*\])?==([^\s;\\]+)")


class LockError(DsqError):
    """A lock file that cannot be read, or holds a line that is not a pin."""


def normalise(name: str) -> str:
    """A distribution name in PEP 503 form (``Python_FCL`` → ``python-fcl``)."""
    return re.sub(r"[-_.]+", "-", name).lower()


def read_lock(path: str | Path) -> dict[str, str]:
    """The pins of a hashed lock file: normalised name → exact version.

    Continuation lines (``--hash=…``), comments and option lines (``--find-links …``) are
    skipped; any other line that is not ``name==version`` is refused with one line.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise LockError(f"{path}: cannot read the lock ({exc})") from None
    pins: dict[str, str] = {}
    for number, raw in enumerate(text.splitlines(), 1):
        line = raw.strip()
        if not line or line.startswith(("#", "--")):
            continue
        match = _PIN.match(line)
        if match is None:
            raise LockError(f"{path}:{number}: not a pinned requirement: {line[:60]!r}")
        pins[normalise(match.group(1))] = match.group(2)
    if not pins:
        raise LockError(f"{path}: holds no pinned requirement")
    return pins


def installed_versions() -> dict[str, str]:
    """Every distribution installed in this interpreter's environment: normalised name → version."""
    out: dict[str, str] = {}
    for dist in importlib_metadata.distributions():
        name = dist.metadata["Name"]
        if name:
            out.setdefault(normalise(name), dist.version)
    return out


def check_lock(pins: dict[str, str], installed: dict[str, str], exact: bool = True) -> list[str]:
    """The differences between a lock's ``pins`` and the ``installed`` versions, one short
    phrase each (empty when they agree). ``exact`` also counts distributions the lock does not
    name (the project itself and pip excepted)."""
    problems = []
    for name, version in sorted(pins.items()):
        have = installed.get(name)
        if have is None:
            problems.append(f"{name} missing (lock: {version})")
        elif have != version:
            problems.append(f"{name} {have} (lock: {version})")
    if exact:
        extra = sorted(set(installed) - set(pins) - _UNPINNED)
        problems += [f"{name} {installed[name]} not in the lock" for name in extra]
    return problems


def package_versions(names: tuple[str, ...] = RESULT_PACKAGES) -> dict[str, str]:
    """Python's, dsq's and the installed ones of ``names``' versions, from package metadata
    (nothing is imported)."""
    import dsq

    versions = {"python": platform.python_version(), "dsq": dsq.__version__}
    for name in names:
        try:
            versions[name] = importlib_metadata.version(name)
        except importlib_metadata.PackageNotFoundError:
            continue
    return versions


def run_record(started: float, workers: int, profile: str) -> dict[str, Any]:
    """What every stage's metrics say of the run: its ``seconds`` since ``started`` (a
    ``time.perf_counter()`` value), its ``workers``, the machine, the package versions and the
    params' ``profile``."""
    import time

    from dsq.hardware import describe

    return {"seconds": time.perf_counter() - started, "workers": workers, "hardware": describe(),
            "environment": package_versions(), "profile": profile}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m dsq.environment", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    check = sub.add_parser("check", help="exit 1, with one line, unless the installed versions equal LOCK's")
    check.add_argument("lock", type=Path)
    check.add_argument("--subset", action="store_true",
                       help="allow distributions the lock does not name (a larger lock was installed)")
    sub.add_parser("versions", help="print the versions of the packages that shape the results")
    args = parser.parse_args(argv)
    if args.command == "versions":
        for name, version in package_versions().items():
            print(f"{name}=={version}")
        return 0
    try:
        problems = check_lock(read_lock(args.lock), installed_versions(), exact=not args.subset)
    except LockError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if problems:
        shown = "; ".join(problems[:4]) + (f"; and {len(problems) - 4} more" if len(problems) > 4 else "")
        print(f"error: the environment differs from {args.lock} ({len(problems)}): {shown}; "
              "remove .venv and run bootstrap.sh again", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
