"""dsq.atomic's output folders: only dsq's own folders are replaced, stale temporaries go."""

from __future__ import annotations

import json
import os
import signal
import socket
import stat
import subprocess
import sys
import time
from pathlib import Path

import pyarrow as pa
import pytest

from dsq.atomic import MARKER, OutputError, atomic_dir, check_output_dir, remove_stale_temps
from dsq.config import load_params
from dsq.errors import DsqError

REPO = Path(__file__).resolve().parents[1]
TINY = REPO / "profiles" / "tiny.yaml"


def _run(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    return subprocess.run([sys.executable, *args], cwd=cwd, env=env, check=False, capture_output=True,
                          text=True, timeout=60)


def _names(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir())


def _user_folder(path: Path) -> Path:
    """A folder as a user might hand to --out: their own files, no marker."""
    (path / "models").mkdir(parents=True)
    (path / "models" / "seg.pt").write_bytes(b"weights")
    (path / "notes.txt").write_text("mine")
    return path


def _intact(path: Path) -> bool:
    return (path / "models/seg.pt").read_bytes() == b"weights" and (path / "notes.txt").read_text() == "mine"


REFUSED = "holds files dsq did not write (models, notes.txt)"


def _dead_pid() -> int:
    return int(_run("-c", "import os; print(os.getpid())").stdout)


def _stale(parent: Path, name: str, pid: int, kind: str = "tmp", host: str | None = None,
           tag: str = "abc_1") -> Path:
    folder = parent / f".{name}.{pid}.{tag}.{kind}"
    folder.mkdir()
    (folder / "part.bin").write_bytes(b"x" * 10)
    (folder / "sub").mkdir()
    (folder / "sub" / "more.bin").write_bytes(b"y")
    marker = {"writer": "render", "host": host or socket.gethostname(), "pid": pid}
    (folder / MARKER).write_text(json.dumps(marker))
    return folder


# --------------------------------------------------------------------------- ownership


def test_atomic_dir_marks_its_folders_and_replaces_its_own(tmp_path: Path) -> None:
    target = tmp_path / "views"
    with atomic_dir(target, "render") as tmp:
        assert _names(tmp) == [MARKER]  # the marker comes first
        (tmp / "a.parquet").write_text("1")
    assert _names(target) == [MARKER, "a.parquet"]
    assert json.loads((target / MARKER).read_text())["writer"] == "render"
    first_marker = (target / MARKER).read_bytes()
    with atomic_dir(target, "render") as tmp:
        (tmp / "b.parquet").write_text("2")
    assert _names(target) == [MARKER, "b.parquet"]
    assert (target / MARKER).read_bytes() == first_marker  # the same bytes every run (DVC hashes it)
    assert _names(tmp_path) == ["views"]  # no temporary or .old left


def test_atomic_dir_refuses_a_user_folder_and_keeps_it(tmp_path: Path) -> None:
    data = _user_folder(tmp_path / "data")
    with pytest.raises(OutputError) as info, atomic_dir(data, "synth"):
        pytest.fail("atomic_dir must refuse before yielding")
    msg = str(info.value)
    assert "\n" not in msg and msg.startswith(f"{data.as_posix()}: {REFUSED}")
    assert "give --out an empty or new folder" in msg
    assert _intact(data) and _names(tmp_path) == ["data"]
    assert isinstance(info.value, DsqError)  # what the stages catch


def test_refusal_lists_at_most_three_names(tmp_path: Path) -> None:
    for i in range(5):
        (tmp_path / "out").mkdir(exist_ok=True)
        (tmp_path / "out" / f"f{i}").write_text("")
    with pytest.raises(OutputError, match=r"\(f0, f1, f2, …\)"):
        check_output_dir(tmp_path / "out", "synth")


def test_new_and_empty_folders_are_fine(tmp_path: Path) -> None:
    check_output_dir(tmp_path / "new" / "deeper", "synth")
    (tmp_path / "empty").mkdir()
    with atomic_dir(tmp_path / "empty", "synth") as tmp:
        (tmp / "x").write_text("1")
    assert _names(tmp_path / "empty") == [MARKER, "x"]


def test_refuses_files_links_other_writers_and_the_working_folder(tmp_path: Path, monkeypatch) -> None:
    (tmp_path / "file").write_text("user data")
    with pytest.raises(OutputError, match="is a file, not a folder"):
        check_output_dir(tmp_path / "file", "synth")
    with pytest.raises(OutputError, match="file is a file, not a folder"):
        check_output_dir(tmp_path / "file" / "objects", "synth")
    assert (tmp_path / "file").read_text() == "user data"

    (tmp_path / "real").mkdir()
    (tmp_path / "link").symlink_to(tmp_path / "real")
    with pytest.raises(OutputError, match="symbolic link"):
        check_output_dir(tmp_path / "link", "synth")

    with atomic_dir(tmp_path / "objects", "synth") as tmp:
        (tmp / "objects.parquet").write_text("1")
    with pytest.raises(OutputError, match="written by dsq stage synth, not render"):
        check_output_dir(tmp_path / "objects", "render")
    assert _names(tmp_path / "objects") == [MARKER, "objects.parquet"]

    (tmp_path / "work" / "sub").mkdir(parents=True)
    monkeypatch.chdir(tmp_path / "work" / "sub")
    for out in (".", "..", str(tmp_path / "work")):
        with pytest.raises(OutputError, match="working folder"):
            check_output_dir(out, "synth")


def test_files_added_during_the_run_are_not_replaced(tmp_path: Path) -> None:
    target = tmp_path / "out"
    with pytest.raises(OutputError, match="dsq did not write"), atomic_dir(target, "shard") as tmp:
        (tmp / "shard.parquet").write_text("new")
        target.mkdir()
        (target / "user.txt").write_text("mine")
    assert _names(target) == ["user.txt"]
    assert _names(tmp_path) == ["out"]


def test_folders_get_the_usual_mode(tmp_path: Path) -> None:
    old = os.umask(0o027)
    try:
        with atomic_dir(tmp_path / "out", "synth") as tmp:
            assert stat.S_IMODE(tmp.stat().st_mode) == 0o750
        assert stat.S_IMODE((tmp_path / "out").stat().st_mode) == 0o750
    finally:
        os.umask(old)


# --------------------------------------------------------------------------- stale temporaries


def test_a_killed_run_leaves_a_temp_dir_the_next_run_removes(tmp_path: Path) -> None:
    script = (
        "import os, signal, sys\n"
        "from dsq.atomic import atomic_dir\n"
        "with atomic_dir(sys.argv[1], 'render') as tmp:\n"
        "    (tmp / 'half.parquet').write_bytes(b'x' * 1000)\n"
        "    os.kill(os.getpid(), signal.SIGKILL)\n"
    )
    target = tmp_path / "data" / "views"
    proc = _run("-c", script, str(target))
    assert proc.returncode == -signal.SIGKILL, proc.stderr
    left = [p.name for p in target.parent.iterdir()]
    assert len(left) == 1 and left[0].startswith(".views.") and left[0].endswith(".tmp")
    with atomic_dir(target, "render") as tmp:
        (tmp / "a.parquet").write_text("1")
    assert _names(target.parent) == ["views"]


def test_stale_cleanup_removes_only_dead_runs_of_dsq(tmp_path: Path) -> None:
    dead = _dead_pid()
    stale_tmp = _stale(tmp_path, "views", dead, "tmp")
    stale_old = _stale(tmp_path, "views", dead, "old")  # an interrupted swap
    alive = _stale(tmp_path, "views", os.getppid(), "tmp")  # a run still going
    mine = _stale(tmp_path, "views", os.getpid(), "tmp")
    elsewhere = _stale(tmp_path, "views", dead, "tmp", host="elsewhere", tag="e")  # a shared file system
    other_final = _stale(tmp_path, "shards", dead, "tmp")
    no_marker = tmp_path / f".views.{dead}.zz.tmp"
    no_marker.mkdir()
    (no_marker / "user.txt").write_text("mine")
    legacy = tmp_path / ".views.old"  # written by an older dsq, or by someone else: not ours to judge
    legacy.mkdir()
    (legacy / "a.parquet").write_text("1")
    removed = remove_stale_temps(tmp_path / "views")
    assert sorted(removed) == sorted([stale_tmp, stale_old])
    for kept in (alive, mine, elsewhere, other_final, no_marker, legacy):
        assert kept.is_dir() and any(kept.iterdir())
    assert not stale_tmp.exists() and not stale_old.exists()


def test_interrupted_removal_keeps_the_marker_until_last(tmp_path: Path, monkeypatch) -> None:
    """A removal cut short leaves the marker while anything else is left, so it stays removable."""
    import types

    from dsq import atomic

    folder = _stale(tmp_path, "views", _dead_pid(), "tmp")

    def failing_rmtree(path, *a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(atomic, "shutil", types.SimpleNamespace(rmtree=failing_rmtree))
    with pytest.raises(KeyboardInterrupt):
        atomic._remove_tree(folder)
    assert (folder / MARKER).is_file() and (folder / "sub").is_dir()
    monkeypatch.undo()
    assert remove_stale_temps(tmp_path / "views") == [folder] and not folder.exists()


# --------------------------------------------------------------------------- the stages


def test_synth_stage_refuses_a_user_folder_at_once(tmp_path: Path) -> None:
    data = _user_folder(tmp_path / "data")
    start = time.perf_counter()
    proc = _run("-m", "stages.synth", "--params", str(TINY), "--out", "data", cwd=tmp_path)
    seconds = time.perf_counter() - start
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"error: data: {REFUSED}")
    assert _intact(data)
    assert _names(tmp_path) == ["data"] and _names(data) == ["models", "notes.txt"]
    assert seconds < 10  # refused before generating anything


def test_library_entry_points_refuse_before_any_work(tmp_path: Path) -> None:
    """Each check runs before the entry point's first input is read (those inputs are missing)."""
    from dsq.data.sharding import run_shard_stage
    from dsq.eval.evaluation import run_evaluate_stage
    from dsq.objects.synthesis import run_synth_stage
    from dsq.render.views import render_objects
    from dsq.trials.grasp_stage import run_grasp_stage

    params = load_params(TINY)
    out = _user_folder(tmp_path / "out")
    missing = tmp_path / "missing"
    with pytest.raises(OutputError):
        run_synth_stage(params, out)
    objects = pa.table({"object_id": ["box_000"], "class": ["box"], "mesh": ["missing.ply"]})
    with pytest.raises(OutputError):
        render_objects(objects, params, out, root=missing)
    with pytest.raises(OutputError):
        run_shard_stage(params, missing, missing, out)
    _user_folder(tmp_path / "reports" / "figures")
    with pytest.raises(OutputError):
        run_evaluate_stage(params, missing, missing, missing, tmp_path / "reports", missing / "thesis.yaml")
    _user_folder(tmp_path / "reports" / "logs")
    with pytest.raises(OutputError):
        run_grasp_stage(params, missing, tmp_path / "reports", root=missing)
    assert _names(out) == ["models", "notes.txt"]
    assert _names(tmp_path / "reports") == ["figures", "logs"]


@pytest.mark.parametrize("stage", ["render", "shard"])
def test_render_and_shard_stages_refuse_with_one_line(tmp_path: Path, stage: str) -> None:
    import pyarrow.parquet as pq

    (tmp_path / "data" / "objects").mkdir(parents=True)  # a mesh that is missing: the check comes first
    table = pa.table({"object_id": ["box_000"], "class": ["box"], "split": ["train"], "parts": ["{}"],
                      "mesh": ["data/objects/meshes/box_000.ply"]})
    pq.write_table(table, tmp_path / "data/objects/objects.parquet")
    _user_folder(tmp_path / "out")
    proc = _run("-m", f"stages.{stage}", "--params", str(TINY), "--out", "out", cwd=tmp_path)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"error: out: {REFUSED}")
    assert _names(tmp_path / "out") == ["models", "notes.txt"]
