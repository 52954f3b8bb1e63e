"""The estimated mass properties a planner ranks by: a solid's volume, centre of mass and size.

Uniform density throughout (the planner's assumed density, :class:`dsq.grasp.planner.PlannerSettings`,
turns the volume into a mass). Each planner geometry (:meth:`dsq.grasp.planner.PlannerGeometry.mass_properties`)
estimates its solid with the function here that fits it:

- **a closed triangle mesh** (:func:`mesh_properties`, consistently outward-wound; :func:`convex_properties`,
  convex with any winding): exact for the mesh, by the divergence theorem as a fan of
  tetrahedra from a reference point o (the vertices' mean): a face (a, b, c) adds the signed
  volume V_f = det(a − o, b − o, c − o) / 6 at the centroid (o + a + b + c) / 4;
- **a union of DSQs** (:func:`union_properties`): the parts' meshes, each exact as above (the
  planner's coarse ``dsq_mesh``, whose chords cut corners: about 1 % below the true volume),
  minus what their overlaps count more than once. A point covered by k >= 2 parts is counted k
  times by the parts' sum, so the union is Σ_i (V_i, V_i c_i) − ∫ (k(x) − 1)₊ (1, x) dx. The
  integrand vanishes outside every pair's box intersection B_ij (a point in two parts is in
  both their bounding boxes), so the integral is taken by the midpoint rule on a regular
  ``grid`` × ``grid`` × ``grid`` lattice in each non-empty B_ij, each point weighted by
  1 / (the number of those boxes that contain it), a partition of unity over their union, so
  no overlap is counted twice whatever the number of parts that meet there. Occupancy is the
  parts' exact implicit inside test (:func:`dsq.shape.implicit.log_implicit_posed`).
  Deterministic (no random draws); exact for disjoint parts, converging as the lattice is
  refined otherwise. The lattice spans each box exactly (no padding), so faces flush with a
  box's sides, the common case, cost nothing; the rest is the midpoint rule's error where a
  surface crosses a cell. Measured at the default 12³ against manifold3d's boolean union of the
  same meshes: a body and shoulder overlapping by a fifth of the union, 0.2 % of the union
  (0.1 % at 48³); the same part three times over, 1.2 % of the part; centres of mass within
  0.2 mm. That is far inside the assumed density's error (the Table 4.3 objects' densities
  span a factor of 30). The boolean union itself measured 15 ms for a three-part bottle on a
  loaded 2-core machine, this 2–4 ms;
- **the gravity-aligned box** (:func:`box_properties`): its volume and centre;
- **the observed points** of the raw planner: their convex hull extruded to the table, the
  hull baseline's one completion (:func:`dsq.grasp.hull.support_hull`), as a convex solid;
  their centroid and zero volume when that hull has none (then the weight terms vanish).

The ``radius`` of each estimate, the largest distance from the centre of mass to the solid's
vertices, is the object's size: the closing line of any grasp (which passes through two
surface points) lies no farther than that from the centre of mass, which normalises the
weight-aware ranking's lever (:mod:`dsq.grasp.planner`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from dsq.shape.implicit import log_implicit_posed
from dsq.shape.primitive import DSQ

__all__ = [
    "GRID",
    "MassProperties",
    "box_properties",
    "convex_properties",
    "mesh_properties",
    "union_properties",
]

#: Points per axis of the lattice in each overlap box (:func:`union_properties`).
GRID = 12


@dataclass(frozen=True)
class MassProperties:
    """A uniform solid: ``volume`` (m³, >= 0), ``centre`` (3,) its centre of mass and ``radius``
    (m) the largest distance from the centre to the solid (module docstring)."""

    volume: float
    centre: np.ndarray
    radius: float

    def __post_init__(self) -> None:
        centre = np.asarray(self.centre, dtype=np.float64).reshape(3)
        object.__setattr__(self, "centre", centre)
        if not (np.isfinite(self.volume) and self.volume >= 0.0 and np.all(np.isfinite(centre))
                and np.isfinite(self.radius) and self.radius >= 0.0):
            raise ValueError(f"MassProperties: need a finite volume >= 0, centre and radius >= 0, got "
                             f"{self.volume}, {centre.tolist()}, {self.radius}")

    def mass(self, density: float) -> float:
        """The mass (kg) at ``density`` (kg/m³)."""
        return float(density) * self.volume

    @classmethod
    def of(cls, volume: float, centre: np.ndarray, vertices: np.ndarray) -> "MassProperties":
        """``volume`` at ``centre`` (3,), sized by ``vertices`` (v, 3) of the solid."""
        centre = np.asarray(centre, dtype=np.float64).reshape(3)
        vertices = np.asarray(vertices, dtype=np.float64).reshape(-1, 3)
        radius = float(np.sqrt(np.max(np.sum((vertices - centre) ** 2, axis=1), initial=0.0)))
        return cls(float(volume), centre, radius)


def _fan(vertices: np.ndarray, faces: np.ndarray, signed: bool) -> tuple[float, np.ndarray]:
    """Volume and centre of the tetrahedra fan of a closed mesh (module docstring)."""
    vertices = np.asarray(vertices, dtype=np.float64).reshape(-1, 3)
    origin = vertices.mean(axis=0)
    t = vertices[np.asarray(faces, dtype=np.int64)] - origin  # (f, 3, 3)
    volumes = np.einsum("fi,fi->f", t[:, 0], np.cross(t[:, 1], t[:, 2])) / 6.0
    if not signed:
        volumes = np.abs(volumes)
    total = float(volumes.sum())
    if not total > 0.0:
        return 0.0, origin
    return total, origin + (volumes @ t.sum(axis=1)) / (4.0 * total)


def mesh_properties(vertices: np.ndarray, faces: np.ndarray) -> MassProperties:
    """The solid inside a closed, outward-wound triangle mesh: ``vertices`` (v, 3), ``faces``
    (f, 3) indices (exact for the mesh; zero volume at the vertices' mean when it encloses none)."""
    volume, centre = _fan(vertices, faces, signed=True)
    return MassProperties.of(volume, centre, vertices)


def convex_properties(vertices: np.ndarray, faces: np.ndarray) -> MassProperties:
    """The solid inside a closed convex triangle mesh of any winding (e.g.
    :class:`dsq.grasp.hull.Polytope`): the fan from the vertices' mean, an interior point."""
    volume, centre = _fan(vertices, faces, signed=False)
    return MassProperties.of(volume, centre, vertices)


def box_properties(centre: np.ndarray, extents: np.ndarray, corners: np.ndarray) -> MassProperties:
    """A box of full side lengths ``extents`` (3,) about ``centre`` (3,), sized by its
    ``corners`` (8, 3)."""
    return MassProperties.of(float(np.prod(extents)), centre, corners)


def _grid(low: np.ndarray, high: np.ndarray, count: int) -> tuple[np.ndarray, float]:
    """Midpoints (count³, 3) of a regular lattice on the box [low, high] and a cell's volume."""
    step = (high - low) / count
    axes = [low[i] + (np.arange(count) + 0.5) * step[i] for i in range(3)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3), float(np.prod(step))


def union_properties(dsqs: Sequence[DSQ], meshes: Sequence, grid: int = GRID) -> MassProperties:
    """The union of ``dsqs`` (P >= 1) from their closed meshes ``meshes`` (P, each with
    ``vertices`` and outward ``faces``, e.g. ``dsq_mesh``): the parts' sum less the overlaps'
    excess on a ``grid``³ lattice per overlapping pair (module docstring)."""
    if len(dsqs) == 0 or len(dsqs) != len(meshes):
        raise ValueError(f"union_properties: need one mesh per DSQ (at least one), got {len(dsqs)}, {len(meshes)}")
    vertices = np.concatenate([np.asarray(m.vertices, dtype=np.float64) for m in meshes])
    starts = np.cumsum([0] + [len(m.vertices) for m in meshes[:-1]])
    faces = np.concatenate([np.asarray(m.faces, dtype=np.int64) + s for m, s in zip(meshes, starts)])
    volume, centre = _fan(vertices, faces, signed=True)  # the parts' sum: one fan over all their faces
    moment = volume * centre
    if len(dsqs) > 1:
        # The parts' boxes are their meshes' (vertices on the surface): a bulge between vertices
        # past them is thinner than the chords' error, and a padded lattice would misplace flat faces.
        low = np.stack([np.asarray(m.vertices).min(axis=0) for m in meshes])
        high = np.stack([np.asarray(m.vertices).max(axis=0) for m in meshes])
        first, second = np.triu_indices(len(dsqs), k=1)
        box_low, box_high = np.maximum(low[first], low[second]), np.minimum(high[first], high[second])
        meet = np.all(box_low < box_high, axis=1)
        box_low, box_high = box_low[meet], box_high[meet]
        params = np.stack([d.params for d in dsqs])
        poses = np.stack([d.pose for d in dsqs])
        for lo, hi in zip(box_low, box_high):  # a loop over the overlapping pairs (a few)
            points, cell = _grid(lo, hi, grid)
            log_f = log_implicit_posed(np.broadcast_to(points, (len(dsqs), *points.shape)), params, poses)
            excess = np.maximum((log_f <= 0.0).sum(axis=0) - 1, 0).astype(np.float64)
            if not excess.any():
                continue
            covering = np.all((points[:, None] >= box_low) & (points[:, None] <= box_high), axis=2).sum(axis=1)
            weight = cell * excess / covering
            volume -= float(weight.sum())
            moment = moment - weight @ points
    if not volume > 0.0:
        return MassProperties.of(0.0, vertices.mean(axis=0), vertices)
    return MassProperties.of(volume, moment / volume, vertices)
