"""Parameter profiles: ``python -m dsq.profile use tiny|small|paper`` and ``… list``.

``profiles/<name>.yaml`` are complete params files; ``params.yaml`` (what DVC reads) is a
copy of one of them, ``small`` by default. Switching rewrites ``params.yaml`` atomically, and
only when it is a copy of some profile: a ``params.yaml`` you edited is refused unless
``--force`` (keep your edits in a profile of your own, ``profiles/<name>.yaml``).
"""

from __future__ import annotations

import argparse
import shutil
import sys
from pathlib import Path

from dsq.atomic import atomic_file
from dsq.config import ParamError, load_params

PROFILE_DIR = Path("profiles")


def available(root: Path = Path(".")) -> list[str]:
    """Names of the profiles under ``root/profiles``."""
    return sorted(p.stem for p in (root / PROFILE_DIR).glob("*.yaml"))


def use(name: str, root: Path = Path("."), force: bool = False) -> Path:
    """Make ``root/params.yaml`` a copy of profile ``name``; returns the params path.

    Refused (:class:`ParamError`) when ``params.yaml`` exists and is not byte for byte one of
    the profiles (the user's edits would be lost), unless ``force``."""
    source = root / PROFILE_DIR / f"{name}.yaml"
    if not source.is_file():
        raise ParamError(f"unknown profile '{name}'; available: {', '.join(available(root))}")
    if load_params(source).get("profile") != name:
        raise ParamError(f"{source}: its 'profile' key must be '{name}'")
    target = root / "params.yaml"
    if target.is_file() and not force:
        current = target.read_bytes()
        if not any(current == p.read_bytes() for p in (root / PROFILE_DIR).glob("*.yaml")):
            raise ParamError(f"{target}: differs from every profile (edited by hand?); not replaced. Save it as "
                             "profiles/<name>.yaml to keep it, or give --force to overwrite it")
    with atomic_file(target) as tmp:
        shutil.copyfile(source, tmp)
    return target


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m dsq.profile", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    sub.add_parser("list", help="list the profiles and the current one")
    pick = sub.add_parser("use", help="copy profiles/<name>.yaml to params.yaml")
    pick.add_argument("name")
    pick.add_argument("--force", action="store_true", help="replace a params.yaml that is no profile's copy")
    args = parser.parse_args(argv)
    try:
        if args.command == "list":
            current = load_params("params.yaml").get("profile") if Path("params.yaml").is_file() else None
            for name in available():
                print(("* " if name == current else "  ") + name)
        else:
            use(args.name, force=args.force)
            print(f"params.yaml ← profiles/{args.name}.yaml")
    except ParamError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
