"""The six composite classes: household objects as posed primitives (before the union).

Every builder draws its dimensions from :data:`COMPOSITE_RANGES` (uniform, metres or
radians) and returns the parts in a build frame whose z axis is the object's main axis; the
assembly step later moves the origin to the bounding-box centre. Neighbouring parts overlap
by a few millimetres (:data:`OVERLAP`) rather than touching face to face, so the booleans
never meet coplanar faces and every part stays an exact, whole primitive.
"""

from __future__ import annotations

import math
from typing import Callable

import numpy as np

from dsq.errors import DsqError
from dsq.objects.primitives import PlacedPart, Primitive, uniform

#: How far (m) a part reaches into the part it is attached to.
OVERLAP = 0.003

#: The composite classes and the ranges their builders draw from.
COMPOSITE_RANGES: dict[str, dict[str, tuple[float, float]]] = {
    "bottle": {
        "body radius": (0.025, 0.042),
        "body height": (0.08, 0.15),
        "shoulder height": (0.02, 0.05),
        "neck radius": (0.008, 0.016),
        "neck height": (0.02, 0.05),
    },
    "mug": {
        "body radius": (0.03, 0.045),
        "body height": (0.08, 0.12),
        "handle ring radius / body height": (0.28, 0.36),
        "handle tube radius": (0.005, 0.008),
        "handle arc angle": (math.pi, 1.2 * math.pi),
        "handle inset / ring radius": (0.2, 0.35),
    },
    "screwdriver": {
        "handle radius": (0.011, 0.018),
        "handle length": (0.07, 0.11),
        "shaft radius": (0.007, 0.009),
        "shaft length": (0.05, 0.11),
        "tip length": (0.012, 0.025),
        "tip radius / shaft radius": (0.45, 0.65),
    },
    "padlock": {
        "body width (x)": (0.045, 0.07),
        "body thickness (y)": (0.018, 0.03),
        "body height (z)": (0.03, 0.06),
        "shackle ring radius / body width": (0.28, 0.36),
        "shackle tube radius / ring radius": (0.2, 0.35),
        "shackle lift / ring radius": (0.0, 0.4),
    },
    "hammer": {
        "handle radius": (0.01, 0.016),
        "handle length": (0.15, 0.22),
        "head length (x)": (0.07, 0.12),
        "head cross-section / handle diameter": (1.4, 2.0),
        "head offset / head length": (-0.2, 0.2),
    },
    "dumbbell": {
        "bar radius": (0.01, 0.016),
        "bar length": (0.10, 0.15),
        "weight radius": (0.025, 0.045),
        "weight half-thickness": (0.01, 0.022),
    },
}

#: Smallest shackle tube radius (m): the DSQ range floor a1 >= 0.005.
MIN_TUBE_RADIUS = 0.005
#: Clearance (m) that keeps a shackle end cap below the padlock body's top face.
SHACKLE_CLEARANCE = 0.0015


class BuildError(DsqError):
    """The drawn dimensions do not make a valid object of the class (regenerate)."""


def translation(x: float, y: float, z: float) -> np.ndarray:
    """A 4×4 pure translation."""
    pose = np.eye(4)
    pose[:3, 3] = (x, y, z)
    return pose


def rotation_y(angle: float) -> np.ndarray:
    """A 4×4 rotation by ``angle`` radians about y."""
    c, s = math.cos(angle), math.sin(angle)
    pose = np.eye(4)
    pose[:3, :3] = [[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]]
    return pose


def rotation_z(angle: float) -> np.ndarray:
    """A 4×4 rotation by ``angle`` radians about z."""
    c, s = math.cos(angle), math.sin(angle)
    pose = np.eye(4)
    pose[:3, :3] = [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]
    return pose


def _cylinder(radius: float, z_lo: float, z_hi: float, role: str) -> PlacedPart:
    """A z-axis cylinder spanning [z_lo, z_hi]."""
    prim = Primitive("cylinder", {"radius": radius, "height": z_hi - z_lo})
    return PlacedPart(prim, translation(0.0, 0.0, (z_lo + z_hi) / 2), role)


def _frustum(r_lo: float, r_hi: float, z_lo: float, z_hi: float, role: str) -> PlacedPart:
    """A z-axis truncated cone spanning [z_lo, z_hi], radius r_lo at the bottom."""
    prim = Primitive("truncated_cone", {"radius_bottom": r_lo, "radius_top": r_hi, "height": z_hi - z_lo})
    return PlacedPart(prim, translation(0.0, 0.0, (z_lo + z_hi) / 2), role)


def bottle(rng: np.random.Generator) -> list[PlacedPart]:
    """Body cylinder, shoulder truncated cone (body radius → neck radius), neck cylinder."""
    r = COMPOSITE_RANGES["bottle"]
    rb, hb = uniform(rng, r["body radius"]), uniform(rng, r["body height"])
    hs = uniform(rng, r["shoulder height"])
    rn, hn = uniform(rng, r["neck radius"]), uniform(rng, r["neck height"])
    return [
        _cylinder(rb, 0.0, hb, "body"),
        _frustum(rb, rn, hb - OVERLAP, hb + hs, "shoulder"),
        _cylinder(rn, hb + hs - OVERLAP, hb + hs + hn, "neck"),
    ]


def mug(rng: np.random.Generator) -> list[PlacedPart]:
    """Body cylinder and a C-shaped truncated-torus handle in the x–z plane on the +x side,
    its ends sunk into the body wall."""
    r = COMPOSITE_RANGES["mug"]
    rb, hb = uniform(rng, r["body radius"]), uniform(rng, r["body height"])
    ring = hb * uniform(rng, r["handle ring radius / body height"])
    tube = uniform(rng, r["handle tube radius"])
    arc = uniform(rng, r["handle arc angle"])
    centre_x = rb - ring * uniform(rng, r["handle inset / ring radius"])  # ring centre inside the wall
    handle = Primitive("truncated_torus", {"ring_radius": ring, "tube_radius": tube, "arc_angle": arc})
    # Canonical −x (the arc's outward radial direction) must point along +x: rotate by π
    # about z and put the canonical origin (arc midpoint) at the handle's outermost point.
    pose = translation(centre_x + ring, 0.0, hb / 2) @ rotation_z(math.pi)
    return [_cylinder(rb, 0.0, hb, "body"), PlacedPart(handle, pose, "handle")]


def screwdriver(rng: np.random.Generator) -> list[PlacedPart]:
    """Handle cylinder, thin shaft cylinder, truncated-cone tip (narrowing to the end)."""
    r = COMPOSITE_RANGES["screwdriver"]
    rh, lh = uniform(rng, r["handle radius"]), uniform(rng, r["handle length"])
    rs, ls = uniform(rng, r["shaft radius"]), uniform(rng, r["shaft length"])
    lt = uniform(rng, r["tip length"])
    rt = rs * uniform(rng, r["tip radius / shaft radius"])
    return [
        _cylinder(rh, 0.0, lh, "handle"),
        _cylinder(rs, lh - OVERLAP, lh + ls, "shaft"),
        _frustum(rs, rt, lh + ls - OVERLAP, lh + ls + lt, "tip"),
    ]


def padlock(rng: np.random.Generator) -> list[PlacedPart]:
    """Box body and a half-ring truncated-torus shackle in the x–z plane above it, the
    shackle's ends sunk into the body through its top face."""
    r = COMPOSITE_RANGES["padlock"]
    w, t, h = (uniform(rng, r[k]) for k in ("body width (x)", "body thickness (y)", "body height (z)"))
    ring = w * uniform(rng, r["shackle ring radius / body width"])
    tube = max(MIN_TUBE_RADIUS, ring * uniform(rng, r["shackle tube radius / ring radius"]))
    lift = ring * uniform(rng, r["shackle lift / ring radius"])
    # The arc continues δ below the horizontal on each side; an end cap's highest point is
    # (R − r) sin δ − lift below the top face, so choose δ to leave SHACKLE_CLEARANCE.
    sin_delta = (lift + SHACKLE_CLEARANCE) / (ring - tube)
    if not 0.0 < sin_delta <= 0.95:
        raise BuildError("padlock shackle cannot reach into the body")
    if 2 * tube >= t or ring + tube >= w / 2:
        raise BuildError("padlock shackle is wider than the body")
    arc = math.pi + 2.0 * math.asin(sin_delta)
    shackle = Primitive("truncated_torus", {"ring_radius": ring, "tube_radius": tube, "arc_angle": arc})
    # Canonical −x (outward radial at mid-arc) → +z and canonical +z (tangent) → +x: a
    # rotation by +π/2 about y; the arc midpoint is the shackle's top.
    pose = translation(0.0, 0.0, h + lift + ring) @ rotation_y(math.pi / 2)
    body = Primitive("box", {"sx": w, "sy": t, "sz": h})
    return [PlacedPart(body, translation(0.0, 0.0, h / 2), "body"), PlacedPart(shackle, pose, "shackle")]


def hammer(rng: np.random.Generator) -> list[PlacedPart]:
    """Handle cylinder along z and a head across its top along x: a box or a cylinder
    (chosen with probability 1/2), the handle ending at the head's centre."""
    r = COMPOSITE_RANGES["hammer"]
    rh, lh = uniform(rng, r["handle radius"]), uniform(rng, r["handle length"])
    length = uniform(rng, r["head length (x)"])
    offset = length * uniform(rng, r["head offset / head length"])
    span = r["head cross-section / handle diameter"]
    if rng.random() < 0.5:
        head = Primitive("box", {"sx": length, "sy": 2 * rh * uniform(rng, span), "sz": 2 * rh * uniform(rng, span)})
        head_pose = translation(offset, 0.0, lh)
    else:
        head = Primitive("cylinder", {"radius": rh * uniform(rng, span), "height": length})
        head_pose = translation(offset, 0.0, lh) @ rotation_y(math.pi / 2)  # canonical z → x
    return [_cylinder(rh, 0.0, lh, "handle"), PlacedPart(head, head_pose, "head")]


def dumbbell(rng: np.random.Generator) -> list[PlacedPart]:
    """Bar cylinder along z and two equal end weights centred on the bar's ends: both
    cylinders or both oblate ellipsoids (probability 1/2)."""
    r = COMPOSITE_RANGES["dumbbell"]
    rb, lb = uniform(rng, r["bar radius"]), uniform(rng, r["bar length"])
    rw, hw = uniform(rng, r["weight radius"]), uniform(rng, r["weight half-thickness"])
    if rng.random() < 0.5:
        weight = Primitive("cylinder", {"radius": rw, "height": 2 * hw})
    else:
        weight = Primitive("ellipsoid", {"ax": rw, "ay": rw, "az": hw})
    return [
        _cylinder(rb, -lb / 2, lb / 2, "bar"),
        PlacedPart(weight, translation(0.0, 0.0, -lb / 2), "weight"),
        PlacedPart(weight, translation(0.0, 0.0, lb / 2), "weight"),
    ]


#: Builder of each composite class.
COMPOSITE_BUILDERS: dict[str, Callable[[np.random.Generator], list[PlacedPart]]] = {
    "bottle": bottle,
    "mug": mug,
    "screwdriver": screwdriver,
    "padlock": padlock,
    "hammer": hammer,
    "dumbbell": dumbbell,
}
