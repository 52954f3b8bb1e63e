"""REPORT.md's out-of-distribution part: the free-pose and tabletop tables (per mesh, with the
ceiling of a convex completion and the fraction of it reached), the paired comparison with
the best naive completion, and the ablation of the levers one run measures.

Reads the summaries (``reports/eval/{free_pose,tabletop}.csv``) and the evaluation's metrics
only; method names and labels come from the registry."""

from __future__ import annotations

from typing import Any

from dsq.methods import HEADLINE, METHODS, OOD_TABLES, TABLE_TITLES, table_methods
from dsq.methods import label as _label

__all__ = ["LEVERS", "ablation_table", "ood_section", "ood_summary"]

#: The levers one evaluation measures, each as (lever, {table: (without, with)}): the same
#: samples scored with and without it. A table a lever does not apply to is left out.
LEVERS: tuple[tuple[str, dict[str, tuple[str, str]]], ...] = (
    ("segmentation into parts (SDSFN → DSQNet)",
     {"free_pose": ("sdsfn", "dsqnet"), "tabletop": ("sdsfn", "dsqnet")}),
    ("visibility-consistent refinement (→ + visibility)",
     {"free_pose": ("dsqnet", "dsqnet_vis"), "tabletop": ("dsqnet", "dsqnet_vis_no_table"),
      "primitives": ("sdsfn", "sdsfn_vis"), "objects": ("dsqnet", "dsqnet_vis")}),
    ("the table as evidence (DSQNet + visibility, table withheld → used)",
     {"tabletop": ("dsqnet_vis_no_table", "dsqnet_vis")}),
    ("a class-agnostic completion network (visible points' hull → completion)",
     {"free_pose": ("hull", "completion"), "tabletop": ("hull", "completion")}),
    ("the completion as a refinement term (DSQNet + visibility → + completion)",
     {"free_pose": ("dsqnet_vis", "dsqnet_comp"), "tabletop": ("dsqnet_vis", "dsqnet_comp"),
      "objects": ("dsqnet_vis", "dsqnet_comp")}),
)
_ABLATION_COLUMNS = ("free_pose", "tabletop", "primitives", "objects")


def _ood_table(rows: list[dict[str, Any]], table: str) -> str:
    methods = [m for m in table_methods(table) if m != "ceiling"]
    ours = HEADLINE[table]
    head = ["mesh", "samples", *(_label(m) for m in methods), "ceiling", f"{_label(ours)} / ceiling"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        name = "**all**" if r["class"] == "all" else f"`{r['class']}`"
        cells = [name, str(r["count"]), *(f"{r[f'{m}_iou_mean']:.3f}" for m in methods),
                 f"{r['ceiling_iou_mean']:.3f}", f"{r[f'{ours}_of_ceiling']:.2f}"]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _comparison_sentence(table: str, comparison: dict[str, Any]) -> str:
    if not comparison:
        return ""
    low, high = comparison["ci95"]
    verdict = ("above" if low > 0 else "below" if high < 0 else "not distinguishable from")
    name = _label(comparison["method"])
    return (f"{name[0].upper() + name[1:]} scores {comparison['iou']:.3f} against {comparison['best_naive_iou']:.3f} "
            f"for the best naive completion ({_label(comparison['best_naive'])}): {comparison['difference']:+.3f}, "
            f"paired 95 % bootstrap interval over the {comparison['meshes']} meshes [{low:+.3f}, {high:+.3f}], so it is "
            f"{verdict} it. It reaches {comparison['of_ceiling']:.0%} of the ceiling ({comparison['ceiling_iou']:.3f}).")


def ablation_table(ev: dict[str, Any]) -> str:
    """Each lever of :data:`LEVERS`: the mean IoU without → with it and the difference, per
    table (– where the lever does not apply)."""
    head = ["lever", *(TABLE_TITLES[t].split(" — ")[0] if t in ("primitives", "objects") else TABLE_TITLES[t]
                      for t in _ABLATION_COLUMNS)]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for lever, pairs in LEVERS:
        cells = [lever]
        for table in _ABLATION_COLUMNS:
            if table not in pairs or table not in ev:
                cells.append("–")
                continue
            without, with_ = (ev[table]["iou_mean"][m] for m in pairs[table])
            cells.append(f"{without:.3f} → {with_:.3f} ({with_ - without:+.3f})")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def ood_section(summaries: dict[str, list[dict[str, Any]]], ev: dict[str, Any]) -> str:
    """The Markdown of the out-of-distribution part (empty when neither table ran)."""
    if not any(summaries.get(t) for t in OOD_TABLES):
        return ""
    naive = ", ".join(sorted({_label(m) for t in OOD_TABLES for m in table_methods(t) if METHODS[m].kind == "points"}))
    parts = [f"""## Objects no one here made

Watertight meshes that pybullet ships (`dsq/eval/external.py`: its household and toy meshes and
`random_urdfs` of a fixed evaluation list; a multi-body mesh is the union of its bodies), each
scaled to 8–18 cm and seen in one noisy view of the project's camera, under two protocols.
**Free pose**: a seeded random 3-D orientation, one of the 16 render viewpoints, no table.
**Tabletop**: resting on a table in one of its stable poses, seen from the grasp trials' fixed
camera, the table plane known to every method. Naive completions ({naive}) use the visible points
(and, on the table, their projections onto it). The **ceiling** is the true mesh's convex hull
carved by the view's free space (`dsq/eval/ceiling.py`): what a convex completion that knew the
object's extent would reach. None of these meshes, nor any of `random_urdfs` 000–099, is used in
training."""]
    for table in OOD_TABLES:
        rows = summaries.get(table) or []
        if not rows:
            continue
        sentences = [_comparison_sentence(table, ev.get(table, {}).get(key, {}))
                     for key in ("vs_best_naive", "completion_vs_best_naive")]
        parts.append(f"### {TABLE_TITLES[table]}\n\n{_ood_table(rows, table)}\n\n" + " ".join(s for s in sentences if s))
    parts.append(f"""### Ablation: what each lever is worth

Mean IoU on the same samples without → with each lever (Table 4.1 and 4.2 are the
in-distribution cost; – where the lever does not apply: there is no table in those protocols).

{ablation_table(ev)}""")
    return "\n\n".join(parts)


def ood_summary(ev: dict[str, Any]) -> str:
    """The Summary bullet of the out-of-distribution tables (with its line break), or "" when
    they did not run."""
    clauses = []
    for table in OOD_TABLES:
        c = ev.get(table, {}).get("vs_best_naive", {})
        if c:
            low, high = c["ci95"]
            clauses.append(f"{TABLE_TITLES[table].split(' — ')[1]}: {_label(c['method'])} **{c['iou']:.3f}** against "
                           f"{c['best_naive_iou']:.3f} for {_label(c['best_naive'])} ({c['difference']:+.3f}, paired "
                           f"95 % interval [{low:+.3f}, {high:+.3f}]), {c['of_ceiling']:.0%} of the carved-hull ceiling")
    if not clauses:
        return ""
    text = "; ".join(clauses)
    return "- **Objects no one here made.** " + text[0].upper() + text[1:] + ".\n"
