"""The clear-the-table benchmark's figures: per layout and method, the grasp success rate and
the percent cleared with Wilson 95 % intervals, the failure stages, and paired tests of the
headline method against every other over the same scenes.

- **Grasp success rate** = successes / grasps tried, pooled over the layout's scenes; a
  round whose grasps were all unreachable counts as a failed grasp, a round that found no
  grasp ends the scene and is no grasp tried (VGN's ``clutter_removal.py``). Wilson interval
  (:func:`dsq.trials.trial_stats.wilson_interval`). ``success_rate_rounds`` = successes /
  rounds counts that last round as a failure too: the stricter figure, beside it.
- **Percent cleared** = objects that ended in the bin / objects on the table at the start,
  pooled over the scenes; its Wilson interval treats objects as independent, which they are
  not within a scene (read it as a rough band); the per-scene mean is given beside it, and
  how often each object was left on the table (not in the bin at the end: never grasped,
  or lost off the table).
- **Paired tests** (the methods meet the same scenes: the same objects, the same settled
  layout, the same first image):
  ``first_grasp``: McNemar's exact test (:func:`dsq.trials.trial_stats.mcnemar_exact`) on the
  first round's outcome, the one grasp of a scene that both methods try on the same state;
  ``cleared``: the exact two-sided sign test on the per-scene count of objects cleared
  (scenes where one cleared more than the other; ties dropped), the same binomial
  formula with b and c the scenes each method won. The second is the benchmark's headline
  test: it covers the whole loop, and a scene is the unit that is independent.
"""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np

from dsq.trials.trial_stats import mcnemar_exact, wilson_interval

__all__ = ["HEADLINE_METHOD", "compare", "summarise"]

#: The method the others are compared with (the project's, the issue's "sdsfn").
HEADLINE_METHOD = "dsqnet_vis"


def summarise(records: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """One row per (layout, method) of :meth:`dsq.clutter.rounds.SceneRecord.to_json` records,
    in the order they first appear (module docstring)."""
    from dsq.clutter.rounds import STOP_REASONS
    from dsq.trials.trial import FAILURE_STAGES

    rows = []
    keys = list(dict.fromkeys((r["layout"], r["method"]) for r in records))
    for layout, method in keys:
        mine = [r for r in records if r["layout"] == layout and r["method"] == method]
        grasps = sum(r["grasps"] for r in mine)
        rounds = sum(len(r["rounds"]) for r in mine)
        successes = sum(r["successes"] for r in mine)
        objects = sum(len(r["objects"]) for r in mine)
        cleared = sum(r["cleared"] for r in mine)
        stages = [x["failure_stage"] for r in mine for x in r["rounds"] if x["failure_stage"]]
        left: dict[str, int] = {}
        for r in mine:
            gone = [name for x in r["rounds"] for name in x.get("cleared", [])]
            for name in r["objects"]:
                if name in gone:
                    gone.remove(name)
                else:
                    left[name] = left.get(name, 0) + 1
        low, high = wilson_interval(successes, grasps)
        c_low, c_high = wilson_interval(cleared, objects)
        rows.append({
            "layout": layout, "method": method, "scenes": len(mine), "grasps": grasps, "successes": successes,
            "success_rate": successes / grasps if grasps else float("nan"), "success_wilson_95": [low, high],
            "rounds": rounds, "success_rate_rounds": successes / rounds if rounds else float("nan"),
            "objects": objects, "cleared": cleared, "cleared_rate": cleared / objects if objects else float("nan"),
            "cleared_wilson_95": [c_low, c_high],
            "cleared_scene_mean": float(np.mean([r["cleared"] / max(1, len(r["objects"])) for r in mine])),
            "failures": {s: stages.count(s) for s in FAILURE_STAGES if s in stages},
            "stopped": {s: sum(r["stopped"] == s for r in mine) for s in STOP_REASONS},
            "left_on_table": dict(sorted(left.items(), key=lambda item: (-item[1], item[0]))),
            "wall_s_median": float(np.median([r["wall_s"] for r in mine])),
        })
    return rows


def compare(records: Sequence[dict[str, Any]], method: str = HEADLINE_METHOD) -> list[dict[str, Any]]:
    """Paired tests of ``method`` against every other method, per layout, over the scenes
    both cleared (module docstring)."""
    out = []
    layouts = list(dict.fromkeys(r["layout"] for r in records))
    for layout in layouts:
        here = [r for r in records if r["layout"] == layout]
        by = {(r["method"], r["index"]): r for r in here}
        others = [m for m in dict.fromkeys(r["method"] for r in here) if m != method]
        for other in others:
            shared = sorted(i for (m, i) in by if m == method and (other, i) in by)
            a = [by[(method, i)] for i in shared]
            b = [by[(other, i)] for i in shared]
            first_a = [bool(x["rounds"] and x["rounds"][0]["success"]) for x in a]
            first_b = [bool(x["rounds"] and x["rounds"][0]["success"]) for x in b]
            only_a = sum(p and not q for p, q in zip(first_a, first_b))
            only_b = sum(q and not p for p, q in zip(first_a, first_b))
            more_a = sum(x["cleared"] > y["cleared"] for x, y in zip(a, b))
            more_b = sum(y["cleared"] > x["cleared"] for x, y in zip(a, b))
            out.append({
                "layout": layout, "method": method, "other": other, "scenes": len(shared),
                "first_grasp": {"only_method": only_a, "only_other": only_b, "p": mcnemar_exact(only_a, only_b)},
                "cleared": {"method_more": more_a, "other_more": more_b, "ties": len(shared) - more_a - more_b,
                            "p": mcnemar_exact(more_a, more_b)},
            })
    return out
