"""Visibility-consistent refinement: the terms on known shapes, their gradients, a recovery,
and the viewpoint checks of the command line."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from dsq.cloud.viewpoint import ViewpointError, check_viewpoint
from dsq.config import load_params
from dsq.estimate.visibility import VisibilityWeights, refine_union, view_evidence, visibility_terms
from dsq.metrics.iou import iou_dsqs
from dsq.objects.mesh_io import LabelledMesh
from dsq.render.settings import RenderSettings
from dsq.render.views import render_mesh
from dsq.shape.primitive import DSQ
from dsq.shape.surface import dsq_mesh
from tests.conftest import ROOT, run_in

CYLINDER = DSQ.from_named(a1=0.03, a2=0.03, a3=0.06, e1=0.1, e2=1.0)


@pytest.fixture(scope="module")
def view() -> tuple[np.ndarray, np.ndarray]:
    """One noisy rendered view of :data:`CYLINDER` (small profile camera): points (n, 3), camera (3,)."""
    mesh = dsq_mesh(CYLINDER, 48)
    labelled = LabelledMesh(np.asarray(mesh.vertices), np.asarray(mesh.faces), np.zeros(len(mesh.faces), np.int64))
    views, _ = render_mesh(labelled, "test-cylinder", RenderSettings.from_params(load_params(ROOT / "params.yaml")))
    return views[5].points.astype(np.float64), views[5].camera_pose[:3, 3].copy()


def _terms(dsq: DSQ, evidence, grad: bool = False):
    params = torch.tensor(dsq.params, dtype=torch.float32, requires_grad=grad)
    pose = torch.tensor(evidence.frame @ dsq.pose, dtype=torch.float32, requires_grad=grad)
    return visibility_terms(params[None, None], pose[None, None], evidence), params, pose


def _toward_camera(dsq: DSQ, camera: np.ndarray, distance: float) -> DSQ:
    direction = (camera - dsq.pose[:3, 3]) / np.linalg.norm(camera - dsq.pose[:3, 3])
    moved = DSQ(dsq.params.copy(), dsq.pose.copy())
    moved.pose[:3, 3] += distance * direction
    return moved


def test_the_true_shape_leaves_free_space_and_background_empty(view) -> None:
    points, camera = view
    evidence = view_evidence(points, camera)
    assert min(evidence.counts.values()) > 0
    terms, _, _ = _terms(CYLINDER, evidence)
    assert float(terms["free"]) == 0.0 and float(terms["silhouette"]) == 0.0
    assert float(terms["surface"]) < 1e-3  # the noise alone


def test_a_shape_that_occludes_the_points_is_penalised_with_finite_gradients(view) -> None:
    points, camera = view
    evidence = view_evidence(points, camera)
    terms, params, pose = _terms(_toward_camera(CYLINDER, camera, 0.01), evidence, grad=True)
    assert float(terms["free"].detach()) > 1e-4
    terms["free"].sum().backward()
    assert torch.isfinite(params.grad).all() and torch.isfinite(pose.grad).all()
    assert float(pose.grad[:3, 3].abs().sum()) > 0.0
    grown = DSQ(CYLINDER.params * [1.0, 1.0, 1.4, 1, 1, 1, 1, 1], CYLINDER.pose)  # longer than the silhouette
    assert float(_terms(grown, evidence)[0]["silhouette"]) > 1e-5


def test_refinement_recovers_a_partial_cylinder(view) -> None:
    points, camera = view
    start = _toward_camera(CYLINDER, camera, 0.008)
    start.params[2] *= 1.2
    before = iou_dsqs([start], [CYLINDER])
    # No prior: from a perturbed start there is no network estimate to stay near.
    refined = refine_union([start], view_evidence(points, camera), steps=80, lr=0.02,
                           weights=VisibilityWeights(prior=0.0))
    after = iou_dsqs(refined, [CYLINDER])
    assert before < 0.75 and after >= 0.9, (before, after)


def test_refinement_is_deterministic(view) -> None:
    points, camera = view
    start = _toward_camera(CYLINDER, camera, 0.005)
    a = refine_union([start], view_evidence(points, camera), steps=5)
    b = refine_union([start], view_evidence(points, camera), steps=5)
    assert np.array_equal(a[0].params, b[0].params) and np.array_equal(a[0].pose, b[0].pose)


@pytest.mark.parametrize("viewpoint,message", [
    ([np.nan, 0.0, 0.0], "finite"),
    ([0.2, 0.0, 0.0], "inside the cloud"),
    ([0.2, 0.015, 0.0], "inside the cloud"),  # 5 mm off the 40 cm slab: within its hull's 20 mm margin
    ([0.01, 0.035, 0.0], "beside or behind"),
])
def test_impossible_viewpoints_are_refused(viewpoint, message) -> None:
    slab = np.random.default_rng(0).uniform([0.0, -0.01, -0.1], [0.4, 0.01, 0.1], size=(2000, 3))
    with pytest.raises(ViewpointError, match=message):
        check_viewpoint(slab, np.array(viewpoint))
    assert np.array_equal(check_viewpoint(slab, np.array([0.2, 0.0, 0.6])), [0.2, 0.0, 0.6])


def test_a_viewpoint_near_a_point_of_a_small_cloud_is_refused() -> None:
    """Where the hull's margin is under 1 cm (a cloud under 20 cm), the 1 cm rule still holds."""
    patch = np.random.default_rng(0).uniform([-0.03, -0.03, 0.5], [0.03, 0.03, 0.5005], size=(800, 3))
    with pytest.raises(ViewpointError, match="mm from a point"):
        check_viewpoint(patch, np.array([0.0, 0.0, 0.492]))


@pytest.mark.parametrize("text,message", [("1,2", "three"), ("a,b,c", "three numbers"), ("0,0,inf", "finite")])
def test_malformed_viewpoints_get_one_line(tmp_path: Path, text: str, message: str) -> None:
    cloud = np.random.default_rng(0).normal(size=(500, 3)) * 0.03 + [0.0, 0.0, 0.5]
    np.save(tmp_path / "cloud.npy", cloud)
    run = run_in([sys.executable, "-m", "dsq", "recognise", str(tmp_path / "cloud.npy"), "--viewpoint", text,
                  "--models", str(tmp_path)], ROOT)
    assert run.returncode == 2 and run.stderr.count("\n") == 1 and "--viewpoint" in run.stderr, run.stderr
    assert message in run.stderr


def test_a_viewpoint_inside_the_cloud_gets_one_line(tmp_path: Path) -> None:
    cloud = np.random.default_rng(0).normal(size=(500, 3)) * 0.03
    np.save(tmp_path / "cloud.npy", cloud)
    run = run_in([sys.executable, "-m", "dsq", "recognise", str(tmp_path / "cloud.npy")], ROOT)
    assert run.returncode == 2 and run.stderr.count("\n") == 1 and "inside the cloud" in run.stderr, run.stderr


def test_a_pcd_viewpoint_is_read(tmp_path: Path) -> None:
    from dsq.cloud.io import pcd_viewpoint

    header = ("# .PCD v0.7\nVERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 1\nHEIGHT 1\n"
              "VIEWPOINT 0.1 0.2 0.3 1 0 0 0\nPOINTS 1\nDATA ascii\n0 0 1\n")
    (tmp_path / "c.pcd").write_text(header)
    assert np.allclose(pcd_viewpoint(tmp_path / "c.pcd"), [0.1, 0.2, 0.3])
    (tmp_path / "d.pcd").write_text(header.replace("VIEWPOINT 0.1 0.2 0.3 1 0 0 0\n", ""))
    assert pcd_viewpoint(tmp_path / "d.pcd") is None


def test_the_completion_term_in_closed_form() -> None:
    """Filled samples inside the union and empty ones outside cost nothing; a filled sample at
    radius 0.08 of a 5 cm sphere costs the pseudo-Huber of its distance 0.03 over L."""
    from dataclasses import replace

    from dsq.estimate.visibility import _pseudo_huber

    rng = np.random.default_rng(0)
    shell = rng.normal(size=(300, 3))
    shell = 0.05 * shell / np.linalg.norm(shell, axis=1, keepdims=True)
    evidence = view_evidence(shell[shell[:, 2] < 0], np.array([0.0, 0.0, -0.5]))
    params = torch.tensor([[[0.05, 0.05, 0.05, 1.0, 1.0, 0.0, 0.0, 0.0]]])
    pose = torch.eye(4)[None, None]
    inner, outer = torch.tensor([[0.0, 0.03, 0.0]]), torch.tensor([[0.08, 0.0, 0.0]])
    assert visibility_terms(params, pose, evidence)["completion"].item() == 0.0  # no completion: no term
    agree = replace(evidence, completion=(inner, outer))
    assert visibility_terms(params, pose, agree)["completion"].item() == pytest.approx(0.0, abs=1e-9)
    wrong = replace(evidence, completion=(outer, torch.zeros(0, 3)))
    expected = _pseudo_huber(torch.tensor(0.03 / evidence.scale)).item()
    assert visibility_terms(params, pose, wrong)["completion"].item() == pytest.approx(expected, rel=1e-4)
    empty_inside = replace(evidence, completion=(torch.zeros(0, 3), inner))  # 2 cm inside: relu(-d) = 0.02
    expected = _pseudo_huber(torch.tensor(0.02 / evidence.scale)).item()
    assert visibility_terms(params, pose, empty_inside)["completion"].item() == pytest.approx(expected, rel=1e-4)


@pytest.mark.parametrize("dtype", [torch.float64, torch.float32])
def test_the_surface_grid_lies_on_the_posed_deformed_surface(dtype: torch.dtype) -> None:
    """Every grid point, taken back to the canonical frame and undeformed, has log F = 0; the
    grid's gradient reaches every parameter and pose entry that moves it."""
    from dsq.estimate.visibility import surface_grid
    from dsq.shape.deformation import undeform
    from dsq.shape.implicit import log_implicit, to_canonical

    rng = np.random.default_rng(4)
    params = np.column_stack([rng.uniform(0.02, 0.06, (6, 3)), rng.uniform(0.2, 1.8, (6, 2)),
                              rng.uniform(-0.5, 0.5, 6), rng.uniform(0.0, 3.0, 6), rng.uniform(-np.pi, np.pi, 6)])
    pose = np.repeat(np.eye(4)[None], 6, axis=0)
    angle = rng.uniform(-np.pi, np.pi, 6)
    pose[:, 0, 0], pose[:, 0, 1], pose[:, 1, 0], pose[:, 1, 1] = np.cos(angle), -np.sin(angle), np.sin(angle), np.cos(angle)
    pose[:, :3, 3] = rng.uniform(-0.1, 0.1, (6, 3))
    params_t = torch.tensor(params, dtype=dtype, requires_grad=True)
    pose_t = torch.tensor(pose, dtype=dtype)
    grid = surface_grid(params_t, pose_t)
    assert grid.shape == (6, 288, 3) and grid.dtype == dtype
    u, valid = undeform(to_canonical(grid.detach().double(), pose_t.double()), params_t.detach().double())
    assert bool(valid.all())
    # The poles and the meridians ω = 0, ±π/2, π put points on the axes, where the signed
    # powers' floor (1e-6) bends them: 30 % of the grid. The rest must be on the surface.
    away = (u.abs() > 1e-4).all(-1)
    assert float(away.double().mean()) > 0.65
    tolerance = 1e-6 if dtype == torch.float64 else 5e-3
    assert float(log_implicit(u, params_t.detach().double())[away].abs().max()) < tolerance
    (gradient,) = torch.autograd.grad(grid.sum(), params_t)
    assert bool(torch.isfinite(gradient).all()) and bool((gradient[:, :5].abs() > 0).all())
