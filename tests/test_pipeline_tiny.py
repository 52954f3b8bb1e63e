"""The whole pipeline on the ``tiny`` profile, through ``dvc repro``, in a copy of the repo."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from dsq.data.schema import column_points, read_split
from dsq.objects.splits import SPLIT_NAMES

ROOT = Path(__file__).parents[1]
COPIED = ["dsq", "stages", "profiles", "dvc.yaml", "params.yaml", "pyproject.toml"]


def _run(args: list[str], cwd: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}"}
    return subprocess.run(args, cwd=cwd, env=env, capture_output=True, text=True, timeout=900)


@pytest.fixture(scope="module")
def tiny_repo(tmp_path_factory: pytest.TempPathFactory) -> Path:
    repo = tmp_path_factory.mktemp("repo")
    for name in COPIED:
        src = ROOT / name
        if src.is_dir():
            shutil.copytree(src, repo / name, ignore=shutil.ignore_patterns("__pycache__"))
        else:
            shutil.copy(src, repo / name)
    assert _run([sys.executable, "-m", "dvc", "init", "--no-scm", "-q"], repo).returncode == 0
    assert _run([sys.executable, "-m", "dsq.profile", "use", "tiny"], repo).returncode == 0
    run = _run([sys.executable, "-m", "dvc", "repro"], repo)
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    return repo


def test_outputs_exist_and_are_consistent(tiny_repo: Path) -> None:
    objects = pq.read_table(tiny_repo / "data/objects/objects.parquet")
    assert objects.num_rows == 12 * 3
    for mesh in objects.column("mesh").to_pylist():
        assert (tiny_repo / mesh).is_file()
    views = json.loads((tiny_repo / "data/views/summary.json").read_text())
    assert views["views"]["kept"] + views["views"]["dropped"] == views["views"]["rendered"] == 36 * 16
    ids_by_split = {}
    for split in SPLIT_NAMES:
        seg = read_split(tiny_repo / "data/shards/seg", split)
        assert seg.num_rows > 0
        assert column_points(seg, "points").shape[1:] == (256, 3)
        ids_by_split[split] = set(seg.column("object_id").to_pylist())
        fit = read_split(tiny_repo / "data/shards/fit", split)
        assert set(fit.column("primitive").to_pylist()) <= {
            "box", "cylinder", "ellipsoid", "cone", "truncated_cone", "truncated_torus"
        }
    assert not (ids_by_split["train"] & ids_by_split["val"]) and not (ids_by_split["train"] & ids_by_split["test"])
    assert not (ids_by_split["val"] & ids_by_split["test"])


def test_repro_is_up_to_date_and_a_stage_reruns(tiny_repo: Path) -> None:
    status = _run([sys.executable, "-m", "dvc", "status"], tiny_repo)
    assert status.returncode == 0 and "up to date" in status.stdout
    before = (tiny_repo / "data/objects/objects.parquet").read_bytes()
    run = _run([sys.executable, "-m", "dvc", "repro", "-f", "-s", "synth"], tiny_repo)
    assert run.returncode == 0, run.stderr[-2000:]
    assert (tiny_repo / "data/objects/objects.parquet").read_bytes() == before
