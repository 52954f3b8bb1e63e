"""The grasp planners' one skeleton: shared settings, the score, ranking and the pipeline.

Every planner supplies only its object geometry, a :class:`PlannerGeometry`:
:class:`dsq.grasp.selection.UnionGeometry` (a union of DSQs, thesis §3.2),
:class:`dsq.grasp.hull.HullGeometry` (the support-extruded convex hull of the view),
:class:`dsq.grasp.obb.BoxGeometry` (the view's gravity-aligned box) and
:class:`dsq.grasp.raw.RawGeometry` (the observed points). :func:`plan` runs the rest:

1. ``geometry.propose``: the candidates (surface samples → antipodal pairs →
   :class:`~dsq.grasp.antipodal.GraspCandidates`) and the object points its cheap test uses
   (a :class:`Proposal`);
2. fingers opened to width + ``clearance`` (:func:`dsq.grasp.hand.grasp_openings`), a candidate
   whose fingers would reach into the table backed off along its approach by up to
   ``standoff`` (:func:`back_off`), and the score below;
3. the first pass, walking the candidates best first in chunks (:func:`first_passing`): the
   exact table test (:func:`dsq.grasp.hand.table_collisions`) and then the geometry's cheap,
   vectorised ``cheap_collisions``, until ``max_checked`` candidates pass;
4. the geometry's ``exact_collisions`` (fcl) on those: all of them when ``max_grasps`` is
   None, else best first in chunks until ``max_grasps`` are free (the same grasps, fewer tests);
5. the best ``max_grasps`` of what is left (all when None), as :class:`Grasp` (best first).

Score of a candidate with approach axis z (its pose's z), antipodal quality c and table
normal n (unit, pointing away from the table), thesis §3.2.3:

    score = −z · n + tie_weight · (c − cos θ_max) / (1 − cos θ_max)

The first term is the cosine of the angle between the approach and straight down (1 for a
top-down grasp, 0 for a horizontal one). The second maps the quality onto [0, 1] and, with the
default ``tie_weight`` 0.01, only reorders grasps whose approaches are within about 8° of each
other near vertical (1 − cos 8° ≈ 0.01): top-down first, ties broken by antipodal quality.

This is ranking ``"top_down"`` (:data:`RANKINGS`), the default, unchanged. Ranking
``"weight_aware"`` also weighs the object's estimated weight. The geometry estimates its solid
(:meth:`PlannerGeometry.mass_properties`, :mod:`dsq.grasp.mass`: uniform density): centre of
mass g, volume V and radius R (the largest distance from g to the solid); the mass is
m = ``density`` · V. For a candidate with contacts p, q, grasp centre h = (p + q) / 2, closing
axis a (unit, the pose's y) and r = g − h, with gravity −m · G · n (G = 9.81 m/s²):

    τ_a   = m · G · |a · (r × n)|                  gravity's torque about the closing axis (N·m)
    τ_max = 2 · F · (2/3) · μ · ρ                  the two pads' torsional capacity (N·m)
    d     = |r − (r · a) a|                        the centre of mass's distance to the closing line (m)

    score = −z · n + tie_weight · (c − cos θ_max) / (1 − cos θ_max)
            − lever_weight · d / R − DEMOTION · [τ_a > τ_max]

with F = ``grip_force``, μ = ``pad_friction``, ρ = ``pad_radius`` (the trials' physics, cited at
:data:`GRIP_FORCE`): 2 × 70 N × (2/3) × 0.5 × 8 mm = 0.373 N·m. A grasp whose static gravity
torque exceeds the pads' capacity twists out of the fingers: DEMOTION (:data:`DEMOTION`, 10, or
3 + tie_weight + lever_weight when that is more: beyond the span of the other terms, [−2, 1.01]
by default) ranks every such grasp below all that hold, in their own order. d ranges over [0, R] (the closing line passes through two surface points), so the lever
term costs at most ``lever_weight`` (default 1, as much as the top-down term gains from a
horizontal to a vertical approach): among grasps of equal approach, the one nearest the centre
of mass wins; and d is the lever of the worst-case gravity torque, m · G · d, if the object
swings about the closing axis (a bottle held by its neck). The lever term needs no mass, so an
error in the assumed density moves only the demotion. Ranking ``"torque_only"`` is the
ablation without the lever term (``lever_weight`` ignored). The lift itself needs the pads'
sliding friction to carry the weight, 2 · μ · F >= m · G (70 N against 6.5 N for the heaviest
Table 4.3 object, the 0.665 kg hammer): :func:`lift_load` is that ratio, and :func:`plan` warns
(:class:`HeavyObjectWarning`) when a weight-aware plan's object is heavier than even the best
grasp can lift. Not modelled: the torsional capacity that the sliding load uses up (at that 9 %
of the sliding friction, an elliptic friction cone keeps over 99 % of it), the pads' finite
width, and inertial loads in transit.

The DSQ planner's surface samples are shared between the parts by area; with ``part_floor``
f > 0 (the weight-aware rankings' default, 0.5) each of the P parts first gets ⌊f · samples / P⌋
of them (samples / (2P) at 0.5) and the rest go by area
(:func:`dsq.grasp.antipodal.part_counts`), so that a small part (a bottle's neck, a mug's or a
hammer's handle) gets candidates; the total stays ``samples``. ``"top_down"``'s default,
f = 0, is the area-proportional draw exactly as before.

The default ranking is :data:`DEFAULT_RANKING` (the thesis's); the trials' ranking is the
``grasp.ranking`` param, a benchmark's choice (``benchmarks/grasp_ranking.py``) on instances
and placements other than the test ones.

**Standoff.** A candidate's gripper origin is the contacts' midpoint, which puts the contacts
at the middle of the finger pads (:data:`dsq.grasp.hand.TCP_OFFSET`). On a low object (a
Jenga block lying flat, a hammer's head) the antipodal contacts sit a few millimetres above
the table and the fingertips, 8.75 mm further down, reach into it. The pad is 17.5 mm long
along the approach, so the gripper can back off along its approach and still touch the same
contacts nearer the fingertips: :func:`back_off` raises each candidate that reaches into the
table by the least that clears it, when that is at most ``standoff`` (m), and leaves the rest
as they are. :data:`MAX_STANDOFF` (4.375 mm, a quarter of the pad: the contacts stay on the
pad's middle half) is what the trials use (``grasp.standoff_mm``); the library's default is 0,
the thesis's planner.

A new planner is one module: a :class:`PlannerGeometry` subclass and a function that builds
it and calls :func:`plan`.
"""

from __future__ import annotations

import math
import numbers
import warnings
from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from dsq.grasp.antipodal import MAX_ANGLE, MAX_WIDTH, MIN_WIDTH, ROTATIONS, GraspCandidates
from dsq.grasp.frames import approach_axes
from dsq.grasp.hand import (
    CLEARANCE,
    TABLE_MARGIN,
    PandaHand,
    grasp_openings,
    load_panda_hand,
    lowest_heights,
    table_collisions,
)
from dsq.grasp.mass import MassProperties

__all__ = [
    "DEFAULT_RANKING",
    "DEMOTION",
    "DENSITY",
    "GRAVITY",
    "GRIP_FORCE",
    "LEVER_WEIGHT",
    "MAX_STANDOFF",
    "PAD_FRICTION",
    "PAD_RADIUS",
    "RANKINGS",
    "TIE_WEIGHT",
    "WEIGHT_PART_FLOOR",
    "Grasp",
    "HeavyObjectWarning",
    "PlannerGeometry",
    "PlannerSettings",
    "Proposal",
    "back_off",
    "first_passing",
    "grasp_scores",
    "grasps_from",
    "lift_load",
    "plan",
    "rank",
    "score_candidates",
    "tabletop_settings",
    "torsional_capacity",
    "unit",
    "weight_terms",
]

#: Weight of the normalised antipodal quality against the top-down term.
TIE_WEIGHT = 0.01
#: The rankings (module docstring): today's top-down one, the weight-aware one and its
#: ablation without the lever term.
RANKINGS = ("top_down", "weight_aware", "torque_only")
#: The library's default ranking, the thesis's top-down one (so ``plan`` keeps its meaning for
#: callers); the trials choose theirs with ``grasp.ranking``, decided by
#: ``benchmarks/grasp_ranking.py`` on instances and placements other than the stage's.
DEFAULT_RANKING = "top_down"
#: The most (m) a candidate backs off along its approach to clear the table (module docstring):
#: a quarter of the finger pad's length, whose flat inner face spans 0.0362–0.0537 m of the
#: finger frame (pybullet_data's ``franka_panda`` collision mesh, :mod:`dsq.sim.panda`), so the
#: contacts stay on the pad's middle half.
MAX_STANDOFF = 0.25 * (0.0537 - 0.0362)
#: The weight-aware rankings' default ``part_floor``: samples / (2 · parts) per part first.
WEIGHT_PART_FLOOR = 0.5
#: Weight of the lever term d / R against the top-down term (module docstring).
LEVER_WEIGHT = 1.0
#: What a grasp whose gravity torque exceeds the pads' capacity loses: more than the span of
#: the other terms ([−2, 1.01] by default; 3 + tie_weight + lever_weight when that is more),
#: so it ranks below every grasp that holds.
DEMOTION = 10.0
#: Standard gravity (m/s²).
GRAVITY = 9.81
#: The planner's grip assumptions, the trials' physics with the same sources (the planner does
#: not import the simulator; tests/test_grasp_ranking.py checks that the two agree):
#: the Franka Hand's continuous grip force (N) (Franka Emika, *Panda datasheet*, "Hand:
#: continuous force 70 N, maximum force 140 N");
GRIP_FORCE = 70.0
#: the pads' sliding friction (top of the tabulated dry sliding ranges, Lust, *CDA3000
#: Engineering Guide*, Table 7.21: wood on wood μ_k 0.30–0.50, steel on plastic μ_s 0.20–0.45);
PAD_FRICTION = 0.5
#: and the radius (m) of a pad's contact patch, a disc just inside the flat 17.5 × 17.4 mm pad of
#: the Franka finger's collision mesh (half its side: 8.7 mm); a uniform-pressure disc of radius r transmits at most (2/3)·μ·r·F of torque
#: about its normal (Howe & Cutkosky, "Practical force-motion models for sliding
#: manipulation", IJRR 1996).
PAD_RADIUS = 0.008
#: The assumed density (kg/m³) of an object of unknown mass: water's, a neutral prior for
#: household objects (filled containers, fruit, wood and plastic lie within a factor of 2–3
#: of it), not fitted to any trial object. The trials' meshes without a mass are simulated at
#: ``grasp.density`` (500); the Table 4.3 objects at their YCB masses.
DENSITY = 1000.0


def _count(name: str, value: Any, allow_none: bool = False) -> None:
    """ValueError unless ``value`` is an integer >= 1 (or None when ``allow_none``)."""
    if value is None and allow_none:
        return
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < 1:
        wanted = "an integer >= 1" + (" or None" if allow_none else "")
        raise ValueError(f"PlannerSettings: {name} must be {wanted}, got {value!r}")


@dataclass(frozen=True)
class PlannerSettings:
    """The knobs every planner shares (each planner's own knobs are its geometry's).

    ``samples`` surface samples (or observed points) seed the antipodal pairs (a union's parts
    get ``part_floor`` · samples / parts each first, the rest by area; None: the ranking's
    default, :attr:`sample_floor`), each pair gives
    ``rotations`` poses spun about its closing line; of the candidates, best first, the first
    ``max_checked`` that pass the table and cheap tests go through the exact collision test;
    at most ``max_grasps`` grasps are returned (all that pass when None). Pairs are antipodal
    within ``max_angle`` (rad) and ``min_width`` <= width <= ``max_width`` (m); fingers open
    to width + ``clearance`` (m); a link closer than ``table_margin`` (m) to the table
    collides, and a candidate backs off up to ``standoff`` (m) along its approach to clear it
    (:func:`back_off`; 0: not at all); ``tie_weight`` weighs the quality in the score (module docstring). ``ranking``
    (:data:`RANKINGS`) picks the score; the weight-aware ones assume ``density`` (kg/m³), weigh
    the lever by ``lever_weight`` and take the pads' torsional capacity from ``grip_force`` (N),
    ``pad_friction`` and ``pad_radius`` (m) (module docstring). The box planner has no samples
    or spins: it ignores ``samples``, ``part_floor`` and ``rotations``.
    """

    samples: int = 300
    rotations: int = ROTATIONS
    max_checked: int = 200
    max_grasps: int | None = None
    max_angle: float = MAX_ANGLE
    min_width: float = MIN_WIDTH
    max_width: float = MAX_WIDTH
    clearance: float = CLEARANCE
    table_margin: float = TABLE_MARGIN
    standoff: float = 0.0
    tie_weight: float = TIE_WEIGHT
    ranking: str = DEFAULT_RANKING
    part_floor: float | None = None
    density: float = DENSITY
    lever_weight: float = LEVER_WEIGHT
    grip_force: float = GRIP_FORCE
    pad_friction: float = PAD_FRICTION
    pad_radius: float = PAD_RADIUS

    def __post_init__(self) -> None:
        _count("samples", self.samples)
        _count("rotations", self.rotations)
        _count("max_checked", self.max_checked)
        _count("max_grasps", self.max_grasps, allow_none=True)
        if self.ranking not in RANKINGS:
            raise ValueError(f"PlannerSettings: ranking must be one of {', '.join(RANKINGS)}, got {self.ranking!r}")
        reals = ("max_angle", "min_width", "max_width", "clearance", "table_margin", "standoff", "tie_weight", "density",
                 "lever_weight", "grip_force", "pad_friction", "pad_radius")
        if self.part_floor is not None:
            reals += ("part_floor",)
        for name in reals:
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, numbers.Real) or not math.isfinite(value):
                raise ValueError(f"PlannerSettings: {name} must be a finite number, got {value!r}")
        if self.part_floor is not None and not 0.0 <= self.part_floor <= 1.0:
            raise ValueError(f"PlannerSettings: part_floor must be in [0, 1] or None, got {self.part_floor}")
        if self.lever_weight < 0.0:
            raise ValueError(f"PlannerSettings: lever_weight must be >= 0, got {self.lever_weight}")
        if not 0.0 <= self.standoff <= 2.0 * MAX_STANDOFF:
            raise ValueError(f"PlannerSettings: standoff must be in [0, {2000 * MAX_STANDOFF:.2f}] mm (the contacts on "
                             f"the finger pad), got {1000 * self.standoff:.2f} mm")
        for name in ("density", "grip_force", "pad_friction", "pad_radius"):
            if getattr(self, name) <= 0.0:
                raise ValueError(f"PlannerSettings: {name} must be > 0, got {getattr(self, name)}")
        if not 0.0 < self.max_angle < 0.5 * math.pi:
            raise ValueError(f"PlannerSettings: max_angle must be in (0, π/2) rad, got {self.max_angle}")
        if not 0.0 <= self.min_width <= self.max_width:
            raise ValueError(
                f"PlannerSettings: need 0 <= min_width <= max_width, got {self.min_width}, {self.max_width}"
            )
        if self.clearance < 0.0 or self.tie_weight < 0.0:
            raise ValueError(
                f"PlannerSettings: clearance and tie_weight must be >= 0, got {self.clearance}, {self.tie_weight}"
            )

    @property
    def sample_floor(self) -> float:
        """The share of ``samples`` split equally between a union's parts first: ``part_floor``,
        or when None the ranking's own (0 for ``"top_down"``, :data:`WEIGHT_PART_FLOOR` else)."""
        if self.part_floor is not None:
            return float(self.part_floor)
        return 0.0 if self.ranking == "top_down" else WEIGHT_PART_FLOOR


@dataclass(frozen=True)
class Grasp:
    """One planned grasp: ``pose`` (4, 4) §6 gripper frame in the input frame, contact
    ``width`` (m), finger ``opening`` (m) used for the collision check, ``score`` (higher is
    better), antipodal ``quality`` and ``contacts`` (2, 3)."""

    pose: np.ndarray
    width: float
    opening: float
    score: float
    quality: float
    contacts: np.ndarray

    def to_json(self) -> dict[str, Any]:
        """DESIGN.md §6 form: ``{"pose": [[4×4]], "width": .., "score": ..}``."""
        return {
            "pose": [[float(v) for v in row] for row in self.pose],
            "width": float(self.width),
            "score": float(self.score),
        }


@dataclass(frozen=True)
class Proposal:
    """A geometry's candidates: ``candidates`` (g of them) and ``points`` (m, 3), the object
    points its cheap test uses (surface samples or the observed cloud; (0, 3) when none)."""

    candidates: GraspCandidates
    points: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))

    @classmethod
    def empty(cls) -> "Proposal":
        """No candidates (a degenerate view, or nothing that fits the hand)."""
        return cls(GraspCandidates.empty())


class PlannerGeometry(ABC):
    """What a planner knows of the object: its candidates and its collision tests.

    Subclasses implement :meth:`propose`; the two tests are optional (the defaults find no
    collision). Poses are (c, 4, 4) §6 gripper frames in the table's frame, openings (c,) m.
    """

    @abstractmethod
    def propose(self, rng: np.random.Generator, settings: PlannerSettings, hand: PandaHand) -> Proposal:
        """The candidates from ``settings.samples`` surface samples drawn from ``rng``, their
        antipodal pairs (``max_angle``, ``min_width``, ``max_width``) and ``rotations`` poses
        per pair; in a fixed order (ties in the score keep it)."""

    def cheap_collisions(
        self, hand: PandaHand, poses: np.ndarray, openings: np.ndarray, points: np.ndarray
    ) -> np.ndarray:
        """(c,) bool: sure collisions, from the proposal's ``points`` (m, 3); vectorised, run on
        every chunk of the first pass after the table test. Default: none."""
        return np.zeros(len(poses), dtype=bool)

    def exact_collisions(self, hand: PandaHand, poses: np.ndarray, openings: np.ndarray) -> np.ndarray:
        """(c,) bool: the hand touches the object; run on candidates that passed the first pass,
        in chunks (step 4), so a geometry builds its collider once (:meth:`cached_collider`).
        Default: none."""
        return np.zeros(len(poses), dtype=bool)

    def cached_collider(self, hand: PandaHand, build: Callable[[], Any]) -> Any:
        """``build()``'s collider for ``hand``, built on the first call and kept (its fcl BVH
        costs more than checking a chunk of candidates)."""
        kept = self.__dict__.get("_collider")
        if kept is None or kept[0] is not hand:
            kept = (hand, build())
            self.__dict__["_collider"] = kept
        return kept[1]

    def mass_properties(self, table_point: np.ndarray, table_normal: np.ndarray) -> MassProperties:
        """The object's estimated solid (:mod:`dsq.grasp.mass`), for the weight-aware rankings,
        given the support plane (``table_point`` (3,), unit ``table_normal`` (3,)). Only those
        rankings call it; the default raises NotImplementedError."""
        raise NotImplementedError(f"{type(self).__name__} has no mass_properties, which the weight-aware "
                                  f"rankings need")


def unit(vector: np.ndarray) -> np.ndarray:
    """``vector`` (3,) scaled to unit length (ValueError when it is zero or not finite)."""
    vector = np.asarray(vector, dtype=np.float64).reshape(3)
    length = float(np.linalg.norm(vector))
    if not np.isfinite(length) or length == 0.0:
        raise ValueError(f"table normal {vector.tolist()} must be a non-zero finite vector")
    return vector / length


def grasp_scores(
    poses: np.ndarray,
    quality: np.ndarray,
    table_normal: np.ndarray,
    tie_weight: float = TIE_WEIGHT,
    max_angle: float = MAX_ANGLE,
) -> np.ndarray:
    """Scores (g,) of gripper poses (g, 4, 4) with antipodal quality (g,) (module docstring)."""
    top_down = -approach_axes(poses) @ unit(table_normal)
    floor = math.cos(max_angle)
    normalised = np.clip((np.asarray(quality) - floor) / (1.0 - floor), 0.0, 1.0)
    return top_down + tie_weight * normalised


class HeavyObjectWarning(UserWarning):
    """The estimated weight exceeds what the pads' sliding friction can lift (:func:`lift_load`)."""


def torsional_capacity(settings: PlannerSettings) -> float:
    """τ_max (N·m): the two pads' torsional friction, 2 · F · (2/3) · μ · ρ (module docstring)."""
    return 2.0 * settings.grip_force * (2.0 / 3.0) * settings.pad_friction * settings.pad_radius


def lift_load(mass: float, settings: PlannerSettings) -> float:
    """m · G / (2 · μ · F): the share of the pads' sliding friction the weight of ``mass`` (kg)
    needs; above 1 no grasp can lift it."""
    return mass * GRAVITY / (2.0 * settings.pad_friction * settings.grip_force)


def weight_terms(
    poses: np.ndarray, contacts: np.ndarray, table_normal: np.ndarray, mass: MassProperties, density: float
) -> tuple[np.ndarray, np.ndarray]:
    """(τ_a (g,) N·m, d (g,) m): gravity's torque about each candidate's closing axis and the
    centre of mass's distance to its closing line (module docstring), for gripper poses
    (g, 4, 4) (closing axis: their y), ``contacts`` (g, 2, 3), unit ``table_normal`` (3,), the
    solid ``mass`` and the assumed ``density`` (kg/m³)."""
    axis = np.asarray(poses)[:, :3, 1]
    lever = mass.centre - np.asarray(contacts).mean(axis=1)  # r = g − h, (g, 3)
    torque = mass.mass(density) * GRAVITY * np.abs(np.einsum("gi,gi->g", axis, np.cross(lever, table_normal)))
    along = np.einsum("gi,gi->g", lever, axis)
    distance = np.sqrt(np.maximum(np.einsum("gi,gi->g", lever, lever) - along**2, 0.0))
    return torque, distance


def score_candidates(
    candidates: GraspCandidates, table_normal: np.ndarray, settings: PlannerSettings,
    mass: MassProperties | None = None,
) -> np.ndarray:
    """Scores (g,) of ``candidates`` under ``settings.ranking`` (module docstring); ``mass``
    (the geometry's solid) is needed by the weight-aware rankings only."""
    scores = grasp_scores(candidates.poses, candidates.quality, table_normal, settings.tie_weight, settings.max_angle)
    if settings.ranking == "top_down":
        return scores
    normal = unit(table_normal)
    if mass is None:
        raise ValueError(f"ranking {settings.ranking!r} needs the object's mass properties")
    torque, distance = weight_terms(candidates.poses, candidates.contacts, normal, mass, settings.density)
    demotion = max(DEMOTION, 3.0 + settings.tie_weight + settings.lever_weight)
    scores = scores - demotion * (torque > torsional_capacity(settings))
    if settings.ranking == "weight_aware" and mass.radius > 0.0:
        scores = scores - settings.lever_weight * np.minimum(distance / mass.radius, 1.0)
    return scores


def rank(scores: np.ndarray) -> np.ndarray:
    """Indices (g,) that sort ``scores`` (g,) best first (stable: equal scores keep order)."""
    return np.argsort(-np.asarray(scores), kind="stable")


def first_passing(order: np.ndarray, passes: Callable[[np.ndarray], np.ndarray], limit: int) -> np.ndarray:
    """The first ``limit`` indices of ``order`` (g,) that pass: ``passes(chunk)`` gives the
    boolean mask (c,) of a chunk (c,) of indices. Walks ``order`` in chunks of 2 · ``limit``,
    so that only about as many candidates are tested as needed (a handful of chunks at most:
    the best-scoring candidates usually suffice)."""
    kept: list[np.ndarray] = []
    found = 0
    for start in range(0, len(order), 2 * limit):
        chunk = order[start : start + 2 * limit]
        chunk = chunk[passes(chunk)]
        kept.append(chunk)
        found += len(chunk)
        if found >= limit:
            break
    return np.concatenate(kept)[:limit] if kept else order[:0]


def grasps_from(candidates: GraspCandidates, openings: np.ndarray, scores: np.ndarray, order: np.ndarray
                ) -> list[Grasp]:
    """The :class:`Grasp` of each candidate index in ``order``, with its finger ``openings``
    (g,) and ``scores`` (g,)."""
    return [
        Grasp(
            candidates.poses[i].copy(),
            float(candidates.widths[i]),
            float(openings[i]),
            float(scores[i]),
            float(candidates.quality[i]),
            candidates.contacts[i].copy(),
        )
        for i in order
    ]


def tabletop_settings(max_grasps: int | None = None, samples: int = 300,
                      ranking: str | None = None) -> PlannerSettings:
    """The settings the project's own tabletop paths plan with (``python -m dsq grasp``,
    :func:`dsq.scene.pipeline.run_scene`, the clear-the-table rounds): at most ``max_grasps``
    grasps from ``samples`` surface samples, ranked by ``ranking`` (None:
    :data:`DEFAULT_RANKING`), backing off from the table by up to :data:`MAX_STANDOFF` as the
    trials do."""
    return PlannerSettings(samples=samples, max_grasps=max_grasps, standoff=MAX_STANDOFF,
                           ranking=DEFAULT_RANKING if ranking is None else ranking)


def back_off(candidates: GraspCandidates, openings: np.ndarray, hand: PandaHand, table_point: np.ndarray,
             table_normal: np.ndarray, margin: float, standoff: float) -> GraspCandidates:
    """``candidates`` with each one whose hand, fingers open to ``openings`` (g,), comes closer
    than ``margin`` (m) to the table (``table_point`` (3,), unit ``table_normal`` (3,))
    moved back along its approach (its pose's z) by the least distance s <= ``standoff`` (m)
    that clears it (module docstring); the others, and those s cannot clear, unchanged.

    Backing off by s raises every point of the hand by s · (−z · n): the lift needed is
    (margin − lowest) / (−z · n), for an approach that points down at all."""
    if standoff <= 0.0 or len(candidates) == 0:
        return candidates
    lowest = lowest_heights(hand, candidates.poses, openings, table_point, table_normal)
    approach = candidates.poses[:, :3, 2]
    rate = -(approach @ table_normal)  # height gained per metre backed off
    deficit = margin - lowest
    with np.errstate(divide="ignore", invalid="ignore"):
        # 1e-9: so that the moved hand passes the table test in floating point too
        shift = np.where(rate > 1e-6, deficit / rate + 1e-9, np.inf)
    moved = (deficit > 0.0) & (shift <= standoff)
    if not moved.any():
        return candidates
    poses = candidates.poses.copy()
    poses[moved, :3, 3] -= shift[moved, None] * approach[moved]
    return GraspCandidates(poses, candidates.widths, candidates.quality, candidates.contacts, candidates.pair)


def plan(
    geometry: PlannerGeometry,
    table_point: np.ndarray,
    table_normal: np.ndarray,
    rng: np.random.Generator,
    settings: PlannerSettings | None = None,
    hand: PandaHand | None = None,
) -> list[Grasp]:
    """Collision-free grasps of ``geometry``, best first (module docstring, steps 1–5).

    ``table_point`` (3,) and ``table_normal`` (3,) (pointing up, any length) give the support
    plane; ``rng`` seeds the geometry's samples; ``settings`` default
    :class:`PlannerSettings`; ``hand`` default :func:`dsq.grasp.hand.load_panda_hand`. Empty
    list when nothing fits the hand or clears the object and the table.
    """
    if settings is None:
        settings = PlannerSettings()
    elif not isinstance(settings, PlannerSettings):
        raise TypeError(f"settings must be a PlannerSettings, got {type(settings).__name__}")
    normal = unit(table_normal)
    hand = hand or load_panda_hand()
    proposal = geometry.propose(rng, settings, hand)
    candidates = proposal.candidates
    if len(candidates) == 0:
        return []
    openings = grasp_openings(candidates.widths, hand, settings.clearance)
    candidates = back_off(candidates, openings, hand, table_point, normal, settings.table_margin, settings.standoff)
    mass = None
    if settings.ranking != "top_down":
        mass = geometry.mass_properties(np.asarray(table_point, dtype=np.float64).reshape(3), normal)
        load = lift_load(mass.mass(settings.density), settings)
        if load > 1.0:
            warnings.warn(f"estimated mass {mass.mass(settings.density):.2f} kg needs {load:.2f} × the pads' "
                          f"sliding friction to lift", HeavyObjectWarning, stacklevel=2)
    scores = score_candidates(candidates, normal, settings, mass)

    def passes(chunk: np.ndarray) -> np.ndarray:
        poses, widths = candidates.poses[chunk], openings[chunk]
        ok = ~table_collisions(hand, poses, widths, table_point, normal, settings.table_margin)
        ok[ok] = ~geometry.cheap_collisions(hand, poses[ok], widths[ok], proposal.points)
        return ok

    def collision_free(chunk: np.ndarray) -> np.ndarray:
        return ~geometry.exact_collisions(hand, candidates.poses[chunk], openings[chunk])

    order = first_passing(rank(scores), passes, settings.max_checked)
    if order.size and settings.max_grasps is None:
        order = order[collision_free(order)]
    elif order.size:
        # The best max_grasps that are free: the same as testing all and cutting, in fewer tests.
        order = first_passing(order, collision_free, settings.max_grasps)
    return grasps_from(candidates, openings, scores, order)
