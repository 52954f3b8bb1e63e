"""The multi-start ICP baseline (thesis §4.3.3, after Lin et al. 2020): match each observed
segment against a discrete library of primitive shapes and keep the best-fitting one.

Library
-------
For each of the six primitive families, :data:`LIBRARY_GRID` gives the range of each shape
parameter as a fraction of the segment's size ``s`` (its largest extent along its PCA axes),
and the library takes ``values`` evenly spaced values of every parameter (5 by default:
box 125 templates, ellipsoid 125, cylinder 25, cone 25, truncated cone 125, truncated torus
125). Sizes relative to the segment make one library serve a 3 cm handle and a 20 cm box.
Each template is an exact DSQ of the §2 table, so the winner is reported as a DSQ.

Starts
------
Every template is tried in the orientations its symmetry leaves distinct (:func:`orientations`;
box and ellipsoid need one, since their libraries hold every permutation of the sides; the
cylinder three; cone and truncated cone six; the torus twelve): 2,725 starts for 5 values.
Each start is placed in the segment's PCA frame with its centre behind the observed points
along the viewing direction, by the template's half-depth, so its camera-facing side meets
the points.

Search
------
Coarse to fine, all in open3d point-to-plane ICP (``registration_icp``; the targets are
area-uniform surface points of the template with their analytic normals). Every start gets a
short coarse run (:data:`COARSE_POINTS` segment points against :data:`COARSE_TEMPLATE_POINTS`
template points, :data:`COARSE_ITERATIONS` iterations, correspondence distance
``max_distance · s``), ranked by truncated squared error; the ``refine_top`` best rerun from
their coarse result on the whole segment against ``template_points`` template points, and the
result with the highest fitness (fraction of segment points within ``fitness_distance · s``
of the template, ``evaluate_registration``) wins, ties broken by the lower inlier RMSE.
``refine_top = 0`` refines every start. A first version ranked the starts without ICP, by
the radial distance at the start pose, and was much weaker (docs/evaluation.md): the start
poses are too rough to rank templates before ICP has moved them. open3d runs single-threaded
here (:func:`_single_threaded`) so that results are deterministic.
"""

from __future__ import annotations

import contextlib
import itertools
import math
from dataclasses import dataclass
from functools import lru_cache
from typing import Iterator

import numpy as np
import open3d as o3d

from dsq.cloud.frames import apply_transform, canonical_frame, invert_transform
from dsq.objects.primitives import FAMILIES, Primitive, dsq_params
from dsq.seeding import rng_for
from dsq.shape.primitive import DSQ, PARAM_NAMES
from dsq.shape.surface import sample_surface

#: Shape-parameter ranges per family, as fractions of the segment size s (the arc angle in
#: radians, the radius ratios dimensionless).
LIBRARY_GRID: dict[str, dict[str, tuple[float, float]]] = {
    "box": {"sx": (0.2, 1.0), "sy": (0.2, 1.0), "sz": (0.2, 1.0)},
    "ellipsoid": {"ax": (0.1, 0.5), "ay": (0.1, 0.5), "az": (0.1, 0.5)},
    "cylinder": {"radius": (0.05, 0.45), "height": (0.2, 1.0)},
    "cone": {"radius": (0.1, 0.5), "height": (0.3, 1.1)},
    "truncated_cone": {"radius_bottom": (0.1, 0.5), "top / bottom": (0.3, 0.75), "height": (0.3, 1.1)},
    "truncated_torus": {"ring_radius": (0.3, 0.7), "tube / ring": (0.15, 0.4), "arc_angle": (0.5 * math.pi, 1.5 * math.pi)},
}
#: Coarse ICP pass (every start): segment points, template points, iterations.
COARSE_POINTS = 48
COARSE_TEMPLATE_POINTS = 300
COARSE_ITERATIONS = 10
#: Smallest half-extent of a template (m), the §2 lower bound.
A_FLOOR = 0.005


@dataclass(frozen=True)
class Template:
    """A unit-size library shape (s = 1): its family and exact DSQ params (8,) at s = 1."""

    family: str
    params: tuple[float, ...]

    def scaled(self, size: float) -> np.ndarray:
        """Params (8,) of the template for a segment of size ``size`` (m)."""
        p = np.asarray(self.params, dtype=np.float64).copy()
        p[0:3] = np.maximum(p[0:3] * size, A_FLOOR)
        p[6] = p[6] / size
        return p


def _primitive(family: str, values: dict[str, float]) -> Primitive:
    if family == "truncated_cone":
        rb = values["radius_bottom"]
        return Primitive(family, {"radius_bottom": rb, "radius_top": rb * values["top / bottom"], "height": values["height"]})
    if family == "truncated_torus":
        ring = values["ring_radius"]
        return Primitive(family, {"ring_radius": ring, "tube_radius": ring * values["tube / ring"],
                                  "arc_angle": values["arc_angle"]})
    return Primitive(family, values)


@lru_cache(maxsize=8)
def library(values: int = 5) -> tuple[Template, ...]:
    """All templates: every combination of ``values`` evenly spaced values per parameter of
    each family's :data:`LIBRARY_GRID` ranges (``values`` ** parameters per family)."""
    templates = []
    for family in FAMILIES:
        grid = LIBRARY_GRID[family]
        axes = [np.linspace(lo, hi, values) for lo, hi in grid.values()]
        for combo in itertools.product(*axes):
            named = dsq_params(_primitive(family, dict(zip(grid, map(float, combo)))))
            templates.append(Template(family, tuple(float(named[n]) for n in PARAM_NAMES)))
    return tuple(templates)


def _about_z(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


#: Proper rotations putting the DSQ z axis on PCA z, x and y (columns: DSQ axes in PCA frame).
_AXES = (np.eye(3), np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]),
         np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]]))
_FLIP = np.diag([1.0, -1.0, -1.0])  # half a turn about x: z → −z
@lru_cache(maxsize=None)
def _orientation_set(family: str) -> np.ndarray:
    if family in ("box", "ellipsoid"):
        return np.eye(3)[None]
    if family == "cylinder":
        return np.stack(_AXES)
    if family in ("cone", "truncated_cone"):
        return np.stack([r @ f for r in _AXES for f in (np.eye(3), _FLIP)])
    return np.stack([r @ _about_z(q * math.pi / 2) for r in _AXES for q in range(4)])


def orientations(family: str) -> np.ndarray:
    """Initial rotations (R, 3, 3) of a template of ``family`` in the segment's PCA frame: the
    orientations its symmetry leaves distinct (1 box or ellipsoid, 3 cylinder, 6 cone or
    truncated cone, 12 truncated torus: the bending direction matters too)."""
    return _orientation_set(family).copy()


@dataclass
class Starts:
    """Every (template, orientation) start: ``template`` (C,) library index, ``params`` (C, 8)
    at the segment's size, ``pose`` (C, 4, 4) in the PCA frame."""

    template: np.ndarray
    params: np.ndarray
    pose: np.ndarray


def place_starts(templates: tuple[Template, ...], size: float, view: np.ndarray) -> Starts:
    """Starts for a segment of ``size`` (m) seen along the unit direction ``view`` (3,) (camera
    to segment, PCA frame; zeros: unknown): each template centred at the segment centroid
    (the PCA origin), moved back along ``view`` by its half-depth (the conservative box's
    support in that direction), so its front surface lies near the observed points."""
    index, params, poses = [], [], []
    for i, t in enumerate(templates):
        p = t.scaled(size)
        for rotation in _orientation_set(t.family):
            half = np.array([p[0], p[1], p[2]]) * np.array([1 + abs(p[5]), 1 + abs(p[5]), 1.0])
            depth = float(np.abs(rotation.T @ view) @ half)
            pose = np.eye(4)
            pose[:3, :3] = rotation
            pose[:3, 3] = view * depth
            index.append(i)
            params.append(p)
            poses.append(pose)
    return Starts(np.asarray(index), np.asarray(params), np.asarray(poses))


@lru_cache(maxsize=4096)
def _unit_surface(template: Template, count: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = rng_for(seed, repr(template))
    return sample_surface(DSQ(np.asarray(template.params)), count, rng)


def template_surface(templates: tuple[Template, ...], index: int, size: float, count: int, seed: int = 0
                     ) -> tuple[np.ndarray, np.ndarray]:
    """Area-uniform surface points (count, 3) and normals (count, 3) of template ``index`` at
    segment size ``size``, in its canonical frame. A DSQ's surface scales with its lengths (a
    and 1/b), so the unit template is sampled once and scaled; a template clipped by
    :data:`A_FLOOR` is sampled as it is."""
    template = templates[index]
    params = template.scaled(size)
    if np.any(np.asarray(template.params[0:3]) * size < A_FLOOR):
        return sample_surface(DSQ(params), count, rng_for(seed, index))
    points, normals = _unit_surface(template, count, seed)
    return points * size, normals


@dataclass
class ICPResult:
    """The winning template as a DSQ (in the segment's input frame), its family, and open3d's
    fitness and inlier RMSE (m) at the fitness distance."""

    dsq: DSQ
    family: str
    fitness: float
    rmse: float


def _cloud(points: np.ndarray, normals: np.ndarray | None = None) -> o3d.geometry.PointCloud:
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.ascontiguousarray(points, dtype=np.float64)))
    if normals is not None:
        cloud.normals = o3d.utility.Vector3dVector(np.ascontiguousarray(normals, dtype=np.float64))
    return cloud


def _icp(source: o3d.geometry.PointCloud, target: o3d.geometry.PointCloud, distance: float, init: np.ndarray,
         iterations: int) -> o3d.pipelines.registration.RegistrationResult:
    return o3d.pipelines.registration.registration_icp(
        source, target, distance, init, o3d.pipelines.registration.TransformationEstimationPointToPlane(),
        o3d.pipelines.registration.ICPConvergenceCriteria(1e-6, 1e-6, iterations))


def _robust_mse(result: o3d.pipelines.registration.RegistrationResult, distance: float) -> float:
    """Truncated squared error of an ICP result: inliers count their squared distance, the
    rest ``distance``² each (lower is better; one number that rewards coverage and fit)."""
    f = result.fitness
    return f * result.inlier_rmse**2 + (1.0 - f) * distance**2


@contextlib.contextmanager
def _single_threaded() -> Iterator[None]:
    """open3d's multi-threaded ICP reductions differ run to run at the 1e-14 level, which
    flips knife-edge choices between templates; one thread makes the baseline deterministic
    (and costs little on point sets this small)."""
    before = o3d.utility.get_max_threads()
    o3d.utility.set_max_threads(1)
    try:
        yield
    finally:
        o3d.utility.set_max_threads(before)


def icp_fit(points: np.ndarray, view: np.ndarray | None = None, values: int = 5, refine_top: int = 32,
            template_points: int = 2000, max_distance: float = 0.1, fitness_distance: float = 0.03,
            iterations: int = 30, seed: int = 0, coarse_points: int = COARSE_POINTS,
            coarse_template_points: int = COARSE_TEMPLATE_POINTS, coarse_iterations: int = COARSE_ITERATIONS
            ) -> ICPResult:
    """The library shape that best explains one segment ``points`` (n, 3), seen along the
    direction ``view`` (3,) in the same frame (camera → object; None: unknown).

    Coarse to fine: open3d ICP from *every* start on ``coarse_points`` of the segment against
    ``coarse_template_points`` of the template (``coarse_iterations``), ranked by truncated
    squared error; the ``refine_top`` best (all for 0) rerun from their coarse result on the
    full segment against ``template_points`` (``iterations``), and the highest fitness at
    ``fitness_distance`` wins, ties broken by the lower inlier RMSE. ``max_distance`` and
    ``fitness_distance`` are fractions of the segment size: ICP's correspondence distance and
    the distance that counts a point as fitted.
    """
    with _single_threaded():
        return _icp_fit(np.asarray(points, dtype=np.float64), view, values, refine_top, template_points,
                        max_distance, fitness_distance, iterations, seed, coarse_points, coarse_template_points,
                        coarse_iterations)


def _icp_fit(points: np.ndarray, view: np.ndarray | None, values: int, refine_top: int, template_points: int,
             max_distance: float, fitness_distance: float, iterations: int, seed: int, coarse_points: int,
             coarse_template_points: int, coarse_iterations: int) -> ICPResult:
    frame = canonical_frame(points)
    local = apply_transform(frame, points)
    size = float(np.ptp(local, axis=0).max())
    if size <= 0.0:
        raise ValueError("icp_fit needs a segment with a non-zero extent")
    direction = np.zeros(3) if view is None else frame[:3, :3] @ np.asarray(view, dtype=np.float64)
    norm = float(np.linalg.norm(direction))
    direction = direction / norm if norm > 0 else direction
    templates = library(values)
    starts = place_starts(templates, size, direction)
    distance = max_distance * size

    # Coarse pass: targets in each template's own frame, the start pose as ICP's initial guess.
    coarse_source = _cloud(local[np.linspace(0, len(local) - 1, min(coarse_points, len(local))).astype(np.int64)])
    coarse_targets: dict[int, o3d.geometry.PointCloud] = {}
    coarse = []
    for c in range(len(starts.template)):
        t = int(starts.template[c])
        if t not in coarse_targets:
            coarse_targets[t] = _cloud(*template_surface(templates, t, size, coarse_template_points, seed))
        # ICP aligns the segment to the template: its initial guess is the start pose inverted.
        result = _icp(coarse_source, coarse_targets[t], distance, invert_transform(starts.pose[c]), coarse_iterations)
        coarse.append((_robust_mse(result, distance), c, np.asarray(result.transformation)))
    coarse.sort(key=lambda item: (item[0], item[1]))
    finalists = coarse if refine_top <= 0 else coarse[:refine_top]

    source = _cloud(local)
    best: tuple[float, float, int, np.ndarray] | None = None
    for _, c, init in finalists:
        target = _cloud(*template_surface(templates, int(starts.template[c]), size, template_points, seed))
        fit = _icp(source, target, distance, init, iterations)
        check = o3d.pipelines.registration.evaluate_registration(source, target, fitness_distance * size,
                                                                 fit.transformation)
        if best is None or (check.fitness, -check.inlier_rmse) > (best[0], -best[1]):
            best = (check.fitness, check.inlier_rmse, c, np.asarray(fit.transformation))
    assert best is not None
    fitness, rmse, c, transform = best
    # The transform maps the segment (PCA frame) into the template's frame: the template sits
    # at its inverse.
    template = templates[starts.template[c]]
    dsq = DSQ(starts.params[c], invert_transform(frame) @ invert_transform(transform), label=template.family)
    return ICPResult(dsq, template.family, float(fitness), float(rmse))
