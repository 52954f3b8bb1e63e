"""Stage ``clear_table``: the clear-the-table benchmark (VGN's protocol, docs/clear_table.md)
on the params' ``clear_table`` section, its figures and its files.

:func:`measure` runs every scene with every method (:func:`dsq.clutter.runner.run_benchmark`)
and computes the figures (:mod:`dsq.clutter.stats`); :func:`metrics_of` turns them into the
stage's metrics. ``benchmarks/clear_table.py`` calls the same two functions, so the
benchmark and the stage are one computation.

Files (:func:`run_clear_table_stage`):

- ``metrics.json`` (``out_dir``): per layout and method the grasp success with its Wilson
  95 % interval, the percent cleared, the failure stages; per layout the paired tests of
  :data:`dsq.clutter.stats.HEADLINE_METHOD` against every other method; the settings, the
  wall time, the hardware and the package versions.
- ``summary.csv`` (``out_dir``): the same per (layout, method), one flat row each
  (:func:`summary_columns`).
- ``rounds.parquet`` (``out_dir``): one row per round (:data:`ROUND_SCHEMA`).
- ``log_dir``: one MCAP per scene and method (:func:`dsq.clutter.runner.log_name`).

Every file is written whole or not at all (:mod:`dsq.atomic`), into a results folder or a
folder this stage owns.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Sequence

import pyarrow as pa

from dsq import params_schema
from dsq.clutter.runner import BenchmarkSettings, log_name, run_benchmark
from dsq.clutter.stats import HEADLINE_METHOD, compare, summarise
from dsq.methods import METHODS

__all__ = [
    "ROUND_SCHEMA",
    "Measurement",
    "measure",
    "metrics_of",
    "round_rows",
    "run_clear_table_stage",
    "summary_columns",
    "summary_rows",
]

_SUMMARY_HEAD: tuple[str, ...] = (
    "layout", "method", "scenes", "grasps", "successes", "success_rate", "success_low", "success_high",
    "rounds", "success_rate_rounds",
    "objects", "cleared", "cleared_rate", "cleared_low", "cleared_high", "cleared_scene_mean",
    "stopped_cleared", "stopped_failures", "stopped_no_grasp", "stopped_rounds",
)


def summary_columns() -> tuple[str, ...]:
    """The columns of ``summary.csv``, one row per (layout, method): rates in [0, 1] (nan when
    there was nothing to count), ``*_low`` / ``*_high`` the Wilson 95 % bounds, ``stopped_*``
    the scenes whose loop ended that way, one count per failure stage
    (:data:`dsq.trials.trial.FAILURE_STAGES`, imported here and not at the top: the trials'
    module pulls in the simulator, and bad params are refused before that)."""
    from dsq.trials.trial import FAILURE_STAGES

    return (*_SUMMARY_HEAD, *FAILURE_STAGES, "wall_s_median")

#: ``rounds.parquet``: one row per round of every (scene, method): the scene (``layout``,
#: ``scene`` index, its ``seed``, ``objects`` on the table at its start, why its loop
#: ``stopped``), the round (``planned`` and ``grasped`` object, ``success``,
#: ``failure_stage``, objects ``cleared`` and ``lost`` after it, the ranking's length
#: ``candidates``, objects ``perceived``, wall seconds, simulated time at its end) and the
#: scene's MCAP ``log``. A scene with no object left on the table at its start has no round.
ROUND_SCHEMA = pa.schema([
    ("layout", pa.string()), ("scene", pa.int64()), ("seed", pa.int64()), ("method", pa.string()),
    ("objects", pa.list_(pa.string())), ("stopped", pa.string()), ("round", pa.int64()),
    ("planned", pa.string()), ("grasped", pa.string()), ("success", pa.bool_()), ("failure_stage", pa.string()),
    ("cleared", pa.list_(pa.string())), ("lost", pa.list_(pa.string())), ("candidates", pa.int64()),
    ("perceived", pa.int64()), ("estimate_s", pa.float64()), ("plan_s", pa.float64()), ("wall_s", pa.float64()),
    ("sim_time", pa.float64()), ("log", pa.string()),
])


@dataclass(frozen=True)
class Measurement:
    """One run of the benchmark: the ``records``
    (:meth:`dsq.clutter.rounds.SceneRecord.to_json`, in (layout, scene, method) order), their
    ``summary`` (:func:`dsq.clutter.stats.summarise` rows), the paired ``comparisons``
    (:func:`dsq.clutter.stats.compare` rows; none without the headline method) and the
    ``wall_s`` of the run."""

    records: list[dict[str, Any]]
    summary: list[dict[str, Any]]
    comparisons: list[dict[str, Any]]
    wall_s: float


def measure(settings: BenchmarkSettings, progress: bool = False) -> Measurement:
    """Every scene of ``settings`` cleared by every method, and the figures."""
    began = time.perf_counter()
    records = run_benchmark(settings, progress)
    wall = time.perf_counter() - began
    comparisons = compare(records) if HEADLINE_METHOD in settings.methods else []
    return Measurement(records, summarise(records), comparisons, wall)


def _finite(value: Any) -> Any:
    """``value`` with every NaN float replaced by None (JSON has no NaN; DVC reads it strictly)."""
    if isinstance(value, float):
        return None if math.isnan(value) else value
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_finite(v) for v in value]
    return value


def metrics_of(measurement: Measurement, settings: BenchmarkSettings, run: Mapping[str, Any]) -> dict[str, Any]:
    """The stage's metrics: ``layouts`` → layout → method → its summary row (without the
    layout and method); ``comparisons`` → layout → other method → the paired tests of
    ``headline_method`` against it; the ``settings`` (:meth:`BenchmarkSettings.record`, the
    models' folder), the counts, the benchmark's ``wall_s`` and ``run`` (the stage's
    :func:`dsq.environment.run_record`: seconds, workers, hardware, versions, profile)."""
    layouts: dict[str, dict[str, Any]] = {}
    for row in measurement.summary:
        layouts.setdefault(row["layout"], {})[row["method"]] = {k: v for k, v in row.items()
                                                                if k not in ("layout", "method")}
    comparisons: dict[str, dict[str, Any]] = {}
    for c in measurement.comparisons:
        comparisons.setdefault(c["layout"], {})[c["other"]] = {k: v for k, v in c.items()
                                                               if k not in ("layout", "method", "other")}
    return _finite({
        "layouts": layouts, "comparisons": comparisons, "headline_method": HEADLINE_METHOD,
        "settings": {**settings.record(), "models": settings.models_dir},
        "scenes": len({(r["layout"], r["index"]) for r in measurement.records}),
        "records": len(measurement.records), "rounds": sum(len(r["rounds"]) for r in measurement.records),
        "wall_s": measurement.wall_s, **run,
    })


def summary_rows(summary: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """``summary.csv``'s rows (:func:`summary_columns`) of :func:`dsq.clutter.stats.summarise` rows."""
    from dsq.trials.trial import FAILURE_STAGES

    rows = []
    for s in summary:
        rows.append({
            "layout": s["layout"], "method": s["method"], "scenes": s["scenes"], "grasps": s["grasps"],
            "successes": s["successes"], "success_rate": s["success_rate"],
            "success_low": s["success_wilson_95"][0], "success_high": s["success_wilson_95"][1],
            "rounds": s["rounds"], "success_rate_rounds": s["success_rate_rounds"],
            "objects": s["objects"], "cleared": s["cleared"], "cleared_rate": s["cleared_rate"],
            "cleared_low": s["cleared_wilson_95"][0], "cleared_high": s["cleared_wilson_95"][1],
            "cleared_scene_mean": s["cleared_scene_mean"],
            **{f"stopped_{k}": s["stopped"].get(k, 0) for k in ("cleared", "failures", "no_grasp", "rounds")},
            **{stage: s["failures"].get(stage, 0) for stage in FAILURE_STAGES},
            "wall_s_median": s["wall_s_median"],
        })
    return rows


def round_rows(records: Sequence[dict[str, Any]], log_dir: str | Path | None) -> list[dict[str, Any]]:
    """``rounds.parquet``'s rows (:data:`ROUND_SCHEMA`) of the scene records; ``log`` is the
    scene's MCAP under ``log_dir`` (None: no logs, no path)."""
    rows = []
    for r in records:
        log = None if log_dir is None else str(Path(log_dir) / log_name(r["layout"], r["index"], r["method"]))
        scene = {"layout": r["layout"], "scene": r["index"], "seed": r["seed"], "method": r["method"],
                 "objects": list(r["objects"]), "stopped": r["stopped"]}
        for x in r["rounds"]:
            rows.append({**scene, **{k: x[k] for k in ROUND_SCHEMA.names if k in x}, "log": log})
    return rows


def _needs_networks(methods: Sequence[str]) -> bool:
    return any("networks" in METHODS[m].needs for m in methods)


def run_clear_table_stage(params: dict[str, Any], models_dir: Path, out_dir: Path, log_dir: Path,
                          progress: bool = False) -> dict[str, Any]:
    """Run stage ``clear_table``: write ``out_dir``/{metrics.json, summary.csv,
    rounds.parquet} and one MCAP per scene and method into ``log_dir`` (module docstring);
    returns the metrics. Bad params, an output folder it may not write or a missing model
    file stop it with one line before any work."""
    import pyarrow.parquet as pq

    from dsq.atomic import (
        atomic_dir,
        atomic_file,
        check_output_dir,
        claim_results_dir,
        open_results_dir,
        write_json,
    )
    from dsq.environment import run_record
    from dsq.nets.model_file import check_model_files
    from dsq.tables import write_csv

    settings = BenchmarkSettings.from_params(params, models_dir)
    claim_results_dir(out_dir)  # a user's folder is refused before any work
    check_output_dir(log_dir, "clear_table")
    if _needs_networks(settings.methods):
        check_model_files(models_dir)
    started = time.perf_counter()
    open_results_dir(out_dir)
    with atomic_dir(log_dir, "clear_table") as logs:
        measurement = measure(dataclasses.replace(settings, log_dir=str(logs)), progress)
    with atomic_file(out_dir / "rounds.parquet") as tmp:
        table = pa.Table.from_pylist(round_rows(measurement.records, log_dir), schema=ROUND_SCHEMA)
        pq.write_table(table, tmp, compression="zstd")
    write_csv(summary_rows(measurement.summary), out_dir / "summary.csv", columns=summary_columns())
    metrics = metrics_of(measurement, settings,
                         run_record(started, settings.workers, params_schema.profile_of(params)))
    write_json(metrics, out_dir / "metrics.json")
    return metrics
