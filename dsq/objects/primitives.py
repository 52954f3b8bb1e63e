"""The six primitive families: exact manifold3d solids and their exact DSQs (DESIGN.md §2).

Each family is built in the DSQ's own *canonical frame*, so a part placed with a 4×4 pose
``P`` has manifold ``primitive_manifold(p).transform(P[:3])`` and DSQ ``primitive_dsq(p, P)``,
and the two agree by construction. Canonical frames:

- box, ellipsoid, cylinder: centred at the origin, axes along x, y, z (height along z).
- cone, truncated cone: axis along z, centred at mid-height, base at z = −h/2, tip / top
  at z = +h/2.
- truncated torus: the tube's centre line passes through the origin, the ring centre (the
  bending centre) is at (R, 0, 0), the arc lies in the x–z plane and spans θ symmetrically
  about the origin; the tube's tangent at the origin is +z (DSQ bending with alpha = 0,
  b = 1/R, a3 = R θ / 2).

Dimensions are in metres; angles in radians.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Mapping

import manifold3d as mf
import numpy as np

from dsq.shape.primitive import DSQ

#: The primitive families, which are also the DSQ labels.
FAMILIES: tuple[str, ...] = (
    "box",
    "cylinder",
    "ellipsoid",
    "cone",
    "truncated_cone",
    "truncated_torus",
)

#: Named dimensions of each family, in the order their docstrings use.
DIMENSIONS: dict[str, tuple[str, ...]] = {
    "box": ("sx", "sy", "sz"),
    "ellipsoid": ("ax", "ay", "az"),
    "cylinder": ("radius", "height"),
    "cone": ("radius", "height"),
    "truncated_cone": ("radius_bottom", "radius_top", "height"),
    "truncated_torus": ("ring_radius", "tube_radius", "arc_angle"),
}


@dataclass(frozen=True)
class Primitive:
    """One primitive solid: ``family`` (one of :data:`FAMILIES`) and its named ``dims``
    (:data:`DIMENSIONS`; box side lengths, ellipsoid semi-axes, radii, heights, arc angle)."""

    family: str
    dims: Mapping[str, float]

    def __post_init__(self) -> None:
        if self.family not in DIMENSIONS:
            raise ValueError(f"unknown primitive family {self.family!r}")
        expected = set(DIMENSIONS[self.family])
        if set(self.dims) != expected:
            raise ValueError(f"{self.family} needs dimensions {sorted(expected)}, got {sorted(self.dims)}")

    def __getitem__(self, name: str) -> float:
        return float(self.dims[name])


@dataclass
class PlacedPart:
    """A primitive and the pose (4, 4) that maps its canonical frame into the object frame;
    ``role`` names the part for humans (``"handle"``), the DSQ label is the family."""

    primitive: Primitive
    pose: np.ndarray = field(default_factory=lambda: np.eye(4))
    role: str = ""

    def __post_init__(self) -> None:
        self.pose = np.asarray(self.pose, dtype=np.float64).reshape(4, 4)


def arc_segments(circle_segments: int, angle: float) -> int:
    """Segments for an arc of ``angle`` radians at the angular resolution of a full circle of
    ``circle_segments``."""
    return max(3, int(math.ceil(circle_segments * angle / (2.0 * math.pi) - 1e-9)))


def _manifold_major() -> int:
    from importlib.metadata import version

    return int(version("manifold3d").split(".")[0])


#: manifold3d < 4 reads revolve()'s count as the segments of the arc itself; 4.0 reads it as
#: the segments of a full circle and scales it by the arc's angle.
_REVOLVE_COUNTS_FULL_CIRCLE = _manifold_major() >= 4


def revolve_count(segments: int, degrees: float) -> int:
    """The ``circular_segments`` argument that makes manifold3d's ``revolve(…, degrees)``
    sweep exactly ``segments`` segments, on manifold3d 3.x and 4.x alike."""
    if not _REVOLVE_COUNTS_FULL_CIRCLE or degrees >= 360.0:
        return segments
    # 4.x takes ceil(count * degrees / 360): the largest count that gives `segments`.
    return int(math.floor(segments * 360.0 / degrees))


def primitive_manifold(prim: Primitive, circle_segments: int) -> mf.Manifold:
    """The solid in its canonical frame, made from manifold3d's exact constructors."""
    f, n = prim.family, int(circle_segments)
    if f == "box":
        return mf.Manifold.cube((prim["sx"], prim["sy"], prim["sz"]), True)
    if f == "ellipsoid":
        return mf.Manifold.sphere(1.0, n).scale((prim["ax"], prim["ay"], prim["az"]))
    if f == "cylinder":
        return mf.Manifold.cylinder(prim["height"], prim["radius"], prim["radius"], n, True)
    if f == "cone":
        return mf.Manifold.cylinder(prim["height"], prim["radius"], 0.0, n, True)
    if f == "truncated_cone":
        return mf.Manifold.cylinder(prim["height"], prim["radius_bottom"], prim["radius_top"], n, True)
    # Truncated torus. revolve() sweeps the (x, y) circle about y, which becomes z, from
    # azimuth 0 to θ; rotate by −θ/2 so the arc is symmetric about +x, then map manifold
    # (x, y, z) → canonical (−x, z, y): the ring centre moves to (R, 0, 0) after the shift,
    # the arc's radial direction at its middle is −x and its tangent +z, as DSQ bending has.
    ring, tube, theta = prim["ring_radius"], prim["tube_radius"], prim["arc_angle"]
    solid = (
        mf.CrossSection.circle(tube, n)
        .translate((ring, 0.0))
        .revolve(revolve_count(arc_segments(n, theta), math.degrees(theta)), math.degrees(theta))
        .rotate((0.0, 0.0, -math.degrees(theta) / 2.0))
    )
    to_canonical = np.array(
        [[-1.0, 0.0, 0.0, ring], [0.0, 0.0, 1.0, 0.0], [0.0, 1.0, 0.0, 0.0]]
    )
    return solid.transform(to_canonical)


def dsq_params(prim: Primitive) -> dict[str, float]:
    """The exact DSQ parameters of the §2 table (``a1 … alpha``) for ``prim``."""
    f = prim.family
    if f == "box":
        a = (prim["sx"] / 2, prim["sy"] / 2, prim["sz"] / 2)
        return dict(a1=a[0], a2=a[1], a3=a[2], e1=0.1, e2=0.1, k=0.0, b=0.0, alpha=0.0)
    if f == "ellipsoid":
        return dict(a1=prim["ax"], a2=prim["ay"], a3=prim["az"], e1=1.0, e2=1.0, k=0.0, b=0.0, alpha=0.0)
    if f == "cylinder":
        r, h = prim["radius"], prim["height"]
        return dict(a1=r, a2=r, a3=h / 2, e1=0.1, e2=1.0, k=0.0, b=0.0, alpha=0.0)
    if f == "cone":
        r, h = prim["radius"], prim["height"]
        return dict(a1=r / 2, a2=r / 2, a3=h / 2, e1=0.1, e2=1.0, k=-1.0, b=0.0, alpha=0.0)
    if f == "truncated_cone":
        rb, rt, h = prim["radius_bottom"], prim["radius_top"], prim["height"]
        a = (rb + rt) / 2
        return dict(a1=a, a2=a, a3=h / 2, e1=0.1, e2=1.0, k=(rt - rb) / (rt + rb), b=0.0, alpha=0.0)
    ring, tube, theta = prim["ring_radius"], prim["tube_radius"], prim["arc_angle"]
    return dict(a1=tube, a2=tube, a3=ring * theta / 2, e1=0.1, e2=1.0, k=0.0, b=1.0 / ring, alpha=0.0)


def primitive_dsq(prim: Primitive, pose: np.ndarray | None = None) -> DSQ:
    """The exact DSQ of ``prim`` posed by ``pose`` (4, 4) (identity: canonical frame)."""
    return DSQ.from_named(pose=None if pose is None else np.asarray(pose, float), label=prim.family, **dsq_params(prim))


def closed_form_volume(prim: Primitive) -> float:
    """Volume (m³) of the ideal (smooth) solid, for checking the polygonal one."""
    f = prim.family
    if f == "box":
        return prim["sx"] * prim["sy"] * prim["sz"]
    if f == "ellipsoid":
        return 4.0 / 3.0 * math.pi * prim["ax"] * prim["ay"] * prim["az"]
    if f == "cylinder":
        return math.pi * prim["radius"] ** 2 * prim["height"]
    if f == "cone":
        return math.pi * prim["radius"] ** 2 * prim["height"] / 3.0
    if f == "truncated_cone":
        rb, rt = prim["radius_bottom"], prim["radius_top"]
        return math.pi * prim["height"] * (rb * rb + rb * rt + rt * rt) / 3.0
    # Pappus: tube cross-section area times the length of the centre line.
    return math.pi * prim["tube_radius"] ** 2 * prim["ring_radius"] * prim["arc_angle"]


def grip_width(prim: Primitive) -> float:
    """The width (m) a parallel gripper closes on when grasping this part: the smallest
    box side, the smallest ellipsoid diameter, a cylinder's diameter (or its height when
    that is smaller), a cone's diameter at mid-height, a torus's tube diameter."""
    f = prim.family
    if f == "box":
        return min(prim["sx"], prim["sy"], prim["sz"])
    if f == "ellipsoid":
        return 2.0 * min(prim["ax"], prim["ay"], prim["az"])
    if f == "cylinder":
        return min(2.0 * prim["radius"], prim["height"])
    if f == "cone":
        return prim["radius"]
    if f == "truncated_cone":
        return prim["radius_bottom"] + prim["radius_top"]
    return 2.0 * prim["tube_radius"]


#: Ranges (metres, radians) from which the single-primitive classes draw, uniformly. For the
#: box and ellipsoid one axis (chosen at random) takes the ``grip`` range, so the object is
#: graspable, and the other two the ``free`` range.
PRIMITIVE_RANGES: dict[str, dict[str, tuple[float, float]]] = {
    "box": {"grip side": (0.02, 0.065), "free sides": (0.03, 0.20)},
    "ellipsoid": {"grip semi-axis": (0.012, 0.032), "free semi-axes": (0.015, 0.09)},
    "cylinder": {"radius": (0.012, 0.034), "height": (0.03, 0.22)},
    "cone": {"radius": (0.015, 0.05), "height": (0.04, 0.20)},
    "truncated_cone": {
        "larger radius": (0.015, 0.045),
        "smaller / larger radius": (0.3, 0.75),
        "height": (0.04, 0.20),
    },
    "truncated_torus": {
        "ring_radius": (0.03, 0.09),
        "tube_radius / ring_radius": (0.15, 0.4),
        "tube_radius": (0.005, 0.03),
        "arc_angle": (0.5 * math.pi, 1.5 * math.pi),
    },
}


#: Share of the ellipsoid class drawn as exact spheres (the mission's "sphere" primitive),
#: with a radius from :data:`SPHERE_RADIUS` (graspable: diameter at most 64 mm).
SPHERE_FRACTION = 1.0 / 3.0
SPHERE_RADIUS = (0.015, 0.032)


def uniform(rng: np.random.Generator, lo_hi: tuple[float, float]) -> float:
    """One uniform draw from the closed range ``lo_hi``."""
    return float(rng.uniform(lo_hi[0], lo_hi[1]))


def sample_primitive(family: str, rng: np.random.Generator) -> Primitive:
    """Draw a household-sized primitive of ``family`` from :data:`PRIMITIVE_RANGES`."""
    r = PRIMITIVE_RANGES[family]
    if family == "ellipsoid" and rng.random() < SPHERE_FRACTION:
        radius = uniform(rng, SPHERE_RADIUS)
        return Primitive(family, dict.fromkeys(DIMENSIONS[family], radius))
    if family in ("box", "ellipsoid"):
        grip_key, free_key = list(r)
        sizes = np.array([uniform(rng, r[grip_key]), uniform(rng, r[free_key]), uniform(rng, r[free_key])])
        sizes = sizes[rng.permutation(3)]  # the narrow axis may be any of x, y, z
        return Primitive(family, dict(zip(DIMENSIONS[family], map(float, sizes))))
    if family in ("cylinder", "cone"):
        return Primitive(family, {"radius": uniform(rng, r["radius"]), "height": uniform(rng, r["height"])})
    if family == "truncated_cone":
        big = uniform(rng, r["larger radius"])
        small = big * uniform(rng, r["smaller / larger radius"])
        height = uniform(rng, r["height"])
        wide_top = bool(rng.random() < 0.5)  # both orientations, like cups and lamp shades
        rb, rt = (small, big) if wide_top else (big, small)
        return Primitive(family, {"radius_bottom": rb, "radius_top": rt, "height": height})
    if family == "truncated_torus":
        ring = uniform(rng, r["ring_radius"])
        lo = max(r["tube_radius"][0], r["tube_radius / ring_radius"][0] * ring)
        hi = min(r["tube_radius"][1], r["tube_radius / ring_radius"][1] * ring)
        tube = uniform(rng, (lo, hi))
        arc = uniform(rng, r["arc_angle"])
        return Primitive(family, {"ring_radius": ring, "tube_radius": tube, "arc_angle": arc})
    raise ValueError(f"unknown primitive family {family!r}")
