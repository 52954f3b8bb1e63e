"""Stage ``clear_table``'s part of REPORT.md, from ``reports/clear_table/metrics.json`` alone:
per layout, each method's grasp success and percent cleared with their Wilson 95 % intervals
and failure stages, and the paired tests of the headline method against each other method
(McNemar's exact test on the first grasp, the exact sign test on the objects cleared per
scene). Every sentence is computed from the numbers it states (:func:`cleared_sentence`).
"""

from __future__ import annotations

from typing import Any

from dsq.methods import label

__all__ = ["cleared_sentence", "clear_table_section"]

#: Significance level of the paired tests.
ALPHA = 0.05


def _rate(k: int, n: int, rate: float | None, interval: list[float | None]) -> str:
    """``k/n = r % [low, high]`` (a dash when there was nothing to count)."""
    if rate is None or not n:
        return f"{k}/{n} —"
    low, high = interval
    return f"{k}/{n} = {100 * rate:.1f} % [{100 * (low or 0.0):.0f}, {100 * (high or 0.0):.0f}]"


def _scenes(n: int) -> str:
    return f"{n} scene" if n == 1 else f"{n} scenes"


def _failures(counts: dict[str, int]) -> str:
    return ", ".join(f"{stage.replace('_', ' ')} {n}" for stage, n in counts.items()) or "—"


def _paired(c: dict[str, Any] | None) -> str:
    """One comparison's cell: the first-grasp counts and McNemar p, the scenes each method
    cleared more of and the sign test's p."""
    if c is None:
        return "—"
    f, k = c["first_grasp"], c["cleared"]
    return (f"first grasp {f['only_method']}:{f['only_other']} (p = {f['p']:.3g}); cleared more "
            f"{k['method_more']}:{k['other_more']}, {k['ties']} tied (p = {k['p']:.3g})")


def cleared_sentence(ours: str, other: str, c: dict[str, Any], alpha: float = ALPHA) -> str:
    """One sentence on the sign test of ``ours`` against ``other`` over the shared scenes (a
    value of ``metrics.json``'s ``comparisons``), that follows from its counts and ``p``."""
    k = c["cleared"]
    counts = (f"of {_scenes(c['scenes'])} shared, {label(ours)} cleared more objects in {k['method_more']} and "
              f"{label(other)} in {k['other_more']} ({k['ties']} tied; sign test p = {k['p']:.3g})")
    if k["p"] < alpha:
        verdict = "clears more than" if k["method_more"] > k["other_more"] else "clears less than"
        return f"{label(ours)} {verdict} {label(other)}: {counts}."
    return f"No significant difference between {label(ours)} and {label(other)} at p < {alpha:g}: {counts}."


def _layout_table(layout: str, rows: dict[str, dict[str, Any]], methods: list[str], ours: str,
                  comparisons: dict[str, dict[str, Any]]) -> str:
    shown = [m for m in methods if m in rows]
    scenes = max((rows[m]["scenes"] for m in shown), default=0)
    lines = [f"### {layout.capitalize()} ({_scenes(scenes)})", "",
             f"| method | grasp success [95 % CI] | per round | cleared [95 % CI] | failure stages | "
             f"paired with {label(ours)} |",
             "|---|---|---|---|---|---|"]
    for m in shown:
        r = rows[m]
        name = f"**{label(m)}**" if m == ours else label(m)
        per_round = (f"{r['successes']}/{r['rounds']} = {100 * r['success_rate_rounds']:.1f} %"
                     if r.get("success_rate_rounds") is not None else "—")
        lines.append(f"| {name} | {_rate(r['successes'], r['grasps'], r['success_rate'], r['success_wilson_95'])} | "
                     f"{per_round} | {_rate(r['cleared'], r['objects'], r['cleared_rate'], r['cleared_wilson_95'])} | "
                     f"{_failures(r['failures'])} | {'' if m == ours else _paired(comparisons.get(m))} |")
    sentences = " ".join(cleared_sentence(ours, other, comparisons[other])
                         for other in ("hull", "obb") if other in comparisons)
    return "\n".join(lines) + (f"\n\n{sentences}" if sentences else "")


def clear_table_section(metrics: dict[str, Any]) -> str:
    """The REPORT.md section of stage ``clear_table`` from its ``metrics.json``."""
    s, ours = metrics["settings"], metrics["headline_method"]
    methods = list(s["methods"])  # the params' order (metrics.json sorts its keys)
    tables = "\n\n".join(_layout_table(layout, metrics["layouts"][layout], methods, ours,
                                       metrics["comparisons"].get(layout, {}))
                         for layout in s["layouts"] if layout in metrics["layouts"])
    pool = " and ".join({"thesis": "the Table 4.3 objects", "household": "the household meshes"}.get(x, x)
                        for x in s["sets"])
    return f"""## Clear the table (VGN's protocol)

Scenes of {s['objects']} objects drawn from {pool}, packed (standing side by side) or piled
(dropped into a box that is then taken away). Each method clears every scene round by round:
one depth image from the fixed camera, its best reachable grasp, whatever lands in the bin
taken out, until the table is clear, {s['max_failures']} failed grasps in a row, a round without a
grasp or {s['max_rounds']} rounds (docs/clear_table.md). Grasp success = successes / grasps tried: as in
VGN's `clutter_removal.py`, a round that finds no grasp ends the scene and is no grasp tried,
one whose grasps are all unreachable is a failed grasp; "per round" counts the round without
a grasp as a failure too (successes / rounds), the stricter figure. Cleared = objects in the
bin / objects on the table at the start. Both rates with Wilson 95 % intervals (the cleared
one takes objects as independent: a rough band). The
methods meet the same scenes, so **{label(ours)}** is paired with each other method: McNemar's
exact test on the first grasp, and the exact sign test on the objects cleared per scene (the
headline test: it covers the whole loop, and a scene is the independent unit). A cell
`b:c` counts the scenes where only {label(ours)} (b) or only the other (c) succeeded or cleared
more.

{tables}

{metrics['records']} scene runs ({metrics['rounds']} rounds) in {metrics['seconds']:.0f} s, measured on
{metrics['hardware']}, {metrics['workers']} worker process(es) running at once; every scene and method
is logged as MCAP under `data/clear_table/logs/`, every round is a row of
`reports/clear_table/rounds.parquet`.
"""
