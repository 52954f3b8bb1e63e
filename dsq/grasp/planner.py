"""The grasp planners' one skeleton: shared settings, the score, ranking and the pipeline.

Every planner supplies only its object geometry, a :class:`PlannerGeometry`:
:class:`dsq.grasp.selection.UnionGeometry` (a union of DSQs, thesis §3.2),
:class:`dsq.grasp.hull.HullGeometry` (the support-extruded convex hull of the view),
:class:`dsq.grasp.obb.BoxGeometry` (the view's gravity-aligned box) and
:class:`dsq.grasp.raw.RawGeometry` (the observed points). :func:`plan` runs the rest:

1. ``geometry.propose``: the candidates (surface samples → antipodal pairs →
   :class:`~dsq.grasp.antipodal.GraspCandidates`) and the object points its cheap test uses
   (a :class:`Proposal`);
2. fingers opened to width + ``clearance`` (:func:`dsq.grasp.hand.grasp_openings`) and the
   score below;
3. the first pass, walking the candidates best first in chunks (:func:`first_passing`): the
   exact table test (:func:`dsq.grasp.hand.table_collisions`) and then the geometry's cheap,
   vectorised ``cheap_collisions``, until ``max_checked`` candidates pass;
4. the geometry's ``exact_collisions`` (fcl) on those;
5. the best ``max_grasps`` of what is left (all when None), as :class:`Grasp` (best first).

Score of a candidate with approach axis z (its pose's z), antipodal quality c and table
normal n (unit, pointing away from the table), thesis §3.2.3:

    score = −z · n + tie_weight · (c − cos θ_max) / (1 − cos θ_max)

The first term is the cosine of the angle between the approach and straight down (1 for a
top-down grasp, 0 for a horizontal one). The second maps the quality onto [0, 1] and, with the
default ``tie_weight`` 0.01, only reorders grasps whose approaches are within about 8° of each
other near vertical (1 − cos 8° ≈ 0.01): top-down first, ties broken by antipodal quality.

A new planner is one module: a :class:`PlannerGeometry` subclass and a function that builds
it and calls :func:`plan`.
"""

from __future__ import annotations

import math
import numbers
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
    table_collisions,
)

__all__ = [
    "TIE_WEIGHT",
    "Grasp",
    "PlannerGeometry",
    "PlannerSettings",
    "Proposal",
    "first_passing",
    "grasp_scores",
    "grasps_from",
    "plan",
    "rank",
    "unit",
]

#: Weight of the normalised antipodal quality against the top-down term.
TIE_WEIGHT = 0.01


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

    ``samples`` surface samples (or observed points) seed the antipodal pairs, each pair gives
    ``rotations`` poses spun about its closing line; of the candidates, best first, the first
    ``max_checked`` that pass the table and cheap tests go through the exact collision test;
    at most ``max_grasps`` grasps are returned (all that pass when None). Pairs are antipodal
    within ``max_angle`` (rad) and ``min_width`` <= width <= ``max_width`` (m); fingers open
    to width + ``clearance`` (m); a link closer than ``table_margin`` (m) to the table
    collides; ``tie_weight`` weighs the quality in the score (module docstring). The box
    planner has no samples or spins: it ignores ``samples`` and ``rotations``.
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
    tie_weight: float = TIE_WEIGHT

    def __post_init__(self) -> None:
        _count("samples", self.samples)
        _count("rotations", self.rotations)
        _count("max_checked", self.max_checked)
        _count("max_grasps", self.max_grasps, allow_none=True)
        reals = ("max_angle", "min_width", "max_width", "clearance", "table_margin", "tie_weight")
        for name in reals:
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, numbers.Real) or not math.isfinite(value):
                raise ValueError(f"PlannerSettings: {name} must be a finite number, got {value!r}")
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
        """(c,) bool: the hand touches the object; run once, on the at most ``max_checked``
        candidates that passed the first pass. Default: none."""
        return np.zeros(len(poses), dtype=bool)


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
    scores = grasp_scores(candidates.poses, candidates.quality, normal, settings.tie_weight, settings.max_angle)

    def passes(chunk: np.ndarray) -> np.ndarray:
        poses, widths = candidates.poses[chunk], openings[chunk]
        ok = ~table_collisions(hand, poses, widths, table_point, normal, settings.table_margin)
        ok[ok] = ~geometry.cheap_collisions(hand, poses[ok], widths[ok], proposal.points)
        return ok

    order = first_passing(rank(scores), passes, settings.max_checked)
    if order.size:
        order = order[~geometry.exact_collisions(hand, candidates.poses[order], openings[order])]
    if settings.max_grasps is not None:
        order = order[: settings.max_grasps]
    return grasps_from(candidates, openings, scores, order)
