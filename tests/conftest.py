"""Shared fixtures: a set of DSQs spanning the §2 ranges and the exact primitives."""

from __future__ import annotations

import math
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from dsq.shape.primitive import DSQ


def random_pose(rng: np.random.Generator) -> np.ndarray:
    """A random proper rigid transform (4, 4)."""
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    if np.linalg.det(q) < 0:
        q[:, 0] = -q[:, 0]
    pose = np.eye(4)
    pose[:3, :3] = q
    pose[:3, 3] = rng.uniform(-0.2, 0.2, size=3)
    return pose


#: The exact primitives of DESIGN.md §2 with their closed-form volumes (m³).
EXACT_PRIMITIVES: dict[str, tuple[dict[str, float], float]] = {
    "box": (dict(a1=0.03, a2=0.04, a3=0.05, e1=0.1, e2=0.1), 0.06 * 0.08 * 0.10),
    "ellipsoid": (dict(a1=0.03, a2=0.04, a3=0.05, e1=1.0, e2=1.0), 4 / 3 * math.pi * 0.03 * 0.04 * 0.05),
    "cylinder": (dict(a1=0.03, a2=0.03, a3=0.06, e1=0.1, e2=1.0), math.pi * 0.03**2 * 0.12),
    "truncated_cone": (
        dict(a1=0.03, a2=0.03, a3=0.05, e1=0.1, e2=1.0, k=(0.02 - 0.04) / 0.06),
        math.pi * 0.10 / 3 * (0.04**2 + 0.04 * 0.02 + 0.02**2),
    ),
    "cone": (dict(a1=0.02, a2=0.02, a3=0.05, e1=0.1, e2=1.0, k=-1.0), math.pi * 0.04**2 * 0.10 / 3),
    "truncated_torus": (
        dict(a1=0.012, a2=0.012, a3=0.06 * 2.0 / 2, e1=0.1, e2=1.0, b=1 / 0.06),
        math.pi * 0.012**2 * 0.06 * 2.0,
    ),
}


def _general_shapes() -> list[DSQ]:
    rng = np.random.default_rng(7)
    shapes = []
    for _ in range(12):
        a = rng.uniform(0.01, 0.15, size=3)
        k = rng.uniform(-0.9, 0.9)
        # The whole tapered cross-section stays on the near side of the bending axis, and
        # bending angles stay within ±π (beyond, the shape overlaps itself: no unique inverse).
        b_max = min(0.9 / (max(a[0], a[1]) * (1 + abs(k))), 0.95 * math.pi / a[2])
        shapes.append(
            DSQ.from_named(
                pose=random_pose(rng),
                a1=a[0], a2=a[1], a3=a[2],
                e1=rng.uniform(0.1, 1.9), e2=rng.uniform(0.1, 1.9),
                k=k, b=rng.uniform(0.0, b_max), alpha=rng.uniform(-math.pi, math.pi),
            )
        )
    return shapes


GENERAL_SHAPES = _general_shapes()


@pytest.fixture(params=range(len(GENERAL_SHAPES)), ids=lambda i: f"shape{i}")
def general_dsq(request: pytest.FixtureRequest) -> DSQ:
    return GENERAL_SHAPES[request.param]


ROOT = Path(__file__).parents[1]
#: What a copy of the repository needs to run the pipeline.
REPO_FILES = ["dsq", "stages", "profiles", "references", "dvc.yaml", "params.yaml", "pyproject.toml"]


def run_in(args: list[str], cwd: Path, timeout: float = 900) -> subprocess.CompletedProcess:
    """Run a command with this interpreter's environment first on PATH (as ``dvc`` stages
    call ``python``)."""
    env = {**os.environ, "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}"}
    return subprocess.run(args, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)


@pytest.fixture(scope="session")
def tiny_repo(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A copy of the repository on the ``tiny`` profile after a full ``dvc repro`` (once per
    test session: the recognition tests use its trained models)."""
    repo = tmp_path_factory.mktemp("repo")
    for name in REPO_FILES:
        src = ROOT / name
        if src.is_dir():
            shutil.copytree(src, repo / name, ignore=shutil.ignore_patterns("__pycache__"))
        else:
            shutil.copy(src, repo / name)
    assert run_in([sys.executable, "-m", "dvc", "init", "--no-scm", "-q"], repo).returncode == 0
    assert run_in([sys.executable, "-m", "dsq.profile", "use", "tiny"], repo).returncode == 0
    run = run_in([sys.executable, "-m", "dvc", "repro"], repo)
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    return repo


#: Top-down gripper rotation: approach z = −world z, closing y = world x, x = y × z.
TOP_DOWN = np.column_stack([np.cross([1.0, 0, 0], [0, 0, -1.0]), [1.0, 0, 0], [0, 0, -1.0]])
#: Side approach along world +y, closing along world x.
SIDE = np.column_stack([np.cross([1.0, 0, 0], [0, 1.0, 0]), [1.0, 0, 0], [0, 1.0, 0]])


def rigid(rotation: np.ndarray, origin: list[float] | np.ndarray) -> np.ndarray:
    """The (4, 4) pose of ``rotation`` (3, 3) and ``origin`` (3,)."""
    pose = np.eye(4)
    pose[:3, :3], pose[:3, 3] = rotation, origin
    return pose


def box_on_table(sx: float, sy: float, sz: float) -> DSQ:
    """A box of sides ``sx``, ``sy``, ``sz`` (m) resting on the table z = 0 (e = 0.1: the §2 box)."""
    return DSQ.from_named(pose=rigid(np.eye(3), [0, 0, sz / 2]), a1=sx / 2, a2=sy / 2, a3=sz / 2, e1=0.1, e2=0.1)


@pytest.fixture(scope="module")
def resting_box() -> tuple[np.ndarray, np.ndarray]:
    """One rendered view (tiny profile's camera) of a 5 × 6 × 9 cm box standing on the table
    z = 0: points (n, 3), camera (3,)."""
    import trimesh

    from dsq.config import load_params
    from dsq.objects.mesh_io import LabelledMesh
    from dsq.render.settings import RenderSettings
    from dsq.render.views import render_mesh

    box = trimesh.creation.box((0.05, 0.06, 0.09))
    mesh = LabelledMesh(np.asarray(box.vertices), np.asarray(box.faces), np.zeros(len(box.faces), np.int64))
    views, _ = render_mesh(mesh, "test-box", RenderSettings.from_params(load_params(ROOT / "profiles" / "tiny.yaml")))
    lift = np.array([0.0, 0.0, 0.045])
    return views[3].points.astype(np.float64) + lift, views[3].camera_pose[:3, 3] + lift
