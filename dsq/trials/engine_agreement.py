"""The trials' second physics engine: each executed grasp replayed in Bullet, and how often the
two engines agree (docs/engine_agreement.md).

A trial that closed the hand on its object (it got past the approach) ends held through the
lift and the carry (success, or a release that missed the bin), ``slipped_on_lift`` or
``dropped_in_transit`` in MuJoCo. :func:`replay_trial` replays its executed grasp in Bullet
(:func:`dsq.sim.bullet_replay.replay_grasp`) from the settled pose, with the same pieces,
mass, friction and grip force and the trial's lift and carry, and gives Bullet's verdict on
the same scale. :func:`summarise_agreement` counts, per set and method, the trials where the
verdicts agree and lists those where they do not.
"""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np

from dsq.sim.collision import ObjectGeometry

__all__ = ["HELD", "VERDICTS", "mujoco_verdict", "replay_trial", "summarise_agreement"]

#: The verdict of a trial whose object stayed in the hand through the lift and the carry.
HELD = "held"
#: Every verdict, in the order a trial meets them.
VERDICTS: tuple[str, ...] = ("slipped_on_lift", "dropped_in_transit", HELD)


def mujoco_verdict(success: bool, failure_stage: str | None) -> str | None:
    """MuJoCo's verdict on a trial (one of :data:`VERDICTS`), None when the hand never closed
    on the object (``no_grasp``, ``unreachable``, ``collision_on_approach``)."""
    if success or failure_stage == "missed_bin":
        return HELD
    return failure_stage if failure_stage in VERDICTS else None


def replay_trial(geometry: ObjectGeometry, trial: Any, settled_pose: np.ndarray, chosen: dict[str, Any],
                 numerics: Any = None) -> str:
    """Bullet's verdict (one of :data:`VERDICTS`) on a trial's executed grasp.

    ``geometry``: the object's pieces (object frame); ``trial``: its
    :class:`dsq.trials.trial.TrialSettings` (scene, physics, lift); ``settled_pose`` (4, 4):
    where the object came to rest (world); ``chosen``: the trial's executed grasp, with its
    ``pose`` (4 × 4, world) and finger ``opening`` (m); ``numerics``: a
    :class:`dsq.sim.bullet_replay.ReplayNumerics` (None: the replay's defaults).
    """
    from dsq.sim.bullet_replay import ReplayNumerics, replay_grasp, trial_hand_path
    from dsq.trials.trial import carry_height

    pose = np.asarray(chosen["pose"], dtype=np.float64).reshape(4, 4)
    cfg = trial.scene
    path, durations = trial_hand_path(pose, trial.lift, carry_height(float(pose[2, 3]), cfg, trial), cfg.bin_center)
    outcome = replay_grasp(geometry, cfg.mass_of(geometry), settled_pose, pose, float(chosen["opening"]),
                           cfg.physics, cfg.table_top, path, durations,
                           numerics=ReplayNumerics() if numerics is None else numerics)
    return outcome.failure_stage or HELD


def summarise_agreement(rows: Sequence[dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """Per set and method, over the trial rows with both verdicts (``mujoco_verdict``,
    ``bullet_verdict``): ``replayed``, ``agree``, ``rate`` (agree / replayed), the verdict
    counts of each engine and the ``disagreements`` (trial id and both verdicts)."""
    out: dict[str, dict[str, Any]] = {}
    for r in rows:
        if r.get("bullet_verdict") is None or r.get("mujoco_verdict") is None:
            continue
        entry = out.setdefault(r["set"], {}).setdefault(r["method"], {
            "replayed": 0, "agree": 0, "rate": 0.0,
            "mujoco": dict.fromkeys(VERDICTS, 0), "bullet": dict.fromkeys(VERDICTS, 0), "disagreements": []})
        entry["replayed"] += 1
        entry["mujoco"][r["mujoco_verdict"]] += 1
        entry["bullet"][r["bullet_verdict"]] += 1
        if r["mujoco_verdict"] == r["bullet_verdict"]:
            entry["agree"] += 1
        else:
            entry["disagreements"].append(
                {"trial_id": r["trial_id"], "mujoco": r["mujoco_verdict"], "bullet": r["bullet_verdict"]})
    for methods in out.values():
        for entry in methods.values():
            entry["rate"] = entry["agree"] / entry["replayed"]
    return out
