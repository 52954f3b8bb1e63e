"""The method registry: every shape-estimation and grasp method by name, once.

A :class:`Method` says what a name means (its label and one-line summary), which tables it
is reported in and what it needs from the view (segmentation network, the viewpoint, the
table plane, the true shape). The code behind each name lives below the registry:

* ``kind == "estimate"``: an estimator giving a union of DSQs,
  :data:`dsq.estimate.methods.ESTIMATORS` (stage ``evaluate``, the out-of-distribution tables, the grasp
  trials, which plan on the DSQs with :func:`dsq.grasp.selection.plan_grasps`);
* ``kind == "points"``: a baseline that works on the observed points alone — a naive
  completion scored by IoU (:mod:`dsq.eval.external`) or a grasp planner
  (:data:`dsq.trials.trial.POINT_PLANNERS`);
* ``kind == "occupancy"``: a class-agnostic occupancy field rather than DSQs, scored by voxel
  IoU on the same grid rule (:mod:`dsq.completion`, the out-of-distribution tables);
* ``kind == "truth"``: what the truth gives: the true parts at the true pose (the trials'
  upper bound), the ceiling of a convex completion (:mod:`dsq.eval.ceiling`).

Adding a method is one entry here plus its estimator (or planner); evaluate, the trials, the
figures and REPORT.md read the names, labels and tables from here. Pure Python: the report
stage and the params schema import it without numpy or torch.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["HEADLINE", "METHODS", "Method", "OOD_TABLES", "TABLES", "TABLE_TITLES", "label", "table_methods"]

#: The tables methods are reported in: the thesis's Tables 4.1 and 4.2, the out-of-distribution
#: meshes (no one here made them) in free pose and resting on a table, and the pick-and-place
#: trials (Table 4.3).
TABLES: tuple[str, ...] = ("primitives", "objects", "free_pose", "tabletop", "trials")
#: The out-of-distribution tables (:mod:`dsq.eval.external`).
OOD_TABLES: tuple[str, ...] = ("free_pose", "tabletop")
TABLE_TITLES: dict[str, str] = {
    "primitives": "Table 4.1 — single primitives",
    "objects": "Table 4.2 — all twelve classes",
    "free_pose": "Out of distribution — free pose",
    "tabletop": "Out of distribution — on a table",
    "trials": "Table 4.3 — pick-and-place trials",
}
#: What a method may need besides the cloud.
NEEDS: tuple[str, ...] = ("networks", "segmentation", "viewpoint", "table", "truth", "completion")


@dataclass(frozen=True)
class Method:
    """One method: ``name`` (the key everywhere: params, predictions, trials, columns),
    ``label`` (figures and REPORT.md), ``summary`` (what it does with the cloud of one view),
    ``tables`` (where it is reported, in :data:`TABLES`), ``kind`` (``estimate``, ``points``,
    ``occupancy`` or ``truth``), ``needs`` (in :data:`NEEDS`) and ``diagnostic`` (reported beside the
    headline comparison, not in it)."""

    name: str
    label: str
    summary: str
    tables: tuple[str, ...]
    kind: str = "estimate"
    needs: tuple[str, ...] = ()
    diagnostic: bool = False

    def __post_init__(self) -> None:
        if self.kind not in ("estimate", "points", "occupancy", "truth"):
            raise ValueError(f"method {self.name}: unknown kind {self.kind!r}")
        unknown = [t for t in self.tables if t not in TABLES] + [n for n in self.needs if n not in NEEDS]
        if unknown:
            raise ValueError(f"method {self.name}: unknown tables or needs {unknown}")


_ALL = (
    Method("dsqnet", "DSQNet (seg. + SDSFN)", "segmentation network → SDSFN per part (thesis §3.1)",
           ("objects", "free_pose", "tabletop"), needs=("networks", "segmentation")),
    Method("icp", "multi-start ICP", "the same segmentation → multi-start ICP per part against a primitive library",
           ("objects",), needs=("networks", "segmentation", "viewpoint")),
    Method("dsqnet_vis", "DSQNet + visibility",
           "DSQNet's union → visibility-consistent refinement and bent-tube alternatives, all parts at once; "
           "resting on the table where it is known",
           ("objects", "free_pose", "tabletop", "trials"), needs=("networks", "segmentation", "viewpoint")),
    Method("dsqnet_vis_no_table", "DSQNet + visibility, table unused",
           "DSQNet + visibility with the table plane withheld (the table's share of the tabletop figure)",
           ("tabletop",), needs=("networks", "segmentation", "viewpoint"), diagnostic=True),
    Method("dsqnet_comp", "DSQNet + visibility + completion",
           "DSQNet + visibility with the completion network's filled and empty samples as one more term of the "
           "refinement (dsq/estimate/visibility.py)", ("objects", "free_pose", "tabletop"),
           needs=("networks", "segmentation", "viewpoint", "completion")),
    Method("sdsfn", "SDSFN", "the whole cloud as one primitive → SDSFN (no segmentation)",
           ("primitives", "free_pose", "tabletop"), needs=("networks",)),
    Method("optim", "optimisation", "the whole cloud → gradient-descent fit of one DSQ to the visible points",
           ("primitives",)),
    Method("sdsfn_refined", "SDSFN + refinement",
           "SDSFN's estimate → a few robust gradient steps on the visible points", ("primitives",),
           needs=("networks",)),
    Method("sdsfn_vis", "SDSFN + visibility",
           "SDSFN's estimate → visibility-consistent refinement, with a bent-tube alternative where the "
           "points cover an arc", ("primitives",), needs=("networks", "viewpoint")),
    Method("optim_vis", "optimisation + visibility",
           "gradient-descent fit with the free-space and silhouette terms added", ("primitives",),
           needs=("viewpoint",)),
    Method("seg_optim", "seg. + optimisation",
           "the same segmentation → one gradient-descent DSQ per segment", ("trials",),
           needs=("networks", "segmentation")),
    Method("gt", "ground truth", "the true parts at the settled pose (the upper bound)", ("trials",),
           kind="truth", needs=("truth",)),
    Method("completion", "completion network",
           "the class-agnostic completion network's occupancy around the view (dsq/completion), carved by the "
           "view's free space and cut at the table where it is known", ("free_pose", "tabletop"), kind="occupancy",
           needs=("completion", "viewpoint")),
    Method("ceiling", "ceiling (true hull, carved)",
           "the true mesh's convex hull carved by the view's free space (dsq/eval/ceiling.py): what a convex "
           "completion that knew the object's extent would reach", ("free_pose", "tabletop"), kind="truth",
           needs=("truth", "viewpoint")),
    Method("hull", "visible points' convex hull",
           "the convex hull of the observed points, extruded down to the table plane where it is known",
           ("free_pose", "tabletop", "trials"), kind="points"),
    Method("box", "visible points' oriented box", "the minimum-volume oriented bounding box of the observed points",
           ("free_pose",), kind="points"),
    Method("obb", "bounding box on the table",
           "the gravity-aligned bounding box of the observed points resting on the table, grasped across a face pair",
           ("tabletop", "trials"), kind="points", needs=("table",)),
    Method("raw", "raw points (diagnostic)", "antipodal pairs on the observed points alone (needs both contacts seen)",
           ("trials",), kind="points", needs=("viewpoint",), diagnostic=True),
)
#: Every method by name. The order is the tables' column order (each table takes its methods in
#: this order: Table 4.2 DSQNet, ICP, DSQNet + visibility, as the thesis prints them).
METHODS: dict[str, Method] = {m.name: m for m in _ALL}
#: The method the other methods of a table are compared with, pair by pair: in the trials,
#: McNemar's exact test of it against every other method (stage grasp, REPORT.md). The
#: evaluation's tables report fixed pairs instead (SDSFN against the optimisation, DSQNet
#: against ICP, each method with and without the visibility terms; dsq/eval/tables.py).
#: In the out-of-distribution tables the paired comparison is with the best naive completion
#: (a paired bootstrap interval, dsq/eval/tables.py).
HEADLINE: dict[str, str] = {"trials": "dsqnet_vis", "free_pose": "dsqnet_vis", "tabletop": "dsqnet_vis"}


def table_methods(table: str) -> tuple[str, ...]:
    """The names of the methods reported in ``table`` (one of :data:`TABLES`), registry order."""
    if table not in TABLES:
        raise ValueError(f"unknown table {table!r}; expected one of {', '.join(TABLES)}")
    return tuple(m.name for m in _ALL if table in m.tables)


def label(name: str) -> str:
    """The display label of method ``name``."""
    return METHODS[name].label
