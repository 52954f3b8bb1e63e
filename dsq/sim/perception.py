"""Perception in the simulated scene (thesis §4.4): a depth camera's cloud, then the object's points.

Two steps, as on the real robot:

1. :func:`render_scene_cloud` ray-casts a depth image of the *live* MuJoCo scene — the table,
   the bin, the object in its current pose and (by default) the robot's own links — with the
   ray caster and axial noise model of stage ``render`` (:mod:`dsq.render.raycast`,
   :mod:`dsq.render.noise`), and returns the cloud in the world frame with a per-point label
   (:data:`LABEL_OBJECT` for the object, :data:`LABEL_OTHER` for everything else). The
   triangles come from the compiled model's geoms: native shapes become trimesh primitives
   tessellated finely enough (chords within :data:`TESSELLATION_TOLERANCE` of the true
   surface), mesh geoms keep MuJoCo's own vertices and faces, and all of them are moved
   into the world by the current ``geom_xpos`` / ``geom_xmat``. What the camera sees of the
   object is therefore its *collision* geometry (exact for box, cylinder and ellipsoid parts;
   inscribed convex hulls, within about 1 % of the size, for the others — docs/simulation.md).
2. :func:`segment_object` removes the table and keeps the object: RANSAC plane fit (seeded,
   :func:`dsq.estimate.table.fit_plane`) refined by reweighted least squares, the points
   above it by a noise-scaled margin, the largest DBSCAN cluster (open3d ``cluster_dbscan``) inside an
   optional workspace box, the stripe of the object's base that the margin cut off (points
   of the band inside the cluster's footprint), and open3d's statistical outlier removal.
   Parameters are documented on :func:`segment_points` and in docs/perception.md.

World frame and camera conventions are those of :mod:`dsq.sim.scene` (z up; camera poses
camera-to-world with OpenCV axes: z forward, x right, y down).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

import mujoco
import numpy as np
import open3d as o3d
import trimesh

from dsq.estimate.table import fit_plane
from dsq.objects.mesh_io import LabelledMesh
from dsq.render.camera import Intrinsics
from dsq.render.noise import noisy_depth
from dsq.render.raycast import box_corners, build_scene, cast_views, face_normals, unproject
from dsq.render.settings import RenderSettings
from dsq.seeding import rng_for
from dsq.sim import panda
from dsq.sim.scene import OBJECT_BODY, Scene, SceneConfig

#: Label of points on the object.
LABEL_OBJECT = 1
#: Label of every other point (table, bin, robot).
LABEL_OTHER = 0
#: Largest distance (m) between a tessellated native shape's chords and its true surface.
TESSELLATION_TOLERANCE = 1e-4
#: Half size (m) used for an infinite MuJoCo plane (geom size 0).
INFINITE_PLANE_HALF = 10.0

#: The default camera: stage ``render``'s Azure Kinect NFOV intrinsics and unit noise.
DEFAULT_SETTINGS = RenderSettings(
    intrinsics=Intrinsics(640, 576, 504.0, 504.0, 319.5, 287.5),
    views=1,
    distance=0.6,
    noise_scale=1.0,
    min_points=1,
    workers=1,
    seed=0,
)

_G = mujoco.mjtGeom


# --- the scene's triangles -------------------------------------------------------------


def _circle_segments(radius: float, tolerance: float) -> int:
    """Segments of a regular polygon whose chords stay within ``tolerance`` of a circle."""
    if radius <= tolerance:
        return 8
    return max(8, int(math.ceil(math.pi / math.acos(1.0 - tolerance / radius))))


def _icosphere_subdivisions(radius: float, tolerance: float) -> int:
    """Subdivisions of an icosphere whose chords stay within ``tolerance`` of the sphere
    (the icosahedron's edge spans 63.4°; each subdivision halves it)."""
    for s in range(7):
        half_angle = 0.5 * 1.1071487 / 2**s
        if radius * (1.0 - math.cos(half_angle)) <= tolerance:
            return s
    return 7


def geom_mesh(
    model: mujoco.MjModel, geom: int, tolerance: float = TESSELLATION_TOLERANCE
) -> trimesh.Trimesh | None:
    """Triangles of geom ``geom`` in its own frame, or None for kinds not rendered
    (height fields, SDFs). Boxes, planes, spheres, ellipsoids, cylinders and capsules are
    trimesh primitives of MuJoCo's ``geom_size`` (half sizes, radii, half lengths); mesh
    geoms use the compiled ``mesh_vert`` / ``mesh_face`` (already in the geom frame)."""
    kind, size = int(model.geom_type[geom]), np.asarray(model.geom_size[geom], dtype=np.float64)
    if kind == _G.mjGEOM_BOX:
        return trimesh.creation.box(extents=2.0 * size)
    if kind == _G.mjGEOM_PLANE:
        hx, hy = (s if s > 0 else INFINITE_PLANE_HALF for s in size[:2])
        vertices = np.array([[-hx, -hy, 0.0], [hx, -hy, 0.0], [hx, hy, 0.0], [-hx, hy, 0.0]])
        return trimesh.Trimesh(vertices, np.array([[0, 1, 2], [0, 2, 3]]), process=False)
    if kind in (_G.mjGEOM_SPHERE, _G.mjGEOM_ELLIPSOID):
        radii = np.full(3, size[0]) if kind == _G.mjGEOM_SPHERE else size
        sphere = trimesh.creation.icosphere(_icosphere_subdivisions(float(radii.max()), tolerance), 1.0)
        return trimesh.Trimesh(sphere.vertices * radii, sphere.faces, process=False)
    if kind == _G.mjGEOM_CYLINDER:
        return trimesh.creation.cylinder(
            radius=size[0], height=2.0 * size[1], sections=_circle_segments(size[0], tolerance)
        )
    if kind == _G.mjGEOM_CAPSULE:
        count = _circle_segments(size[0], tolerance)
        return trimesh.creation.capsule(height=2.0 * size[1], radius=size[0], count=[count, count])
    if kind == _G.mjGEOM_MESH:
        mesh = int(model.geom_dataid[geom])
        v0, nv = int(model.mesh_vertadr[mesh]), int(model.mesh_vertnum[mesh])
        f0, nf = int(model.mesh_faceadr[mesh]), int(model.mesh_facenum[mesh])
        return trimesh.Trimesh(
            np.asarray(model.mesh_vert[v0 : v0 + nv], dtype=np.float64),
            np.asarray(model.mesh_face[f0 : f0 + nf], dtype=np.int64),
            process=False,
        )
    return None


def robot_geoms(model: mujoco.MjModel) -> np.ndarray:
    """(k,) ids of the geoms of the Panda (every body under ``panda_link0``)."""
    root = int(model.body(panda.BASE_BODY).id)
    return np.flatnonzero(model.body_rootid[model.geom_bodyid] == root)


@dataclass(frozen=True)
class SceneMeshes:
    """All rendered geoms of a model as one triangle soup in the geoms' own frames.

    ``vertices`` (v, 3) float64 in the frame of geom ``vertex_geom`` (v,); ``faces`` (f, 3)
    int64 into ``vertices``; ``face_geom`` (f,) the geom of each face; ``geom_label`` (ngeom,)
    uint8 the label of each geom (:data:`LABEL_OBJECT` / :data:`LABEL_OTHER`).
    """

    vertices: np.ndarray
    vertex_geom: np.ndarray
    faces: np.ndarray
    face_geom: np.ndarray
    geom_label: np.ndarray

    @classmethod
    def from_model(
        cls,
        model: mujoco.MjModel,
        include_robot: bool = True,
        tolerance: float = TESSELLATION_TOLERANCE,
    ) -> "SceneMeshes":
        """Triangles of every geom of ``model`` (the robot's only with ``include_robot``)."""
        skip = set() if include_robot else set(robot_geoms(model).tolist())
        object_body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, OBJECT_BODY)
        labels = np.full(model.ngeom, LABEL_OTHER, dtype=np.uint8)
        if object_body >= 0:
            labels[np.asarray(model.geom_bodyid) == object_body] = LABEL_OBJECT
        vertices, vertex_geom, faces, face_geom = [], [], [], []
        offset = 0
        for g in range(model.ngeom):  # a few dozen geoms; the per-vertex work is vectorised
            mesh = None if g in skip else geom_mesh(model, g, tolerance)
            if mesh is None or len(mesh.faces) == 0:
                continue
            vertices.append(np.asarray(mesh.vertices, dtype=np.float64))
            faces.append(np.asarray(mesh.faces, dtype=np.int64) + offset)
            vertex_geom.append(np.full(len(mesh.vertices), g))
            face_geom.append(np.full(len(mesh.faces), g))
            offset += len(mesh.vertices)
        if not faces:
            raise ValueError("the scene has no geometry to render")
        return cls(
            np.concatenate(vertices), np.concatenate(vertex_geom), np.concatenate(faces),
            np.concatenate(face_geom), labels,
        )

    def world_vertices(self, data: mujoco.MjData) -> np.ndarray:
        """(v, 3) float64 vertices in the world frame for the current kinematics of ``data``
        (``geom_xpos``, ``geom_xmat``; call ``mj_forward`` after changing ``qpos``)."""
        rot = np.asarray(data.geom_xmat, dtype=np.float64).reshape(-1, 3, 3)[self.vertex_geom]
        return np.einsum("vij,vj->vi", rot, self.vertices) + np.asarray(data.geom_xpos)[self.vertex_geom]

    def labelled_mesh(self, data: mujoco.MjData) -> LabelledMesh:
        """The scene as a :class:`~dsq.objects.mesh_io.LabelledMesh` in the world frame, with
        each face's label as its ``face_part``."""
        labels = self.geom_label[self.face_geom].astype(np.int64)
        return LabelledMesh(self.world_vertices(data), self.faces, labels)


# --- rendering --------------------------------------------------------------------------


@dataclass(frozen=True)
class SceneView:
    """One depth image of the scene as a cloud, n = pixels that hit something.

    ``points`` (n, 3) float64 world frame after noise; ``labels`` (n,) uint8
    (:data:`LABEL_OBJECT` / :data:`LABEL_OTHER`); ``geoms`` (n,) int64 the MuJoCo geom hit;
    ``normals`` (n, 3) unit world normals of the hit triangles; ``pixels`` (n, 2) int32
    (u, v), row-major; ``depth`` (n,) camera-frame z after noise and ``exact_depth`` before.
    """

    points: np.ndarray
    labels: np.ndarray
    geoms: np.ndarray
    normals: np.ndarray
    pixels: np.ndarray
    depth: np.ndarray
    exact_depth: np.ndarray


def render_scene_view(
    scene: Scene,
    camera_pose: np.ndarray,
    settings: RenderSettings | None = None,
    rng: np.random.Generator | None = None,
    include_robot: bool = True,
    meshes: SceneMeshes | None = None,
    nthreads: int = 0,
) -> SceneView:
    """Ray-cast one depth image of ``scene`` as it is now (see :func:`render_scene_cloud`).

    ``meshes``: the scene's triangles from :meth:`SceneMeshes.from_model` (built here when
    None; pass it to render many views of one model cheaply). ``nthreads`` bounds Embree's
    threads for the cast (the BVH is always built single-threaded, as in stage ``render``,
    so that which of two triangles sharing an edge is reported never depends on threads).
    """
    settings = settings or DEFAULT_SETTINGS
    pose = np.asarray(camera_pose, dtype=np.float64).reshape(4, 4)
    if settings.noise_scale > 0.0 and rng is None:
        raise ValueError("render_scene_view needs an rng when settings.noise_scale > 0")
    meshes = meshes or SceneMeshes.from_model(scene.model, include_robot)
    mesh = meshes.labelled_mesh(scene.data)
    intr = settings.intrinsics
    raycaster = build_scene(mesh, nthreads=1)
    corners = box_corners(mesh.vertices.min(axis=0), mesh.vertices.max(axis=0))
    (hits,) = cast_views(raycaster, pose[None], intr, corners, face_normals(mesh), nthreads)
    depth = noisy_depth(hits.depth, settings.noise_scale, rng)  # one normal per hit pixel, row-major
    points = unproject(hits.pixels, depth, pose, intr)
    geoms = meshes.face_geom[hits.faces]
    return SceneView(
        points, meshes.geom_label[geoms], geoms, hits.normals, hits.pixels, depth, hits.depth
    )


def render_scene_cloud(
    scene: Scene,
    camera_pose: np.ndarray,
    settings: RenderSettings | None = None,
    rng: np.random.Generator | None = None,
    include_robot: bool = True,
) -> tuple[np.ndarray, np.ndarray]:
    """The partial cloud a depth camera at ``camera_pose`` sees of ``scene`` now.

    ``camera_pose`` (4, 4) camera-to-world, OpenCV axes (e.g.
    :func:`dsq.sim.scene.camera_pose`); ``settings`` gives the intrinsics and
    ``noise_scale`` (default :data:`DEFAULT_SETTINGS`: 640 × 576, fx = fy = 504, noise 1);
    ``rng`` draws the axial noise, one standard normal per hit pixel in row-major order
    (none when ``noise_scale`` is 0). Returns ``points`` (n, 3) float64 in the world frame
    and ``labels`` (n,) uint8: :data:`LABEL_OBJECT` (1) on the object, :data:`LABEL_OTHER`
    (0) on the table, bin and robot. The same scene state, settings and rng state give the
    same cloud.
    """
    view = render_scene_view(scene, camera_pose, settings, rng, include_robot)
    return view.points, view.labels


def noise_free(settings: RenderSettings | None = None) -> RenderSettings:
    """``settings`` (default :data:`DEFAULT_SETTINGS`) with ``noise_scale`` 0."""
    return replace(settings or DEFAULT_SETTINGS, noise_scale=0.0)


# --- segmentation ---------------------------------------------------------------------


@dataclass(frozen=True)
class Segmentation:
    """Result of :func:`segment_points`: ``indices`` (m,) int64, sorted, of the object's
    points in the input; ``plane`` (4,) (a, b, c, d) with unit (a, b, c) pointing up, away
    from the table (a point p is at height (a, b, c) · p + d); ``table`` (t,) int64 indices
    of the plane's inliers; ``margin`` (m) the height cut that was used."""

    indices: np.ndarray
    plane: np.ndarray
    table: np.ndarray
    margin: float


def _cloud(points: np.ndarray) -> o3d.geometry.PointCloud:
    return o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.ascontiguousarray(points, dtype=np.float64)))


def _seed(seed: int | np.random.Generator) -> int:
    if isinstance(seed, np.random.Generator):
        return int(seed.integers(0, 2**31 - 1))
    return int(seed) % (2**31 - 1)


def fit_table_plane(
    points: np.ndarray,
    table_normal_hint: np.ndarray | None = None,
    seed: int | np.random.Generator = 0,
    distance_threshold: float = 0.004,
    iterations: int = 1000,
    max_tilt: float = math.radians(10.0),
    max_planes: int = 4,
    sample_points: int = 30000,
) -> tuple[np.ndarray, np.ndarray]:
    """The table plane of ``points`` (n, 3) and its inliers (steps 1–3:
    :func:`dsq.estimate.table.fit_plane`).

    1. RANSAC (:func:`dsq.estimate.table.ransac_plane`: 3-point hypotheses, ``iterations``,
       inliers within ``distance_threshold`` m) on every k-th point, k = ceil(n /
       ``sample_points``), drawn from ``rng_for(s, "table-ransac")`` with s = ``seed`` (or one
       integer drawn from it when it is a generator) plus the attempt's number.
    2. Refinement: Tukey-biweight IRLS on the same points
       (:func:`dsq.estimate.table.refine_plane`, to 1e-13): it converges to the same plane from
       any of the near-equal hypotheses, so the result is independent of ``seed`` in practice.
    3. Inliers: all points within ``distance_threshold`` of it, fitted once more by least
       squares (identical inlier sets give bit-identical planes).

    With ``table_normal_hint`` (3,), a plane whose normal is more than ``max_tilt`` rad from
    it (a wall, the object's own large face) is set aside and RANSAC runs again on the rest,
    up to ``max_planes`` times; the normal is returned pointing along the hint. Without a
    hint the largest plane is taken, its normal pointing to the side where most of the other
    points lie (objects stand on a table; nothing below it is seen). Returns (plane (4,)
    (a, b, c, d) with unit (a, b, c), inlier mask (n,)); ValueError when no acceptable plane
    is found.
    """
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if len(points) < 3:
        raise ValueError(f"need at least 3 points to fit the table plane, got {len(points)}")
    hint = None
    if table_normal_hint is not None:
        hint = np.asarray(table_normal_hint, dtype=np.float64).reshape(3)
        hint = hint / np.linalg.norm(hint)
    sample = points[:: max(1, -(-len(points) // max(sample_points, 3)))]
    base_seed = _seed(seed)
    remaining = np.arange(len(sample))
    for attempt in range(max_planes if hint is not None else 1):
        if len(remaining) < 3:
            break
        normal, offset, inliers, found = fit_plane(points, sample, distance_threshold, iterations,
                                                   rng_for(base_seed + attempt, "table-ransac"), remaining)
        plane = np.append(normal, offset)
        if hint is None:
            heights = points[~inliers] @ plane[:3] + plane[3]
            if np.count_nonzero(heights < 0) > np.count_nonzero(heights > 0):
                plane = -plane
            return plane, inliers
        if plane[:3] @ hint < 0:
            plane = -plane
        if plane[:3] @ hint >= math.cos(max_tilt):
            return plane, inliers
        remaining = remaining[~found]
    raise ValueError("no plane within max_tilt of the table normal hint")


def _largest_cluster(points: np.ndarray, eps: float, min_points: int) -> np.ndarray:
    """Mask (n,) of the largest DBSCAN cluster (open3d; ties: the lowest label)."""
    if len(points) == 0:
        return np.zeros(0, dtype=bool)
    labels = np.asarray(_cloud(points).cluster_dbscan(eps, min_points), dtype=np.int64)
    if labels.max(initial=-1) < 0:
        return np.zeros(len(points), dtype=bool)
    counts = np.bincount(labels[labels >= 0])
    return labels == int(np.argmax(counts))


def table_noise(heights: np.ndarray, depth: float = 0.05) -> float:
    """Robust standard deviation (m) of the table's points about its plane, from the
    ``heights`` (n,) of a cloud: only table points lie (just) below the plane (nothing under
    a table is seen), so the heights in (−``depth``, 0) form a half-normal whose median is
    0.6745 σ. 0 when no point lies below."""
    below = -heights[(heights < 0.0) & (heights > -depth)]
    return float(np.median(below) / 0.6745) if below.size else 0.0


def plane_frame(normal: np.ndarray) -> np.ndarray:
    """(3, 2) two orthonormal vectors spanning the plane of unit ``normal`` (3,)."""
    u = np.cross(normal, [1.0, 0.0, 0.0] if abs(normal[0]) < 0.9 else [0.0, 1.0, 0.0])
    u /= np.linalg.norm(u)
    return np.stack([u, np.cross(normal, u)], axis=1)


def footprint_band(
    points: np.ndarray,
    heights: np.ndarray,
    plane: np.ndarray,
    obj: np.ndarray,
    margin: float,
    tolerance: float,
    link: float,
) -> np.ndarray:
    """The object's lowest stripe, which the height margin cut away: indices of the points
    of the band 0 < height <= ``margin`` that

    - project onto the table inside the 2-D convex hull of the projected object points
      ``obj`` (k,) grown by ``tolerance`` m (table points in front of the object lie
      outside it, except within the tolerance plus the noise of its silhouette), and
    - are connected to an object point by a chain of such band points, each step shorter
      than ``link`` m (the visible table under an overhang — below a sphere, a lying
      cylinder, a mug's handle — lies inside the footprint but is not connected to the
      object's visible surface, which ends higher up).

    ``heights`` (n,) are the points' heights above ``plane`` (4,); put a negative value to
    keep a point out of the band. The chains are the connected components of a radius graph
    (scipy ``cKDTree.query_pairs`` and ``connected_components``).
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import ConvexHull, QhullError, cKDTree

    empty = np.zeros(0, dtype=np.int64)
    if len(obj) < 3:
        return empty
    frame = plane_frame(plane[:3])
    try:
        hull = ConvexHull(points[obj] @ frame)
    except QhullError:  # degenerate footprint (a line of points)
        return empty
    band = np.flatnonzero((heights > 0.0) & (heights <= margin))
    outside = (points[band] @ frame) @ hull.equations[:, :2].T + hull.equations[:, 2]
    band = band[outside.max(axis=1) <= tolerance]
    if band.size == 0:
        return empty
    # Only the object's points near the band can link to it.
    seeds = obj[heights[obj] <= margin + link]
    nodes = np.concatenate([seeds, band])
    edges = cKDTree(points[nodes]).query_pairs(link, output_type="ndarray")
    graph = coo_matrix((np.ones(len(edges)), (edges[:, 0], edges[:, 1])), shape=(len(nodes), len(nodes)))
    _, component = connected_components(graph, directed=False)
    linked = np.isin(component[len(seeds) :], component[: len(seeds)])
    return band[linked]


def segment_points(
    points: np.ndarray,
    table_normal_hint: np.ndarray | None = None,
    seed: int | np.random.Generator = 0,
    *,
    distance_threshold: float = 0.004,
    iterations: int = 1000,
    max_tilt: float = math.radians(10.0),
    min_margin: float = 0.002,
    noise_sigmas: float = 4.0,
    workspace: np.ndarray | None = None,
    cluster_eps: float = 0.02,
    cluster_min_points: int = 10,
    footprint_tolerance: float | None = 0.0005,
    footprint_link: float = 0.003,
    outlier_neighbors: int = 20,
    outlier_std: float = 5.0,
) -> Segmentation:
    """Which points of a scene cloud ``points`` (n, 3) belong to the object on the table.

    1. Table: :func:`fit_table_plane` (RANSAC inlier distance ``distance_threshold`` m,
       ``iterations``, at most ``max_tilt`` rad from ``table_normal_hint``, ``seed``).
    2. Above the table: height > margin, with margin = max(``min_margin``,
       ``noise_sigmas`` · σ) and σ the table's own noise (:func:`table_noise`; 1.2 mm for
       the default camera and scene at noise scale 1, so the margin is 4.8 mm). With 4 σ
       about 3e-5 of the table's points pass, too sparse to form a cluster.
    3. Workspace: optionally only points inside the world box ``workspace`` (2, 3)
       (low, high corners; :func:`table_workspace` for the default scene), which leaves out
       the bin and the robot.
    4. Object: the largest DBSCAN cluster (open3d ``cluster_dbscan``, radius
       ``cluster_eps`` m, ``cluster_min_points`` core points). 2 cm, because a face seen
       at a grazing 80° is sampled only every 1.3 cm across at 0.9 m, and a smaller radius
       cuts it off the object as clusters of its own.
    5. Its base: the points of the band (0, margin] inside the cluster's footprint grown by
       ``footprint_tolerance`` m and linked to the cluster by steps under
       ``footprint_link`` m (:func:`footprint_band`): the stripe the margin cut off the
       object's sides; None skips this.
    6. Outliers: open3d ``remove_statistical_outlier`` (``outlier_neighbors`` neighbours;
       a point goes when its mean neighbour distance exceeds the mean by ``outlier_std``
       standard deviations; loose by default, since the silhouettes, edges and grazing
       faces of a small view have a larger spacing that a 2–3 σ filter takes for
       outliers); 0 neighbours skips it.

    Deterministic: open3d's RANSAC is seeded and its plane refined by IRLS to the same
    plane whichever hypothesis won (:func:`fit_table_plane`); the other steps are
    deterministic. Empty ``indices`` when nothing stands on the table.
    """
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if not np.all(np.isfinite(points)):
        raise ValueError("the cloud has non-finite points")
    plane, table = fit_table_plane(points, table_normal_hint, seed, distance_threshold, iterations, max_tilt)
    heights = points @ plane[:3] + plane[3]
    margin = max(min_margin, noise_sigmas * table_noise(heights))
    inside = np.ones(len(points), dtype=bool)
    if workspace is not None:
        box = np.asarray(workspace, dtype=np.float64).reshape(2, 3)
        inside = np.all((points >= box[0]) & (points <= box[1]), axis=1)
    candidates = np.flatnonzero(inside & (heights > margin))
    candidates = candidates[_largest_cluster(points[candidates], cluster_eps, cluster_min_points)]
    if footprint_tolerance is not None and len(candidates):
        in_heights = np.where(inside, heights, -1.0)  # the band only inside the workspace
        band = footprint_band(
            points, in_heights, plane, candidates, margin, footprint_tolerance, footprint_link
        )
        candidates = np.union1d(candidates, band)
    if outlier_neighbors > 0 and len(candidates) > outlier_neighbors:
        _, kept = _cloud(points[candidates]).remove_statistical_outlier(outlier_neighbors, outlier_std)
        candidates = candidates[np.sort(np.asarray(kept, dtype=np.int64))]
    return Segmentation(np.sort(candidates), plane, np.flatnonzero(table), margin)


def table_point_normal(plane: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The plane (4,) (a, b, c, d) as the ``table_point`` (3,) nearest the origin and unit
    ``table_normal`` (3,) that the grasp planners take."""
    plane = np.asarray(plane, dtype=np.float64).reshape(4)
    length = float(np.linalg.norm(plane[:3]))
    normal = plane[:3] / length
    return -plane[3] / length * normal, normal


def table_workspace(
    config: SceneConfig | None = None, x_min: float = 0.2, height: float = 0.3, bin_gap: float = 0.02
) -> np.ndarray:
    """(2, 3) world box over the table of a scene ``config`` (default
    :class:`~dsq.sim.scene.SceneConfig`) where objects are placed and nothing else stands:
    x from ``x_min`` (ahead of the robot's base, which reaches x = 0.07 m) to the table's far
    edge; y over the table's width, but when the bin's outer walls reach into that x range,
    only the wider side of the table beside the bin, stopping ``bin_gap`` short of its
    walls; z from 1 cm below the table top to ``height`` above it (below the hand at the
    home pose, 0.49 m)."""
    cfg = config or SceneConfig()
    (cx, cy), (hx, hy) = cfg.table_center, cfg.table_half
    x_low, x_high = max(x_min, cx - hx), cx + hx
    y_low, y_high = cy - hy, cy + hy
    (bx, by), (bhx, bhy) = cfg.bin_center, cfg.bin_half
    outer_x, outer_y = bhx + cfg.bin_wall, bhy + cfg.bin_wall
    if bx - outer_x < x_high and bx + outer_x > x_low:  # the bin is in the way: keep the wider side
        below, above = by - outer_y - bin_gap, by + outer_y + bin_gap
        if above < y_high and (y_high - above >= below - y_low or below <= y_low):
            y_low = max(y_low, above)
        elif below > y_low:
            y_high = min(y_high, below)
    low = [x_low, y_low, cfg.table_top - 0.01]
    return np.array([low, [x_high, y_high, cfg.table_top + height]])


def segment_object(
    points: np.ndarray,
    table_normal_hint: np.ndarray | None = None,
    seed: int | np.random.Generator = 0,
    **options: Any,
) -> tuple[np.ndarray, np.ndarray]:
    """Table removal and object extraction (:func:`segment_points`, whose keyword
    ``options`` it takes, e.g. ``workspace=table_workspace(scene.config)``): returns the
    object's points (m, 3) float64 and the table plane (4,) (a, b, c, d), unit normal
    pointing up (:func:`table_point_normal` turns it into the planners' point and normal)."""
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    result = segment_points(points, table_normal_hint, seed, **options)
    return points[result.indices], result.plane


__all__ = [
    "DEFAULT_SETTINGS",
    "LABEL_OBJECT",
    "LABEL_OTHER",
    "SceneMeshes",
    "SceneView",
    "Segmentation",
    "fit_table_plane",
    "footprint_band",
    "geom_mesh",
    "noise_free",
    "render_scene_cloud",
    "render_scene_view",
    "robot_geoms",
    "segment_object",
    "segment_points",
    "table_noise",
    "table_point_normal",
    "table_workspace",
]
