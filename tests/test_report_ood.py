"""REPORT.md's out-of-distribution part (dsq/report/ood.py): the ablation's differences and the
summary's comparison come from the metrics as given."""

from __future__ import annotations

from dsq.methods import table_methods
from dsq.report.ood import LEVERS, ablation_table, ood_section, ood_summary


def _metrics() -> dict:
    iou = {t: {m: 0.5 + 0.01 * i for i, m in enumerate(table_methods(t))}
           for t in ("free_pose", "tabletop", "primitives", "objects")}
    ev = {t: {"iou_mean": v} for t, v in iou.items()}
    ev["tabletop"]["vs_best_naive"] = {"method": "dsqnet_vis", "best_naive": "hull", "iou": 0.55, "best_naive_iou": 0.6,
                                       "difference": -0.05, "ci95": [-0.09, -0.01], "meshes": 40, "of_ceiling": 0.7,
                                       "ceiling_iou": 0.786}
    return ev


def test_the_ablation_gives_each_levers_difference_where_it_applies() -> None:
    ev = _metrics()
    table = ablation_table(ev)
    lines = table.splitlines()
    assert len(lines) == 2 + len(LEVERS)
    table_row = next(line for line in lines if line.startswith("| the table as evidence"))
    without, with_ = (ev["tabletop"]["iou_mean"][m] for m in ("dsqnet_vis_no_table", "dsqnet_vis"))
    assert f"{without:.3f} → {with_:.3f} ({with_ - without:+.3f})" in table_row
    assert table_row.count("–") == 3  # no table in free pose, Table 4.1, Table 4.2


def test_the_summary_says_what_the_interval_says() -> None:
    ev = _metrics()
    text = ood_summary(ev)
    assert text.startswith("- **Objects no one here made.** On a table: ") and text.endswith(".\n")
    assert "**0.550** against 0.600" in text and "[-0.090, -0.010]" in text and "70% of the carved-hull ceiling" in text
    assert ood_summary({"free_pose": {"iou_mean": {}}}) == ""
    rows = [{"class": "all", "count": 3, **{f"{m}_iou_mean": 0.5 for m in table_methods("tabletop")},
             "dsqnet_vis_of_ceiling": 0.7}]
    section = ood_section({"tabletop": rows}, ev)
    assert "so it is below it" in section and "| **all** | 3 |" in section
    assert ood_section({}, ev) == ""
