"""The ``python -m stages.synth`` entry point on a tiny params file."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pyarrow.parquet as pq
import yaml

from dsq.objects.synthesis import CLASSES

REPO = Path(__file__).resolve().parents[1]


def write_params(path: Path, **synth_overrides) -> Path:
    synth = {
        "classes": list(CLASSES),
        "objects_per_class": 3,
        "splits": {"train": 0.7, "val": 0.15, "test": 0.15},
        "max_regenerations": 10,
        "circle_segments": 32,
    }
    synth.update(synth_overrides)
    path.write_text(yaml.safe_dump({"seed": 7, "synth": synth}))
    return path


def run_stage(cwd: Path, *args: str) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    return subprocess.run(
        [sys.executable, "-m", "stages.synth", *args], cwd=cwd, env=env, capture_output=True, text=True, timeout=120
    )


def test_stage_writes_all_outputs(tmp_path) -> None:
    write_params(tmp_path / "tiny.yaml")
    proc = run_stage(tmp_path, "--params", "tiny.yaml", "--out", "data/objects")
    assert proc.returncode == 0, proc.stderr
    out = tmp_path / "data" / "objects"
    table = pq.read_table(out / "objects.parquet")
    assert table.column_names == ["object_id", "class", "split", "parts", "mesh", "volume", "regenerations"]
    rows = table.to_pylist()
    assert len(rows) == 3 * len(CLASSES)
    for row in rows:
        assert (tmp_path / row["mesh"]).is_file()  # repository-relative path
        assert json.loads(row["parts"])["primitives"]
    assert len(list((out / "meshes").glob("*.ply"))) == len(rows)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["total_objects"] == len(rows)
    assert summary["total_regenerations"] == sum(r["regenerations"] for r in rows)
    assert summary["objects"]["mug"] == {"train": 1, "val": 1, "test": 1}
    assert not [p for p in (tmp_path / "data").iterdir() if p.name != "objects"]  # no temp dirs


def test_stage_bad_value_exits_2_with_one_line(tmp_path) -> None:
    write_params(tmp_path / "bad.yaml", circle_segments=4)
    proc = run_stage(tmp_path, "--params", "bad.yaml", "--out", "data/objects")
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and "synth.circle_segments" in lines[0]
    assert not (tmp_path / "data" / "objects").exists()


def test_stage_bad_split_sum_and_missing_file(tmp_path) -> None:
    write_params(tmp_path / "bad.yaml", splits={"train": 0.5, "val": 0.1, "test": 0.1})
    proc = run_stage(tmp_path, "--params", "bad.yaml")
    assert proc.returncode == 2 and "synth.splits" in proc.stderr and "Traceback" not in proc.stderr
    proc = run_stage(tmp_path, "--params", "missing.yaml")
    assert proc.returncode == 2 and proc.stderr.startswith("error: ") and "not found" in proc.stderr
