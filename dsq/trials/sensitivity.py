"""The grasp stage's physics sensitivity table: the Table 4.3 trials rerun with one contact
constant changed at a time (``grasp.sensitivity``).

The sourced constants (:mod:`dsq.sim.physics`: finger μ 0.5, a pad patch of radius 8 mm, so a
torsional coefficient of (2/3)·μ·r = 2.7 mm, at the hand's continuous 70 N) stay the
trials' defaults; the sweep only measures how far the outcomes hinge on them. Each setting
changes one value, the finger pads' sliding friction or their patch radius, and reruns the
first ``trials_per_object`` placements of every Table 4.3 object with the chosen methods.
A setting's trials meet the same placements as the main table's, so each is compared with
the defaults pairwise (McNemar's exact test, :mod:`dsq.trials.trial_stats`).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Sequence

from dsq.atomic import path_inside
from dsq.params_schema import ParamError
from dsq.sim.physics import FINGER_PAD_RADIUS, SLIDING_FRICTION, TrialPhysics, torsional_friction
from dsq.trials.trial_stats import paired_comparison, wilson_interval

__all__ = [
    "SENSITIVITY_COLUMNS",
    "SensitivitySettings",
    "sensitivity_jobs",
    "summarise_sensitivity",
]

#: The columns of ``sensitivity.csv``.
SENSITIVITY_COLUMNS: tuple[str, ...] = (
    "setting", "finger_friction", "pad_radius_mm", "finger_torsion_mm", "set", "method", "successes", "trials",
    "rate", "wilson_low", "wilson_high", "default_successes", "only_this", "only_default", "p",
)


def _numbers(value: Any, key: str, low: float, high: float) -> tuple[float, ...]:
    if not isinstance(value, list) or not all(
            isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and low < v <= high
            for v in value):
        raise ParamError(f"params: '{key}' must be a list of numbers in ({low:g}, {high:g}], got {value!r}")
    return tuple(float(v) for v in value)


@dataclass(frozen=True)
class SensitivitySettings:
    """``methods`` rerun on the first ``trials_per_object`` placements of each Table 4.3
    object, once per value of ``finger_friction`` (sliding μ of the pads) and once per
    ``pad_radius_mm`` (their contact patch, which sets the torsional friction), the other
    constants at their sourced defaults. No trials (0, the default): no table."""

    methods: tuple[str, ...] = ()
    trials_per_object: int = 0
    finger_friction: tuple[float, ...] = ()
    pad_radius_mm: tuple[float, ...] = ()

    @classmethod
    def from_params(cls, params: Mapping[str, Any], trial_methods: Sequence[str]) -> "SensitivitySettings":
        """The optional ``grasp.sensitivity`` mapping of ``params``; :class:`ParamError` (one
        line, naming the key) for a bad entry. ``trial_methods``: the stage's methods, which
        every method here must be one of."""
        section = (params.get("grasp") or {}).get("sensitivity")
        if section is None:
            return cls()
        known = {f.name for f in dataclasses.fields(cls)}
        if not isinstance(section, dict) or not set(section) <= known:
            raise ParamError(f"params: 'grasp.sensitivity' must be a mapping of {', '.join(sorted(known))}, "
                             f"got {section!r}")
        methods = section.get("methods", [])
        if not isinstance(methods, list) or not all(m in trial_methods for m in methods):
            raise ParamError(f"params: 'grasp.sensitivity.methods' must be a list of grasp.methods "
                             f"({', '.join(trial_methods)}), got {methods!r}")
        trials = section.get("trials_per_object", 0)
        if isinstance(trials, bool) or not isinstance(trials, int) or not 0 <= trials <= 10_000:
            raise ParamError(f"params: 'grasp.sensitivity.trials_per_object' must be an integer in [0, 10000], "
                             f"got {trials!r}")
        return cls(tuple(methods), trials,
                   _numbers(section.get("finger_friction", []), "grasp.sensitivity.finger_friction", 0.0, 2.0),
                   _numbers(section.get("pad_radius_mm", []), "grasp.sensitivity.pad_radius_mm", 0.0, 20.0))

    def physics(self) -> dict[str, TrialPhysics]:
        """Setting name → its :class:`TrialPhysics`, one changed constant each (values equal to
        the defaults are skipped: the main table is that setting)."""
        out: dict[str, TrialPhysics] = {}
        for mu in self.finger_friction:
            if mu != SLIDING_FRICTION:
                out[f"finger mu {mu:g}"] = TrialPhysics(finger_friction=mu)
        for radius in self.pad_radius_mm:
            if radius / 1000.0 != FINGER_PAD_RADIUS:
                out[f"pad radius {radius:g} mm"] = TrialPhysics(pad_radius=radius / 1000.0)
        return out

    @property
    def active(self) -> bool:
        """Whether the sweep runs any trial."""
        return bool(self.methods and self.trials_per_object and self.physics())


def _tag(setting: str) -> str:
    """A setting's name as a plain trial-id prefix ("finger mu 0.8" → "finger-mu-0.8")."""
    return setting.replace(" ", "-")


def _trial_index(trial_id: str) -> int:
    """The trial index k of a main-table id ``<set>-<object>-<method>-<k:03d>``."""
    return int(trial_id.rsplit("-", 1)[1])


def _swept(set_name: str, method: str, trial_id: str, sweep: SensitivitySettings) -> bool:
    """Whether the main-table trial ``trial_id`` (of ``set_name`` and ``method``) is rerun."""
    return set_name == "thesis" and method in sweep.methods and _trial_index(trial_id) < sweep.trials_per_object


def sensitivity_jobs(main_jobs: Sequence[Any], sweep: SensitivitySettings, log_dir: Path) -> list[Any]:
    """The sweep's trial jobs: each main-table job (:class:`dsq.trials.grasp_stage.TrialJob`)
    of the Table 4.3 set whose method is swept and whose trial index is below
    ``sweep.trials_per_object``, once per setting, with that setting's physics, trial id
    ``<setting>-<main id>`` and its own log in ``log_dir``."""
    chosen = [j for j in main_jobs if _swept(j.obj.set, j.method, j.trial_id, sweep)]
    jobs = []
    for setting, physics in sweep.physics().items():
        for job in chosen:
            trial_id = f"{_tag(setting)}-{job.trial_id}"
            log = path_inside(log_dir, f"{trial_id}.mcap", "trial log")
            # The sweep measures MuJoCo's outcomes under other constants: no Bullet replay.
            jobs.append(dataclasses.replace(job, trial_id=trial_id, log_path=str(log), physics=physics, replay=False))
    return jobs


def summarise_sensitivity(main_rows: Sequence[dict[str, Any]], sweep_rows: Sequence[dict[str, Any]],
                          sweep: SensitivitySettings) -> list[dict[str, Any]]:
    """Rows of ``sensitivity.csv`` (:data:`SENSITIVITY_COLUMNS`): per setting (the defaults
    first, then each changed constant) and method, the successes with their Wilson 95 %
    interval and, against the defaults on the same placements, the discordant counts and
    McNemar's exact p. ``main_rows`` and ``sweep_rows``: trial rows of the main table and of
    :func:`sensitivity_jobs` (their ids carry the setting's prefix)."""
    settings = {"defaults": TrialPhysics(), **sweep.physics()}
    out = []
    for setting, physics in settings.items():
        prefix = _tag(setting) + "-"
        for method in sweep.methods:
            if setting == "defaults":
                rows = [r for r in main_rows if r["method"] == method and _swept(r["set"], method, r["trial_id"], sweep)]
            else:
                rows = [r for r in sweep_rows if r["method"] == method and r["trial_id"].startswith(prefix)]
            if not rows:
                continue
            placements = {(r["set"], r["object"], r["seed"]) for r in rows}
            default = [{**r, "method": "default"} for r in main_rows if r["method"] == method
                       and (r["set"], r["object"], r["seed"]) in placements]
            cmp = paired_comparison([*({**r, "method": "this"} for r in rows), *default], "this", "default")
            k = sum(bool(r["success"]) for r in rows)
            low, high = wilson_interval(k, len(rows))
            out.append({
                "setting": setting, "finger_friction": physics.finger_friction,
                "pad_radius_mm": round(1000.0 * physics.pad_radius, 3),
                "finger_torsion_mm": round(1000.0 * torsional_friction(physics.finger_friction, physics.pad_radius), 3),
                "set": "thesis", "method": method, "successes": k, "trials": len(rows), "rate": k / len(rows),
                "wilson_low": low, "wilson_high": high,
                "default_successes": sum(bool(r["success"]) for r in default),
                "only_this": cmp.only_method, "only_default": cmp.only_other, "p": cmp.p,
            })
    return out
