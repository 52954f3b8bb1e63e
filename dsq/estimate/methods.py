"""The estimators of the registry's ``estimate`` methods (:data:`dsq.methods.METHODS`), and
the per-cloud context they run in.

Each estimator takes a :class:`CloudEstimates` (one partial cloud, its viewpoint, the
settings, the networks) and returns a union of DSQs in the cloud's frame. What several
methods use — the segmentation, the view's evidence (with and without the table), another
method's estimate (SDSFN under its refinements, DSQNet under ``dsqnet_vis``) — is a *step* of
the context, computed once and timed once; a method's time (:meth:`CloudEstimates.seconds`) is
its own plus that of every step it used, each counted once. Stage ``evaluate``, the external table and the grasp
trials all run the methods through here, so a name means the same computation everywhere.

Random draws: ``rng_for(seed, f"{stream}-{tag}", *key, …)``, with the stream (``evaluate``,
``grasp``) and the key (a sample id, or nothing) of the caller, so each caller's draws are
its own and the same whatever else runs.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any, Callable, Mapping, Sequence

import numpy as np
import torch

from dsq import params_schema
from dsq.config import validate
from dsq.data.resample import resample
from dsq.estimate.hypotheses import refine_with_hypotheses
from dsq.estimate.icp import icp_fit
from dsq.estimate.optimisation import fit_by_optimisation, refine
from dsq.estimate.table import TablePlane
from dsq.estimate.visibility import ViewEvidence, fit_with_visibility, view_evidence, with_completion
from dsq.seeding import rng_for
from dsq.shape.primitive import DSQ

__all__ = ["BATCHED", "CloudEstimates", "ESTIMATORS", "EstimateSettings", "ICPSettings", "OptimSettings",
           "RefineSettings", "VisibilitySettings", "estimate_batch"]


@dataclass(frozen=True)
class OptimSettings:
    """The gradient-descent fit: ``starts`` runs of ``iterations`` Adam steps at ``lr`` on
    ``points`` evenly resampled points."""

    starts: int
    iterations: int
    lr: float
    points: int


@dataclass(frozen=True)
class RefineSettings:
    """The robust refinement of SDSFN's estimate: ``steps`` Adam steps at ``lr``."""

    steps: int
    lr: float


@dataclass(frozen=True)
class VisibilitySettings:
    """The visibility-consistent refinement (``steps``, ``lr``) and fit
    (``optim_iterations``)."""

    steps: int
    lr: float
    optim_iterations: int


@dataclass(frozen=True)
class ICPSettings:
    """Multi-start ICP against the primitive library (:func:`dsq.estimate.icp.icp_fit`)."""

    values: int
    refine_top: int
    points: int
    template_points: int
    max_distance: float
    fitness_distance: float
    iterations: int


@dataclass(frozen=True)
class EstimateSettings:
    """The ``estimate`` section of the params (the same for evaluate and the trials) and the
    top-level ``seed``; ``upsample_noise`` (m) jitters the points a resampling duplicates."""

    upsample_noise: float
    optim: OptimSettings
    refine: RefineSettings
    visibility: VisibilitySettings
    icp: ICPSettings
    seed: int

    @classmethod
    def from_params(cls, params: Mapping[str, Any]) -> "EstimateSettings":
        """Validate the ``estimate`` fields of ``params`` and build the settings."""
        validate(dict(params), params_schema.ESTIMATE)
        return params_schema.build_settings(cls, params, "estimate", seed=params_schema.seed_of(params))


class CloudEstimates:
    """The methods' estimates of one partial cloud ``points`` (n, 3), seen from ``viewpoint``
    (3,) (None: unknown), resting on ``table`` (same frame; None: unknown), each computed once
    on demand (:meth:`estimate`).

    ``recogniser``: a :class:`dsq.estimate.recognition.Recogniser` (None for methods that
    need no network); ``completer``: a :class:`dsq.completion.completer.Completer` (None for
    methods that need no completion); ``stream`` and ``key`` name the random draws (module
    docstring)."""

    def __init__(self, points: np.ndarray, viewpoint: np.ndarray | None, settings: EstimateSettings,
                 recogniser: Any = None, stream: str = "estimate", key: Sequence[int | str] = (),
                 table: TablePlane | None = None, completer: Any = None) -> None:
        self.points = np.asarray(points, dtype=np.float64)
        self.viewpoint = None if viewpoint is None else np.asarray(viewpoint, dtype=np.float64)
        self.table = table
        self.settings, self.recogniser, self.stream, self.key = settings, recogniser, stream, tuple(key)
        self.completer = completer
        self._values: dict[str, Any] = {}
        self._own: dict[str, float] = {}
        self._uses: dict[str, set[str]] = {}
        self._running: list[str] = []
        self._nested: list[float] = []

    def rng(self, tag: str, *keys: int | str) -> np.random.Generator:
        """The generator of draw ``tag`` (and ``keys``) on this cloud."""
        return rng_for(self.settings.seed, f"{self.stream}-{tag}", *self.key, *keys)

    def resampled(self, points: np.ndarray, count: int, tag: str, *keys: int | str) -> np.ndarray:
        """``count`` evenly spread points (count, 3) float64 of ``points`` (voxel resampling)."""
        pts, _ = resample(points, count, self.rng(tag, *keys), self.settings.upsample_noise)
        return pts.astype(np.float64)

    def step(self, name: str, build: Callable[[], Any]) -> Any:
        """The value of step ``name``, built by ``build()`` the first time; the step that asks
        for it (if any) is charged its time (:meth:`seconds`)."""
        if self._running:
            self._uses[self._running[-1]].add(name)
        if name in self._values:
            return self._values[name]
        self._uses[name] = set()
        self._running.append(name)
        self._nested.append(0.0)
        start = time.perf_counter()
        try:
            value = build()
        finally:
            elapsed = time.perf_counter() - start
            inner = self._nested.pop()
            self._running.pop()
            if self._nested:
                self._nested[-1] += elapsed
        self._own[name] = elapsed - inner
        self._values[name] = value
        return value

    def seconds(self, name: str) -> float:
        """Seconds of step ``name``: its own time plus that of every step it used, once each."""
        seen, todo = set(), [name]
        while todo:
            step = todo.pop()
            if step not in seen:
                seen.add(step)
                todo.extend(self._uses.get(step, ()))
        return sum(self._own.get(s, 0.0) for s in seen)

    def labels(self) -> np.ndarray:
        """Part label (n,) of every point, from the segmentation network."""
        return self.step("segmentation", lambda: self.recogniser.segment(self.points))

    def evidence(self, table: bool = True) -> ViewEvidence:
        """The view's evidence (observed points, free space, silhouette, and the table where it
        is known; ``table=False``: without the table, step ``evidence_no_table``)."""
        if self.viewpoint is None:
            raise ValueError("this method needs the viewpoint the cloud was seen from")
        plane = self.table if table else None
        # Without a table both are the same evidence: one step, built once.
        name = "evidence" if plane is self.table else "evidence_no_table"
        return self.step(name, lambda: view_evidence(self.points, self.viewpoint, seed=self.settings.seed, table=plane))

    def completion(self) -> Any:
        """The completion network's occupancy field of the cloud (step ``completion``), seen from
        the viewpoint and resting on the table where it is known."""
        if self.viewpoint is None or self.completer is None:
            raise ValueError("this method needs the viewpoint and the completion network")
        return self.step("completion", lambda: self.completer.complete(self.points, self.viewpoint, self.table,
                                                                       self.settings.seed))

    def estimate(self, method: str) -> list[DSQ]:
        """The DSQs of ``method`` (an ``estimate`` method of the registry)."""
        if method not in ESTIMATORS:
            raise ValueError(f"no estimator for method {method!r}; expected one of {', '.join(ESTIMATORS)}")
        return self.step(method, lambda: ESTIMATORS[method](self))


# --------------------------------------------------------------------------- the estimators


def _sdsfn(c: CloudEstimates) -> list[DSQ]:
    with torch.no_grad():
        return c.recogniser.fit_parts(c.points, np.zeros(len(c.points), dtype=np.int64))


def _optim(c: CloudEstimates) -> list[DSQ]:
    return estimate_batch("optim", [c])[0]


def _sdsfn_refined(c: CloudEstimates) -> list[DSQ]:
    whole = c.estimate("sdsfn")
    pts = c.resampled(c.points, c.settings.optim.points, "optim")
    return [refine([pts], whole, c.settings.refine.steps, c.settings.refine.lr)[0].dsq]


def _sdsfn_vis(c: CloudEstimates) -> list[DSQ]:
    whole, evidence, vis = c.estimate("sdsfn"), c.evidence(), c.settings.visibility
    labels = np.zeros(len(c.points), dtype=np.int64)
    return refine_with_hypotheses(c.points, labels, whole, c.viewpoint, vis.steps, vis.lr, evidence=evidence)


def _optim_vis(c: CloudEstimates) -> list[DSQ]:
    o, evidence = c.settings.optim, c.evidence()
    return [fit_with_visibility(evidence, o.starts, c.settings.visibility.optim_iterations, o.lr)]


def _dsqnet(c: CloudEstimates) -> list[DSQ]:
    labels = c.labels()
    with torch.no_grad():
        return c.recogniser.fit_parts(c.points, labels)


def _dsqnet_vis(c: CloudEstimates) -> list[DSQ]:
    labels, parts, evidence, vis = c.labels(), c.estimate("dsqnet"), c.evidence(), c.settings.visibility
    return c.recogniser.refine(c.points, labels, parts, c.viewpoint, vis.steps, vis.lr, evidence=evidence)


def _dsqnet_vis_no_table(c: CloudEstimates) -> list[DSQ]:
    """``dsqnet_vis`` with the table left out of the evidence: what the table adds."""
    labels, parts, vis = c.labels(), c.estimate("dsqnet"), c.settings.visibility
    evidence = c.evidence(table=False)
    return c.recogniser.refine(c.points, labels, parts, c.viewpoint, vis.steps, vis.lr, evidence=evidence)


def _dsqnet_comp(c: CloudEstimates) -> list[DSQ]:
    """``dsqnet_vis`` with the completion term: the completion network's filled and empty
    samples join the view's evidence (:func:`dsq.estimate.visibility.with_completion`)."""
    labels, parts, vis = c.labels(), c.estimate("dsqnet"), c.settings.visibility
    evidence = c.step("evidence_completion",
                      lambda: with_completion(c.evidence(), c.completion(), seed=c.settings.seed))
    return c.recogniser.refine(c.points, labels, parts, c.viewpoint, vis.steps, vis.lr, evidence=evidence)


def _icp(c: CloudEstimates) -> list[DSQ]:
    labels, s = c.labels(), c.settings.icp
    view = None if c.viewpoint is None else c.points.mean(axis=0) - c.viewpoint
    fitted = []
    for part in np.unique(labels):  # one ICP search per segment
        pts = c.resampled(c.points[labels == part], s.points, "icp", int(part))
        fitted.append(icp_fit(pts, view, s.values, s.refine_top, s.template_points, s.max_distance,
                              s.fitness_distance, s.iterations, c.settings.seed).dsq)
    return fitted


def _seg_optim(c: CloudEstimates) -> list[DSQ]:
    labels, o = c.labels(), c.settings.optim
    clouds = [c.resampled(c.points[labels == p], o.points, "optim", int(p)) for p in np.unique(labels)]
    return [f.dsq for f in fit_by_optimisation(clouds, o.starts, o.iterations, o.lr)]


#: Method name → its estimator; :data:`dsq.methods.METHODS` has an entry for each.
ESTIMATORS: dict[str, Callable[[CloudEstimates], list[DSQ]]] = {
    "dsqnet": _dsqnet,
    "icp": _icp,
    "dsqnet_vis": _dsqnet_vis,
    "dsqnet_vis_no_table": _dsqnet_vis_no_table,
    "dsqnet_comp": _dsqnet_comp,
    "sdsfn": _sdsfn,
    "optim": _optim,
    "sdsfn_refined": _sdsfn_refined,
    "sdsfn_vis": _sdsfn_vis,
    "optim_vis": _optim_vis,
    "seg_optim": _seg_optim,
}
#: Methods whose estimator runs many clouds as one torch batch (:func:`estimate_batch`).
BATCHED: tuple[str, ...] = ("optim",)


def estimate_batch(method: str, clouds: Sequence[CloudEstimates]) -> list[list[DSQ]]:
    """The DSQs of a :data:`BATCHED` ``method`` for each of ``clouds``, as one batch: the
    gradient-descent fit of one DSQ to each whole cloud."""
    if method != "optim":
        raise ValueError(f"method {method!r} has no batched estimator; batched: {', '.join(BATCHED)}")
    if not clouds:
        return []
    o = clouds[0].settings.optim
    points = [c.resampled(c.points, o.points, "optim") for c in clouds]
    return [[f.dsq] for f in fit_by_optimisation(points, o.starts, o.iterations, o.lr)]
