"""The grasp stage's part of REPORT.md: success per object and method with Wilson intervals,
the thesis's real-robot counts beside them, McNemar's exact test of the headline method
(:data:`dsq.methods.HEADLINE`) against every other method, the failure stages and the planning
times, one table per trial set. Labels and the headline method come from the registry.

Every sentence is computed from the numbers it states (:func:`comparison_sentence`).
"""

from __future__ import annotations

from typing import Any, Sequence

from dsq.methods import HEADLINE, METHODS

__all__ = ["comparison_sentence", "engine_table", "grasp_section", "sensitivity_table"]

#: Significance level of the paired comparisons.
ALPHA = 0.05
#: The trials' own method: the one every other is compared with.
OURS = HEADLINE["trials"]


def _label(method: str) -> str:
    return METHODS[method].label if method in METHODS else method


def comparison_sentence(cmp: dict[str, Any], alpha: float = ALPHA) -> str:
    """One sentence on ``cmp['method']`` against ``cmp['other']`` that follows from the paired
    counts and McNemar's ``p`` (a row of ``comparisons.csv``)."""
    ours = _label(cmp.get("method", OURS))
    other, b, c, p = _label(cmp["other"]), int(cmp["only_method"]), int(cmp["only_other"]), float(cmp["p"])
    counts = (f"of {int(cmp['pairs'])} shared placements, only {ours} succeeded on {b} and only {other} on {c} "
              f"(McNemar exact p = {p:.3g})")
    if p < alpha:
        verdict = f"{ours} is better than" if b > c else f"{ours} is worse than"
        return f"{verdict} {other}: {counts}."
    return f"No significant difference between {ours} and {other} at p < {alpha:g}: {counts}."


def _cell(r: dict[str, Any] | None) -> str:
    if r is None:
        return "—"
    return f"{int(r['successes'])}/{int(r['trials'])} ({float(r['wilson_low']):.2f}–{float(r['wilson_high']):.2f})"


def _instances(grasp: dict[str, Any], set_name: str, obj: str) -> str:
    """The instances' size range (mm) and mass of one object."""
    inst = [v for v in grasp.get("instances", {}).values() if v["set"] == set_name and v["object"] == obj]
    if not inst:
        return ""
    longest = [1000 * v["extents_m"][-1] for v in inst]
    mass = {v["mass_kg"] for v in inst}
    size = f"{min(longest):.0f}–{max(longest):.0f} mm long" if len(inst) > 1 else f"{longest[0]:.0f} mm long"
    weight = f", {1000 * next(iter(mass)):.0f} g" if len(mass) == 1 and None not in mass else ""
    return f"{len(inst)} × {size}{weight}"


def _set_table(grasp: dict[str, Any], set_name: str, rows: Sequence[dict[str, Any]], methods: Sequence[str],
               robot: dict[str, Any]) -> str:
    by_key = {(r["object"], r["method"]): r for r in rows}
    objects = list(dict.fromkeys(r["object"] for r in rows))
    real = robot.get("per_object", {}) if set_name == "thesis" else {}
    head = ["object", "instances"] + [_label(m) for m in methods] + (["thesis, real robot"] if real else [])
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for obj in objects:
        cells = [f"**{obj}**" if obj == "all" else obj.replace("_", " "),
                 "" if obj == "all" else _instances(grasp, set_name, obj)]
        cells += [_cell(by_key.get((obj, m))) for m in methods]
        if real:
            cells.append(f"{robot['successes']}/{robot['trials']}" if obj == "all" else
                         f"{real[obj]}/{robot['trials_per_object']}" if obj in real else "—")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _failure_table(failures: Sequence[dict[str, Any]]) -> str:
    stages = [k for k in failures[0] if k not in ("set", "method", "trials")] if failures else []
    lines = ["| set | method | trials | " + " | ".join(s.replace("_", " ") for s in stages) + " |",
             "|" + "---|" * (len(stages) + 3)]
    for f in failures:
        lines.append(f"| {f['set']} | {_label(f['method'])} | {int(f['trials'])} | "
                     + " | ".join(str(int(f[s])) for s in stages) + " |")
    return "\n".join(lines)


def _comparison_table(comparisons: Sequence[dict[str, Any]]) -> str:
    ours = _label(OURS)
    lines = [f"| set | {ours} vs | shared placements | only {ours} | only the other | McNemar exact p |",
             "|---|---|---|---|---|---|"]
    for c in comparisons:
        lines.append(f"| {c['set']} | {_label(c['other'])} | {int(c['pairs'])} | {int(c['only_method'])} | "
                     f"{int(c['only_other'])} | {float(c['p']):.3g} |")
    return "\n".join(lines)


def sensitivity_table(rows: Sequence[dict[str, Any]]) -> str:
    """The physics sweep (rows of ``sensitivity.csv``) as a Markdown table with a lead-in; ""
    when the sweep did not run."""
    if not rows:
        return ""
    lines = ["| setting | finger μ | pad radius (mm) | torsional coefficient (mm) | method | successes | "
             "defaults, same placements | only this | only the defaults | McNemar exact p |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['setting']} | {float(r['finger_friction']):g} | {float(r['pad_radius_mm']):g} | "
                     f"{float(r['finger_torsion_mm']):.2f} | {_label(r['method'])} | {_cell(r)} | "
                     f"{int(r['default_successes'])}/{int(r['trials'])} | {int(r['only_this'])} | "
                     f"{int(r['only_default'])} | {float(r['p']):.3g} |")
    return ("Physics sensitivity (a measurement, not the trials' settings: the table above keeps the sourced "
            "70 N, μ 0.5 and 8 mm pad patch). The first placements of every Table 4.3 object rerun with one "
            "finger constant changed at a time, compared with the defaults on the same placements:\n\n"
            + "\n".join(lines))


def engine_table(agreement: dict[str, dict[str, Any]]) -> str:
    """The MuJoCo / Bullet agreement (``metrics.json``'s ``engine_agreement``) as a Markdown
    table with a lead-in and the disagreeing trials; "" when nothing was replayed."""
    if not agreement:
        return ""
    lines = ["| set | method | replayed | agree | rate | MuJoCo held / slipped / dropped | "
             "Bullet held / slipped / dropped |", "|---|---|---|---|---|---|---|"]
    listed = []
    for set_name in sorted(agreement, key=lambda name: name != "thesis"):
        for method, e in agreement[set_name].items():
            counts = {k: " / ".join(str(int(e[k][v])) for v in ("held", "slipped_on_lift", "dropped_in_transit"))
                      for k in ("mujoco", "bullet")}
            lines.append(f"| {set_name} | {_label(method)} | {int(e['replayed'])} | {int(e['agree'])} | "
                         f"{float(e['rate']):.1%} | {counts['mujoco']} | {counts['bullet']} |")
            listed += [f"`{d['trial_id']}` (MuJoCo {d['mujoco'].replace('_', ' ')}, Bullet "
                       f"{d['bullet'].replace('_', ' ')})" for d in e["disagreements"]]
    shown = "; ".join(listed) if listed else "none"
    return ("Second physics engine: every trial that closed the hand on its object, its executed grasp "
            "replayed in Bullet (pybullet) from the settled pose with the same pieces, mass, friction, "
            "grip force, lift and carry (docs/engine_agreement.md). A verdict is held (through the lift "
            "and the carry), slipped on the lift, or dropped in transit:\n\n" + "\n".join(lines)
            + f"\n\nThe trials where the engines disagree: {shown}.")


def grasp_section(grasp: dict[str, Any], per_object: Sequence[dict[str, Any]], failures: Sequence[dict[str, Any]],
                  comparisons: Sequence[dict[str, Any]], thesis: dict[str, Any],
                  sensitivity: Sequence[dict[str, Any]] = ()) -> str:
    """The REPORT.md section of stage ``grasp`` from its metrics and CSV rows (``sensitivity``:
    the rows of ``sensitivity.csv``)."""
    methods = list(dict.fromkeys(r["method"] for r in per_object))  # the params' order
    robot = thesis.get("grasp") or {}
    parts = []
    sets = sorted(grasp["sets"], key=lambda name: name != "thesis")  # Table 4.3 first; metrics.json sorts keys
    for set_name in sets:
        headline = grasp["sets"][set_name]
        rows = [r for r in per_object if r["set"] == set_name]
        shown = [m for m in methods if m in headline]
        rates = ", ".join(f"{_label(m)} {headline[m]['success_rate']:.1%}" for m in shown)
        title = "Table 4.3 objects (YCB sizes and masses)" if set_name == "thesis" else \
            f"Meshes no one here made: set `{set_name}`"
        sentences = " ".join(comparison_sentence(c) for c in comparisons if c["set"] == set_name)
        parts.append(f"### {title}\n\nOverall: {rates}.\n\n{sentences}\n\n{_set_table(grasp, set_name, rows, shown, robot)}")
    real = (f"The thesis's real-robot result with the same method: **{robot['successes']}/{robot['trials']}** "
            f"({robot['successes'] / robot['trials']:.1%}) on the real objects.") if robot else ""
    timing = ["| set | method | median planning time (ms) | median trial wall time (s) |", "|---|---|---|---|"]
    for set_name in sets:
        for m, h in grasp["sets"][set_name].items():
            timing.append(f"| {set_name} | {_label(m)} | {h['plan_ms_median']:.0f} | {h['trial_wall_s_median']:.2f} |")
    body = "\n\n".join(parts)
    return f"""## Table 4.3 — simulated pick-and-place

Each Table 4.3 object is drawn at trial time, several distinct instances per object, at the
real (YCB) object's published size within ±3 % and with its mass (docs/trial_objects.md); the grip
force (70 N) and every friction coefficient have a source (docs/trials.md). A trial drops the
object at a random place and orientation on the table, lets it settle, takes one depth image, estimates
the shape, plans a grasp, and picks the object into the bin, releasing it where the estimate
says it hangs; success means it rests in the bin. All methods meet the same placements, so
they are compared pairwise (McNemar's exact test). The trials' own method is
**{_label(OURS)}** (`{OURS}`: {METHODS[OURS].summary}), the same estimator as the `{OURS}`
column of Table 4.2. {", ".join(f"`{m}` ({METHODS[m].summary})" for m in methods if m != OURS)}.
Successes / trials, with the Wilson 95 % interval. {grasp['trials']} trials in
{grasp['seconds']:.0f} s.
{real}

{body}

Paired comparisons of {_label(OURS)} with every other method:

{_comparison_table(comparisons)}

Failure stages (where the unsuccessful trials stopped):

{_failure_table(failures)}

{chr(10).join(timing)}

{engine_table(grasp.get("engine_agreement", {}))}

{sensitivity_table(sensitivity)}

Measured on {grasp['hardware']}, {grasp['workers']} worker process(es) running at once.

![success per object](figures/success.png)

One trial at the moment of the grasp (the first successful {_label(OURS)} trial of the mug, the
hammer or the padlock, else of any object):

![one trial](figures/trial.png)

Every trial is logged as MCAP under `reports/grasp/logs/` (observed cloud, estimated
primitives, candidate and chosen grasps, joint states, object pose, events, outcome).
"""
