"""dsq.workers: pool workers die with the process that made the pool."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from dsq.workers import die_with_parent, process_pool, run_in_workers

REPO = Path(__file__).resolve().parents[1]

# Makes a pool of two workers that each write their pid into a folder and sleep; the test
# SIGKILLs this process. "poll" forces the fallback of systems without prctl.
SCRIPT = """
import os, sys, time
from pathlib import Path
from dsq import workers

def task(folder):
    Path(folder, str(os.getpid())).write_text("")
    time.sleep(60)

def poll_init(parent):
    workers._set_pdeathsig = lambda: False
    workers.die_with_parent(parent, poll_interval=0.1)

if __name__ == "__main__":
    folder, mode = sys.argv[1], sys.argv[2]
    if mode == "poll":
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor
        pool = ProcessPoolExecutor(2, mp_context=multiprocessing.get_context("spawn"),
                                   initializer=poll_init, initargs=(os.getpid(),))
    else:
        pool = workers.process_pool(2, mode)
    futures = [pool.submit(task, folder) for _ in range(2)]
    time.sleep(60)
"""


def _gone(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    try:  # a zombie no one has reaped yet is gone too
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] in ("Z", "X")
    except (OSError, IndexError):
        return True


def _env() -> dict[str, str]:
    return {**os.environ, "PYTHONPATH": str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", "")}


def _run(code: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", code], env=_env(), check=False, capture_output=True,
                          text=True, timeout=30)


@pytest.mark.parametrize("mode", ["spawn", "fork", "poll"])
def test_workers_die_when_the_parent_is_killed(tmp_path: Path, mode: str) -> None:
    script = tmp_path / "pool.py"
    script.write_text(SCRIPT)
    pids = tmp_path / "pids"
    pids.mkdir()
    parent = subprocess.Popen([sys.executable, str(script), str(pids), mode], env=_env(),
                              stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 30
        while len(list(pids.iterdir())) < 2:
            assert parent.poll() is None, parent.stderr.read().decode() if parent.stderr else ""
            assert time.monotonic() < deadline, "the workers did not start"
            time.sleep(0.05)
        workers = [int(p.name) for p in pids.iterdir()]
        assert not any(_gone(pid) for pid in workers)
    finally:
        parent.kill()
        parent.wait()
    deadline = time.monotonic() + 5
    while not all(_gone(pid) for pid in workers) and time.monotonic() < deadline:
        time.sleep(0.05)
    left = [pid for pid in workers if not _gone(pid)]
    for pid in left:  # do not leave them behind even when the test fails
        os.kill(pid, signal.SIGKILL)
    assert not left, f"workers {left} outlived their parent"


def test_a_worker_whose_parent_is_already_gone_exits() -> None:
    code = "from dsq.workers import die_with_parent; die_with_parent(0); print('still here')"
    proc = _run(code)
    assert proc.returncode == 1 and "still here" not in proc.stdout


def test_a_worker_whose_parent_lives_carries_on() -> None:
    code = "import os; from dsq.workers import die_with_parent; die_with_parent(os.getppid()); print('on')"
    proc = _run(code)
    assert proc.returncode == 0 and proc.stdout == "on\n"


def test_pool_runs_the_callers_initializer_too(tmp_path: Path) -> None:
    with process_pool(1, "spawn", os.chdir, (str(tmp_path),)) as pool:
        assert pool.submit(os.getcwd).result(timeout=60) == str(tmp_path)
    with pytest.raises(ValueError, match="spawn' or 'fork"):
        process_pool(1, "forkserver")


def test_run_in_workers_keeps_job_order() -> None:
    assert run_in_workers(abs, [-3, 2, -1], 2, max, (0,)) == [3, 2, 1]  # initializer max(0, threads)
    assert die_with_parent  # exported
