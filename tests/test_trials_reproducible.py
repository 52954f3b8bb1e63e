"""Same params and seed → the same trial outcomes: across runs and across worker counts
(the Ray backend gives the local backend's rows: tests/test_workers_ray.py)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from dsq.config import load_params
from dsq.objects.primitives import Primitive, primitive_dsq
from dsq.shape.surface import dsq_mesh
from dsq.trials.grasp_stage import GraspSettings, run_jobs, trial_jobs
from dsq.trials.trial_objects import TrialObject
from dsq.workers import Backend
from tests.conftest import ROOT

#: What a trial decides (timings excluded: they are the machine's).
OUTCOME = ("trial_id", "seed", "success", "failure_stage", "candidates", "observed_points")


def test_outcomes_do_not_depend_on_the_run_or_the_worker_count(tmp_path: Path) -> None:
    params = load_params(ROOT / "profiles" / "tiny.yaml")
    part = primitive_dsq(Primitive("box", {"sx": 0.045, "sy": 0.05, "sz": 0.08}))
    box = TrialObject("box", "box", "thesis", [part], dsq_mesh(part, 8), "box-i0", np.array([0.045, 0.05, 0.08]),
                      mass=0.25)
    outcomes = []
    for run, workers in enumerate((1, 2)):  # two runs, each its own processes
        folder = tmp_path / str(run)
        folder.mkdir()
        params["grasp"]["workers"] = workers
        jobs = trial_jobs([box], ["gt", "hull"], 2, 11, folder)
        rows = run_jobs(jobs, GraspSettings.from_params(params), Backend.from_params(params), tmp_path / "no-models")
        outcomes.append([{k: r[k] for k in OUTCOME} for r in rows])
    assert len(outcomes[0]) == 4
    assert outcomes[1] == outcomes[0]
