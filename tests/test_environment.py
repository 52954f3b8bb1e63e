"""The pinned environment: the locks, the check that the installed packages are the lock's, the
versions recorded with the results, and the processor-independent CPU dispatch."""

from __future__ import annotations

import os
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest
from packaging.requirements import Requirement
from packaging.version import Version

from dsq.dispatch import PINNED_DISPATCH, pin_cpu_dispatch
from dsq.environment import LockError, check_lock, normalise, package_versions, read_lock

ROOT = Path(__file__).resolve().parents[1]
LOCKS = {"dev": ROOT / "requirements-dev.lock", "dev,cluster": ROOT / "requirements-dev-cluster.lock"}


def _project_requirements(extras: str) -> list[Requirement]:
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    names = project["dependencies"] + [r for e in extras.split(",") for r in project["optional-dependencies"][e]]
    return [Requirement(r) for r in names]


@pytest.mark.parametrize("extras", sorted(LOCKS))
def test_every_requirement_is_pinned_within_its_range(extras) -> None:
    pins = read_lock(LOCKS[extras])
    for req in _project_requirements(extras):
        name = normalise(req.name)
        assert name in pins, f"{LOCKS[extras].name} does not pin {name}"
        assert req.specifier.contains(Version(pins[name]), prereleases=True), (name, pins[name], str(req))


@pytest.mark.parametrize("extras", sorted(LOCKS))
def test_every_pin_carries_a_hash(extras) -> None:
    """pip --require-hashes refuses a lock with an unhashed pin: each pin's block has one."""
    blocks = LOCKS[extras].read_text().split("\n")
    pinned = [i for i, line in enumerate(blocks) if line and not line[0].isspace() and "==" in line]
    for i in pinned:
        assert blocks[i].endswith("\\") and "--hash=sha256:" in blocks[i + 1], blocks[i]


def test_the_two_locks_agree() -> None:
    small, large = read_lock(LOCKS["dev"]), read_lock(LOCKS["dev,cluster"])
    assert set(small) < set(large) and "ray" in set(large) - set(small)
    assert {name: large[name] for name in small} == small


def test_constraints_hold_in_the_locks() -> None:
    """The torch CPU build and manifold3d 3.5.5 (docs/environment.md) are what the locks pin."""
    for lock in LOCKS.values():
        pins = read_lock(lock)
        assert pins["torch"] == "2.13.0+cpu" and pins["manifold3d"] == "3.5.5"


def test_check_lock_names_each_difference() -> None:
    pins = {"numpy": "2.4.6", "torch": "2.13.0+cpu"}
    assert check_lock(pins, {"numpy": "2.4.6", "torch": "2.13.0+cpu", "dsq": "0.1.0", "pip": "23.2.1"}) == []
    problems = check_lock(pins, {"numpy": "2.5.0", "ruff": "0.1", "dsq": "0.1.0"})
    assert problems == ["numpy 2.5.0 (lock: 2.4.6)", "torch missing (lock: 2.13.0+cpu)", "ruff 0.1 not in the lock"]
    assert check_lock(pins, {"numpy": "2.4.6", "torch": "2.13.0+cpu", "ruff": "0.1"}, exact=False) == []


def test_read_lock_refuses_what_is_not_a_pin(tmp_path) -> None:
    bad = tmp_path / "bad.lock"
    bad.write_text("numpy==2.4.6 \\\n    --hash=sha256:00\nscipy>=1.0\n")
    with pytest.raises(LockError, match=r"bad.lock:3: not a pinned requirement"):
        read_lock(bad)
    (tmp_path / "empty.lock").write_text("# nothing\n")
    with pytest.raises(LockError, match="holds no pinned requirement"):
        read_lock(tmp_path / "empty.lock")
    with pytest.raises(LockError, match="cannot read"):
        read_lock(tmp_path / "absent.lock")


def test_the_check_command_is_one_line(tmp_path) -> None:
    lock = tmp_path / "x.lock"
    lock.write_text("numpy==0.0.1 \\\n    --hash=sha256:00\n")
    done = subprocess.run([sys.executable, "-m", "dsq.environment", "check", str(lock), "--subset"],
                          capture_output=True, text=True, cwd=ROOT)
    assert done.returncode == 1
    assert done.stderr.count("\n") == 1 and "numpy" in done.stderr and "(lock: 0.0.1)" in done.stderr


def test_package_versions_name_what_shapes_the_numbers() -> None:
    versions = package_versions()
    for name in ("python", "dsq", "torch", "numpy", "trimesh", "manifold3d", "open3d", "mujoco", "mink"):
        assert versions.get(name), name


def test_pin_cpu_dispatch_sets_defaults_only() -> None:
    env = {"MKL_CBWR": "COMPATIBLE"}
    applied = pin_cpu_dispatch(env, has_avx2=True)
    assert env["MKL_CBWR"] == "COMPATIBLE" and "MKL_CBWR" not in applied  # the user's value wins
    assert env["NPY_DISABLE_CPU_FEATURES"] == PINNED_DISPATCH["NPY_DISABLE_CPU_FEATURES"]
    assert env["ATEN_CPU_CAPABILITY"] == "avx2"
    without_avx2: dict[str, str] = {}
    pin_cpu_dispatch(without_avx2, has_avx2=False)  # torch's AVX2 level would not exist there
    assert set(without_avx2) == {"NPY_DISABLE_CPU_FEATURES"}
    native = {"DSQ_NATIVE_DISPATCH": "1"}
    assert pin_cpu_dispatch(native, has_avx2=True) == {} and set(native) == {"DSQ_NATIVE_DISPATCH"}


@pytest.mark.skipif(os.uname().machine != "x86_64", reason="the pinning is for x86-64")
def test_import_dsq_pins_numpy_before_it_loads() -> None:
    """``import dsq`` comes first in every entry point: numpy then runs without its AVX-512
    kernels, whatever the processor (on one without AVX-512 they are off anyway)."""
    code = ("import dsq, numpy, os; from numpy._core._multiarray_umath import __cpu_features__ as f;"
            "print(os.environ['NPY_DISABLE_CPU_FEATURES'], f.get('X86_V4', False))")
    env = {k: v for k, v in os.environ.items() if k not in PINNED_DISPATCH and k != "DSQ_NATIVE_DISPATCH"}
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True)
    assert done.stdout.split() == [*PINNED_DISPATCH["NPY_DISABLE_CPU_FEATURES"].split(), "False"]


def test_the_run_record_names_the_run() -> None:
    import time

    from dsq.environment import run_record

    started = time.perf_counter() - 2.0
    record = run_record(started, 3, "tiny")
    assert set(record) == {"seconds", "workers", "hardware", "environment", "profile"}
    assert 2.0 <= record["seconds"] < 60.0 and record["workers"] == 3 and record["profile"] == "tiny"
    assert record["environment"]["torch"] == package_versions()["torch"]
