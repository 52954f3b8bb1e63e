#!/usr/bin/env bash
# One entry point for a fresh machine: sets up everything, then runs what you ask for.
#   bash bootstrap.sh repro   # set up, then `dvc repro` on the current params.yaml
#   bash bootstrap.sh test    # set up, then the test suite
#   bash bootstrap.sh setup   # set up only
#   bash bootstrap.sh lock    # recompile the locks from pyproject.toml (docs/environment.md)
# Set-up installs the pinned, hashed lock (requirements-dev.lock; the tests add Ray:
# requirements-dev-cluster.lock) and then checks that the environment is exactly the lock.
set -euo pipefail
cd "$(dirname "$0")"

PYTHON=${PYTHON:-python3.11}
command -v "$PYTHON" >/dev/null 2>&1 || PYTHON=python3
UV_VERSION=0.13.15   # the lock compiler; only `lock` uses it

ensure_libusb() {
  # open3d links against libusb-1.0 (Debian package libusb-1.0-0).
  if "$PYTHON" -c "import ctypes.util, sys; sys.exit(ctypes.util.find_library('usb-1.0') is None)"; then
    return
  fi
  if [ "$(id -u)" = "0" ] && command -v apt-get >/dev/null 2>&1; then
    echo "installing libusb-1.0-0 (needed by open3d)…"
    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq libusb-1.0-0 >/dev/null
  else
    echo "error: open3d needs libusb-1.0; run: sudo apt-get update && sudo apt-get install -y libusb-1.0-0" >&2
    exit 1
  fi
}

ensure_venv() {
  # $1: the lock to install. The stamp names the lock and the hash of it and pyproject.toml.
  local lock=$1
  if [ ! -x .venv/bin/python ]; then
    "$PYTHON" -m venv .venv
  fi
  # A venv that holds the larger lock exactly (the tests' one) also serves the smaller one.
  if [ "$lock" = requirements-dev.lock ] && \
      .venv/bin/python -m dsq.environment check requirements-dev-cluster.lock 2>/dev/null; then
    lock=requirements-dev-cluster.lock
  fi
  local stamp=.venv/.dsq-installed want
  want="$(cat "$lock" pyproject.toml | sha256sum | cut -d' ' -f1) $lock"
  # Nothing to do when the stamp is current and the venv is exactly the lock.
  if [ "$(cat "$stamp" 2>/dev/null || true)" = "$want" ] && \
      .venv/bin/python -m dsq.environment check "$lock" 2>/dev/null; then
    return
  fi
  # Exactly the lock's files (every one hash-checked), then the project itself on top.
  .venv/bin/python -m pip install -q --require-hashes --no-deps -r "$lock"
  .venv/bin/python -m pip install -q --no-deps --no-build-isolation -e .
  echo "$want" > "$stamp"
  # One line and exit 1 when anything installed still differs from the lock.
  .venv/bin/python -m dsq.environment check "$lock"
}

lock() {
  # Recompile both locks from pyproject.toml's ranges and constraints.txt, for Python 3.11 on
  # x86-64 Linux. A refresh is a reviewed change: run `bash bootstrap.sh test` on it.
  local tools=.venv-lock
  [ -x "$tools/bin/uv" ] || { "$PYTHON" -m venv "$tools" && "$tools/bin/python" -m pip install -q "uv==$UV_VERSION"; }
  local common=(--generate-hashes --python-version 3.11 --python-platform x86_64-manylinux_2_35
                -c constraints.txt --custom-compile-command "bash bootstrap.sh lock" --quiet)
  # uv does not read pip's configuration: the machine's wheel folder (the CPU torch) by hand.
  [ -n "${PIP_FIND_LINKS:-}" ] && common+=(--find-links "$PIP_FIND_LINKS")
  "$tools/bin/uv" pip compile pyproject.toml --extra dev --extra cluster "${common[@]}" \
    -o requirements-dev-cluster.lock
  # The smaller lock takes the larger one's versions, so the two never disagree.
  "$tools/bin/uv" pip compile pyproject.toml --extra dev "${common[@]}" -c requirements-dev-cluster.lock \
    -o requirements-dev.lock
  echo "locks written: requirements-dev-cluster.lock, requirements-dev.lock (review the diff, then run the tests)"
}

case "${1:-setup}" in
  lock) lock; exit 0 ;;
esac
ensure_libusb
case "${1:-setup}" in
  test) ensure_venv requirements-dev-cluster.lock ;;
  *) ensure_venv requirements-dev.lock ;;
esac
export PATH="$PWD/.venv/bin:$PATH"

case "${1:-setup}" in
  setup) echo "environment ready: source .venv/bin/activate" ;;
  test) shift; ruff check . && exec python -m pytest -q "$@" ;;
  repro) shift; exec dvc repro "$@" ;;
  *) echo "usage: bash bootstrap.sh [setup|test|repro|lock]" >&2; exit 2 ;;
esac
