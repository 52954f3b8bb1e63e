"""``python -m dsq recognise`` imports only what it needs (docs/performance.md, "Start-up"):
``import dsq.cli`` and the recognition modules load none of the heavy libraries, and a whole
recognise run on an NPY or a PLY cloud none either (the PLY reader is numpy's, dsq.cloud.ply):
never trimesh, open3d, pyarrow, mujoco or matplotlib (checked in fresh interpreters,
through ``sys.modules``)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from dsq.cloud.io import write_cloud_ply
from tests.conftest import ROOT

#: Libraries the recognise path must not load (each costs 0.1–0.9 s of start-up, or more).
HEAVY = ("open3d", "trimesh", "pyarrow", "mujoco", "manifold3d", "matplotlib")

#: The modules ``recognise`` runs: the command, the cloud's checks, the networks, the estimate.
RECOGNISE_MODULES = ("dsq.cli", "dsq.cloud.io", "dsq.cloud.viewpoint", "dsq.estimate.recognition",
                     "dsq.estimate.hypotheses", "dsq.estimate.visibility", "dsq.estimate.table",
                     "dsq.data.samples", "dsq.shape.surface", "dsq.nets.sdsfn", "dsq.nets.segmentation",
                     "dsq.nets.model_file")

_LOADED = "import json, sys; print(json.dumps(sorted({m.split('.')[0] for m in sys.modules} & set(%r))))"


def _loaded_after(code: str) -> list[str]:
    """The :data:`HEAVY` packages loaded once ``code`` has run in a fresh interpreter."""
    run = subprocess.run([sys.executable, "-c", code + "\n" + _LOADED % (HEAVY,)], cwd=ROOT, capture_output=True,
                         text=True, timeout=300)
    assert run.returncode == 0, run.stderr[-3000:]
    return json.loads(run.stdout.strip().splitlines()[-1])


def test_the_command_line_module_loads_no_heavy_library_nor_torch() -> None:
    loaded = _loaded_after("import sys\nimport dsq.cli\nassert 'torch' not in sys.modules, 'dsq.cli imported torch'")
    assert loaded == [], f"import dsq.cli loaded {loaded}"


def test_the_recognition_modules_load_no_heavy_library() -> None:
    loaded = _loaded_after("\n".join(f"import {name}" for name in RECOGNISE_MODULES))
    assert loaded == [], f"importing the recognise path's modules loaded {loaded}"


def _box_view(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """The three faces of a 6 × 4 × 10 cm box on z = 0 that a camera at (0.35, 0.1, 0.45) sees
    (about 5,000 points), in the camera's frame (so the viewpoint is the origin)."""
    half = np.array([0.03, 0.02, 0.05])
    centre = np.array([0.0, 0.0, 0.05])
    eye = np.array([0.35, 0.1, 0.45])
    faces = []
    for axis in range(3):
        others = [a for a in range(3) if a != axis]
        count = int(4e5 * (2 * half[others[0]]) * (2 * half[others[1]]))
        face = np.empty((count, 3))
        face[:, axis] = half[axis]
        for a in others:
            face[:, a] = rng.uniform(-half[a], half[a], count)
        faces.append(face)
    points = np.concatenate(faces) + centre
    return points - eye, np.zeros(3)


#: What a recognise run may load: nothing heavy, on a PLY (read with numpy, dsq.cloud.ply) as on
#: an NPY (the outlier filter runs on scipy, tests/test_cloud_outliers.py).
RUN_NEEDS = {".npy": [], ".ply": []}


@pytest.mark.parametrize("suffix", [".ply", ".npy"])
def test_a_recognise_run_loads_only_the_libraries_its_steps_use(tmp_path: Path, suffix: str) -> None:
    points, viewpoint = _box_view(np.random.default_rng(0))
    cloud = tmp_path / f"box{suffix}"
    if suffix == ".ply":
        write_cloud_ply(cloud, points)
    else:
        np.save(cloud, points)
    args = [str(cloud), "--viewpoint=" + ",".join(map(str, viewpoint)), "--models", str(ROOT / "dsq" / "weights"),
            "--out", str(tmp_path / "shapes.json")]
    loaded = _loaded_after(f"import dsq.cli\nassert dsq.cli.main(['recognise', *{args!r}]) == 0")
    assert loaded == RUN_NEEDS[suffix], f"python -m dsq recognise on a {suffix} cloud loaded {loaded}"
    assert json.loads((tmp_path / "shapes.json").read_text())["primitives"]


def test_python_m_dsq_pauses_the_collector_for_its_imports_and_resumes_it_once_loaded(tmp_path: Path) -> None:
    """``python -m dsq`` (its ``__main__``, run as the interpreter runs it) imports with the cyclic
    collector paused; once the networks are loaded it runs again, the imports' objects frozen."""
    points, viewpoint = _box_view(np.random.default_rng(0))
    np.save(tmp_path / "box.npy", points)
    argv = ["dsq", "recognise", str(tmp_path / "box.npy"), "--viewpoint=0,0,0", "--models",
            str(ROOT / "dsq" / "weights"), "--out", str(tmp_path / "shapes.json")]
    code = ("import gc, json, runpy, sys\n"
            "import dsq.cli as cli\n"
            "states, load = [], cli._recogniser\n"
            "def spy(args):\n"
            "    states.append([gc.isenabled(), gc.get_freeze_count() > 0])\n"
            "    out = load(args)\n"
            "    states.append([gc.isenabled(), gc.get_freeze_count() > 0])\n"
            "    return out\n"
            "cli._recogniser = spy\n"
            "cli.exit_with = lambda status: print(json.dumps([status, states]))\n"
            f"sys.argv = {argv!r}\n"
            "runpy.run_module('dsq', run_name='__main__', alter_sys=True)\n")
    run = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr[-3000:]
    status, states = json.loads(run.stdout.strip().splitlines()[-1])
    assert status == 0
    assert states == [[False, False], [True, True]]


def test_the_collector_resumes_only_after_a_pause_it_was_told_of() -> None:
    import gc

    import dsq.cli as cli

    assert gc.isenabled()
    gc.disable()  # a user's own choice: not resumed
    try:
        cli._resume_collector()
        assert not gc.isenabled()
        cli._collector_paused = True  # as run() leaves it
        cli._resume_collector()
        assert gc.isenabled() and gc.get_freeze_count() > 0
        cli._resume_collector()  # once only
        assert gc.isenabled()
    finally:
        gc.unfreeze()
        gc.enable()
