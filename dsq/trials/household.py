"""Household objects for the grasp trials from meshes that installed packages ship.

:data:`HOUSEHOLD_MESHES` names pybullet_data meshes (relative to
``pybullet_data.getDataPath()``) that stand for graspable household things: a mug, a rubber
duck, a teddy bear, a figurine, a Duplo brick, a Jenga block, a doughnut, a toy ball and two
shape-sorter blocks. Each is repaired into a watertight solid (:func:`repair_mesh`; the
shipped file is only read), turned upright, scaled to a stated real-world size and given a
stated mass; docs/household.md gives the sources. :func:`household_set` makes them
:class:`~dsq.trials.trial_objects.TrialObject` s, collision pieces by
:func:`~dsq.trials.trial_objects.convex_pieces`. Nothing is downloaded or cached on disk.

Not :func:`dsq.eval.external.external_mesh`: it refuses a mesh that is not watertight as
shipped (the mug's handle is open, the brick is 29 solids and loose triangles), where a trial
object needs it repaired; on the meshes it accepts, :func:`repair_mesh` keeps their volume.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Literal, Sequence

import numpy as np
import trimesh

from dsq.trials.trial_objects import TrialObject, TrialObjectError, convex_pieces

__all__ = ["HOUSEHOLD_MESHES", "HouseholdMesh", "household_mesh", "household_set", "repair_mesh"]

#: A hole is filled only when its boundary's bounding-box diagonal is at most this fraction of
#: the mesh's: a seam or a clipped end, not a missing side (an open half-sphere's rim is 94 %).
HOLE_FRACTION = 0.25
#: Convex shells closer than this fraction of the mesh's diagonal are welded before the union:
#: VHACD pieces touch face to face (gaps of 5e-6 of the teddy's size), so a plain union leaves
#: the bear in four loose parts. 1e-4 of the diagonal grows the 10 cm bear's pieces by 15-25 µm.
WELD_FRACTION = 1e-4
#: A shell whose volume is within this fraction of its convex hull's is a convex piece (VHACD).
CONVEX_TOLERANCE = 0.01

Axis = Literal["+x", "-x", "+y", "-y", "+z", "-z"]
_AXES: dict[str, np.ndarray] = {s + a: (1.0 if s == "+" else -1.0) * np.eye(3)[i]
                                for i, a in enumerate("xyz") for s in "+-"}


@dataclass(frozen=True)
class HouseholdMesh:
    """One manifest entry: the trial object ``name``; the ``file`` in pybullet_data; the
    ``identity`` it stands for; ``up``, the file axis that becomes the object's +z; ``size``,
    either the length (m) of its extent along ``along`` (``"max"``: its longest side; ``"x"``,
    ``"y"``, ``"z"``: that object axis) under a uniform scale, or (3,) extents (m) along the
    object's x, y, z under a non-uniform one (for a unit-cube primitive); ``mass`` (kg); the
    sources or reasoning of size and mass; ``coacd_faces``, the face count its mesh
    is decimated to for CoACD alone (None: the full mesh), and ``coacd_threshold``, a floor on
    its CoACD concavity threshold (None: none), where CoACD at the defaults takes over 5 s;
    ``solid``: its shells' convex hulls unioned (cavities filled, see :func:`repair_mesh`)."""

    name: str
    file: str
    identity: str
    up: Axis
    size: float | tuple[float, float, float]
    mass: float
    size_source: str
    mass_source: str
    along: Literal["max", "x", "y", "z"] = "max"
    coacd_faces: int | None = None
    coacd_threshold: float | None = None
    solid: bool = False


#: The household set. Sizes: some horizontal width ≤ 7 cm in some axis-aligned resting pose
#: (the trials' :data:`dsq.trials.trial.GRASPABLE_WIDTH`), longest side ≤ 30 cm.
HOUSEHOLD_MESHES: tuple[HouseholdMesh, ...] = (
    HouseholdMesh(
        "mug", "objects/mug.obj", "small coffee mug", "+z", 0.070, 0.25,
        "an 8 fl oz (240 ml) mug is about 2.75 in (7.0 cm) across and 3.15 in tall (measuringknowhow.com); "
        "the body's 7.0 cm diameter sets the scale (8.5 cm tall, 10.4 cm with handle)",
        "ceramic (porcelain) mugs of 8–12 fl oz weigh 250–400 g (measuringknowhow.com); "
        "the low end for the smallest",
        along="x", coacd_threshold=0.1),
    HouseholdMesh(
        "rubber_duck", "duck.obj", "rubber duck (bath toy)", "+y", 0.090, 0.040,
        "assumed: a classic bath duck about 9 cm beak to tail (no measured source found)",
        "assumed: a hollow PVC shell, 1.5 mm wall × 1.3 g/cm³ × its 208 cm² surface ≈ 40 g",
        coacd_faces=400),
    HouseholdMesh(
        "teddy_bear", "teddy2_VHACD_CHs.obj", "small plush teddy bear", "+y", 0.100, 0.040,
        "assumed: a 10 cm (4 in) plush bear, the largest of this shape whose depth (6.7 cm) the hand spans",
        "assumed: about 40 g of polyester fabric and fibre fill for a 4 in plush (no measured source found)",
        coacd_faces=400, coacd_threshold=0.1),
    HouseholdMesh(
        "bunny", "bunny.obj", "rabbit figurine", "+y", 0.100, 0.17,
        "assumed: a 10 cm long ornament (4.7 cm wide, 7.3 cm tall)",
        "assumed: solid polyresin (stone-filled resin, ≈ 1.6 g/cm³) × its 108 cm³ ≈ 0.17 kg",
        coacd_faces=400, coacd_threshold=0.1),
    HouseholdMesh(
        "duplo_brick", "lego/lego.obj", "LEGO Duplo 2×2 brick", "+y", 0.0318, 0.0064,
        "Duplo doubles LEGO's 8 mm stud pitch and 9.6 mm brick height (brickarchive.org, legomethis.com): "
        "a 2-stud brick is 31.8 mm wide (32 mm less the play between bricks) and 19.2 mm tall (the model's "
        "body: 19.3 mm); pybullet's lego.urdf scales it the same (0.1)",
        "assumed: ABS (1.05 g/cm³) × the hollow model's 6.1 cm³ of walls, tubes and studs ≈ 6.4 g",
        along="x", solid=True),
    HouseholdMesh(
        "jenga_block", "jenga/jenga.obj", "Jenga block", "+z", (0.075, 0.025, 0.015), 0.013,
        "a classic Jenga block is 1.5 × 2.5 × 7.5 cm (kidscareideas.com, happygiftsforkids.com)",
        "assumed: alder wood (≈ 0.45 g/cm³) × 28.1 cm³ ≈ 13 g; a boxed 2.2 lb set / 54 blocks "
        "(happygiftsforkids.com) bounds it at 18.5 g"),
    HouseholdMesh(
        "doughnut", "torus/torus_textured.obj", "ring doughnut", "+y", 0.0826, 0.047,
        "a medium doughnut is 3¼ in (8.26 cm) across (USDA FoodData Central portion, via "
        "thehighproteinfood.org); the model makes it 2.7 cm thick",
        "USDA FoodData Central: a medium (3¼ in) plain cake doughnut is 47 g (thehighproteinfood.org's "
        "per-portion and per-100 g values)"),
    HouseholdMesh(
        "toy_ball", "soccerball.obj", "foam toy football", "+z", 0.065, 0.021,
        "assumed: a 6.5 cm foam 'stress' ball with a football print (a full-size size-5 ball, 68–70 cm "
        "round, is too wide for the hand)",
        "assumed: polyurethane foam (≈ 0.15 g/cm³) × its 142 cm³ ≈ 21 g"),
    HouseholdMesh(
        "oval_block", "toys/cylinder.obj", "shape-sorter oval block", "+x", 0.058, 0.035,
        "assumed: pybullet's shape-sorter toys at half size (the sorter cube 20 cm, this piece "
        "5.8 × 3.9 × 2.9 cm)",
        "assumed: solid beech (≈ 0.7 g/cm³) × its 51 cm³ ≈ 35 g"),
    HouseholdMesh(
        "trapezoid_block", "toys/prism.obj", "shape-sorter trapezoid block", "+y", 0.059, 0.043,
        "assumed: pybullet's shape-sorter toys at half size (this piece 5.9 × 4.2 × 3.2 cm)",
        "assumed: solid beech (≈ 0.7 g/cm³) × its 62 cm³ ≈ 43 g"),
)


def _data_path(file: str) -> Path:
    try:
        import pybullet_data
    except ImportError:
        raise TrialObjectError(f"pybullet_data/{file}: pybullet is not installed") from None
    return Path(pybullet_data.getDataPath()) / file


def _flat(vertices: np.ndarray, scale: float) -> bool:
    """Whether points (n, 3) span no volume: fewer than 4, or a smallest singular value of their
    spread ≤ 1e-9 of ``scale`` (a loose triangle, a sheet)."""
    if len(vertices) < 4:
        return True
    return bool(np.linalg.svd(vertices - vertices.mean(axis=0), compute_uv=False)[-1] <= 1e-9 * scale)


def _fill_small_holes(shell: trimesh.Trimesh, limit: float, name: str) -> trimesh.Trimesh:
    """``shell`` with every hole filled by a fan (trimesh.repair.fill_holes), refusing one whose
    boundary's bounding-box diagonal exceeds ``limit`` (m, file units)."""
    if shell.is_watertight:
        return shell
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    boundary = trimesh.grouping.group_rows(shell.edges_sorted, require_count=1)
    edges = shell.edges_sorted[boundary]  # (b, 2)
    n = len(shell.vertices)
    graph = coo_matrix((np.ones(len(edges)), (edges[:, 0], edges[:, 1])), shape=(n, n))
    _, label = connected_components(graph, directed=False)
    on_boundary = np.unique(edges)
    holes, hole = np.unique(label[on_boundary], return_inverse=True)  # hole index of each boundary vertex
    # Each hole's bounding box, gathered from its boundary vertices.
    lo = np.full((len(holes), 3), np.inf)
    hi = np.full((len(holes), 3), -np.inf)
    np.minimum.at(lo, hole, shell.vertices[on_boundary])
    np.maximum.at(hi, hole, shell.vertices[on_boundary])
    width = float(np.linalg.norm(hi - lo, axis=1).max())
    if width > limit:
        raise TrialObjectError(f"{name}: a hole {width:.3g} across (over {HOLE_FRACTION:g} of the mesh's "
                               "size) cannot be filled; the mesh is not a closed solid")
    shell = shell.copy()
    trimesh.repair.fill_holes(shell, use_fan=True)
    if not shell.is_watertight:
        raise TrialObjectError(f"{name}: not watertight after filling its {len(holes)} holes "
                               "(non-manifold edges?)")
    return shell


def _inflated_hull(points: np.ndarray, offset: float) -> trimesh.Trimesh:
    """Convex hull of points (n, 3) grown by ``offset`` in every direction: the hull of the
    points moved to the 8 corners of a cube of half-side ``offset`` (an offset ≥ ``offset``)."""
    corners = offset * np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1], indexing="ij")).reshape(3, -1).T
    return trimesh.convex.convex_hull((points[:, None, :] + corners[None]).reshape(-1, 3))


def _union(shells: list[trimesh.Trimesh]) -> tuple[trimesh.Trimesh, int, str]:
    """Boolean union of closed shells by manifold3d in float64: the mesh, its number of
    connected parts and manifold3d's status."""
    import manifold3d

    solids = [manifold3d.Manifold(manifold3d.Mesh64(vert_properties=np.asarray(s.vertices, np.float64),
                                                    tri_verts=np.asarray(s.faces, np.uint64)))
              for s in shells]
    bad = [str(s.status()) for s in solids if s.status() != manifold3d.Error.NoError]
    if bad:
        return trimesh.Trimesh(), 0, bad[0]
    union = manifold3d.Manifold.batch_boolean(solids, manifold3d.OpType.Add)
    out = union.to_mesh64()
    # process=False: touching parts share positions but not vertices; merging would pinch them.
    mesh = trimesh.Trimesh(np.asarray(out.vert_properties)[:, :3], np.asarray(out.tri_verts), process=False)
    return mesh, len(union.decompose()), str(union.status())


def repair_mesh(mesh: trimesh.Trimesh, name: str, *, solid: bool = False) -> trimesh.Trimesh:
    """A watertight solid (outward normals, positive volume) from ``mesh`` (v, 3) / (f, 3),
    which is not modified: merge coincident (texture-seam) vertices; drop collapsed, duplicate
    and unused faces and vertices and flat shells (loose triangles); fill holes up to
    :data:`HOLE_FRACTION` of the mesh's size; fix winding; and, for several shells (a VHACD set
    of convex hulls, a mug's body and handle), their manifold3d union, each near-convex shell
    as its hull, welded to those it touches. ``solid``: every shell as its convex hull (fills
    a hollow brick's underside). :class:`TrialObjectError` naming ``name`` (one line) when no
    watertight solid with a volume results."""
    vertices = np.array(mesh.vertices, dtype=np.float64)  # copies: the caller's mesh stays as it is
    faces = np.array(mesh.faces, dtype=np.int64).reshape(-1, 3)
    if len(faces) == 0 or not np.isfinite(vertices).all():
        raise TrialObjectError(f"{name}: the mesh has no faces or non-finite vertices")
    work = trimesh.Trimesh(vertices, faces, process=False)
    work.merge_vertices(merge_tex=True, merge_norm=True)
    # Collapsed faces (a repeated vertex) close nothing; zero-area faces with three distinct
    # vertices are kept: they close T-junctions (the Duplo brick has two).
    f = work.faces
    work.update_faces((f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 0] != f[:, 2]))
    work.update_faces(work.unique_faces())
    work.remove_unreferenced_vertices()
    diagonal = float(np.linalg.norm(np.ptp(work.vertices, axis=0)))
    shells = [s for s in work.split(only_watertight=False) if not _flat(np.asarray(s.vertices), diagonal)]
    if not shells:
        raise TrialObjectError(f"{name}: no solid part; every piece of the mesh is flat (zero volume)")
    closed = []
    for shell in shells:
        shell = _fill_small_holes(shell, HOLE_FRACTION * diagonal, name)
        trimesh.repair.fix_normals(shell)
        if not shell.is_volume or shell.volume <= 0:
            raise TrialObjectError(f"{name}: a shell is not a solid with a positive volume after repair")
        closed.append(shell)
    if len(closed) == 1 and not solid:
        return closed[0]
    convex = [solid or abs(s.convex_hull.volume - s.volume) <= CONVEX_TOLERANCE * s.convex_hull.volume
              for s in closed]
    union, parts, status = _union([s.convex_hull if c else s for s, c in zip(closed, convex)])
    if parts > 1 and any(convex):
        # Touching (not overlapping) convex pieces: grow them by a hair and union again.
        weld = WELD_FRACTION * diagonal
        welded = _union([_inflated_hull(np.asarray(s.vertices), weld) if c else s
                         for s, c in zip(closed, convex)])
        if welded[1] and welded[1] < parts:
            union, parts, status = welded
    if not union.is_volume or union.volume <= 0:
        raise TrialObjectError(f"{name}: the union of its {len(closed)} shells is not a watertight solid "
                               f"({status})")
    return union


def household_mesh(entry: HouseholdMesh) -> trimesh.Trimesh:
    """The repaired mesh of ``entry`` in its object frame: ``up`` turned to +z, scaled to
    ``size``, its bounding-box centre at the origin (m)."""
    path = _data_path(entry.file)
    if not path.is_file():
        raise TrialObjectError(f"{path}: household mesh not found (is pybullet installed?)")
    shipped = trimesh.load(str(path), force="mesh", process=False)
    mesh = repair_mesh(shipped, f"pybullet_data/{entry.file}", solid=entry.solid)
    turn = np.eye(4)
    turn[:3, :3] = trimesh.geometry.align_vectors(_AXES[entry.up], [0.0, 0.0, 1.0])[:3, :3]
    mesh.apply_transform(turn)
    extents = np.ptp(mesh.vertices, axis=0)
    if isinstance(entry.size, tuple):
        scale = np.asarray(entry.size, dtype=np.float64) / extents  # (3,): a unit-cube primitive's sides
    else:
        reference = extents.max() if entry.along == "max" else extents["xyz".index(entry.along)]
        scale = np.full(3, entry.size / reference)
    vertices = np.asarray(mesh.vertices) * scale
    vertices -= 0.5 * (vertices.min(axis=0) + vertices.max(axis=0))
    return trimesh.Trimesh(vertices, np.asarray(mesh.faces), process=False)


def _coacd_input(mesh: trimesh.Trimesh, faces: int | None) -> trimesh.Trimesh:
    """``mesh`` decimated to about ``faces`` faces by open3d's quadric decimation (deterministic),
    for CoACD alone: its run time grows with the face count, and its pieces are hulls anyway.
    The mesh itself when ``faces`` is None, not fewer than the mesh's or the result not closed."""
    if faces is None or faces >= len(mesh.faces):
        return mesh
    import open3d as o3d

    decimated = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(np.asarray(mesh.vertices)),
                                          o3d.utility.Vector3iVector(np.asarray(mesh.faces))
                                          ).simplify_quadric_decimation(int(faces))
    out = trimesh.Trimesh(np.asarray(decimated.vertices), np.asarray(decimated.triangles))
    return out if out.is_volume else mesh


def household_set(name: str = "household", threshold: float = 0.05, max_hulls: int = 16,
                  names: Sequence[str] | None = None) -> list[TrialObject]:
    """Every :data:`HOUSEHOLD_MESHES` entry (or those called ``names``, in manifest order) as a
    trial object of set ``name``, class ``household``: its repaired, upright, scaled mesh
    (:func:`household_mesh`), sorted extents (3,), CoACD pieces (:func:`convex_pieces`, at
    most ``max_hulls``, concavity ``threshold`` or the entry's floor, of the mesh decimated to
    the entry's ``coacd_faces``) and its manifest mass. Deterministic (CoACD is seeded, the
    decimation has no randomness). About 25 s for the whole set on one core."""
    known = [entry.name for entry in HOUSEHOLD_MESHES]
    unknown = sorted(set(names or ()) - set(known))
    if unknown:
        raise TrialObjectError(f"unknown household object {unknown[0]!r}; known: {', '.join(known)}")
    objects = []
    for entry in HOUSEHOLD_MESHES:
        if names is not None and entry.name not in names:
            continue
        mesh = household_mesh(entry)
        concavity = threshold if entry.coacd_threshold is None else max(threshold, entry.coacd_threshold)
        pieces = convex_pieces(_coacd_input(mesh, entry.coacd_faces), concavity, max_hulls)
        objects.append(TrialObject(entry.name, "household", name, [], mesh, f"pybullet_data/{entry.file}",
                                   np.sort(np.ptp(mesh.vertices, axis=0)), pieces, entry.mass))
    return objects
