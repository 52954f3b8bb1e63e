"""dsq.workers' ``ray`` backend (dsq/workers_ray.py) on a local Ray instance: the same trial
rows as the local backend (one local worker against two Ray workers), a killed worker's job
run again and counted once, initialisation once per Ray worker process, and a one-line error
naming the extra when Ray is missing.

The Ray tests are skipped only where the optional extra is not installed
(``pip install -e ".[cluster]"``; ``bash bootstrap.sh test``, which CI runs, installs it)."""

from __future__ import annotations

import os
import sys
from pathlib import Path

import numpy as np
import pytest

from dsq.errors import DsqError
from dsq.workers import Backend, WorkerBackendError, run_in_workers
from tests.conftest import ROOT

RAY = Backend("ray")
INSTALL = 'pip install -e ".[cluster]"'


@pytest.fixture(scope="module")
def local_ray():
    """A local Ray instance of 2 CPUs for this module; the backend uses it as it finds it."""
    ray = pytest.importorskip("ray", reason=f"the cluster extra (Ray) is not installed: {INSTALL}")
    # The workers import this module's job functions (and this checkout's dsq) by name.
    path = os.pathsep.join([str(ROOT), str(Path(__file__).parent), os.environ.get("PYTHONPATH", "")])
    ray.init(address="local", num_cpus=2, include_dashboard=False, logging_level="WARNING",
             runtime_env={"env_vars": {"PYTHONPATH": path}})
    yield ray
    ray.shutdown()


# --------------------------------------------------------------------------- job functions (run in Ray workers)


def _record_init(folder: str, threads: int) -> None:
    """Initializer: one file per process; a second call in one process fails (mode "x")."""
    import dsq

    with open(Path(folder) / f"init-{os.getpid()}", "x") as f:
        f.write(f"{threads} {dsq.__file__}")


def _dies_once(job: tuple[int, str]) -> tuple[int, int]:
    """Job ``i``: its id times ten; job 2 kills its worker process on its first run."""
    i, folder = job
    Path(folder, f"attempt-{i}-{os.getpid()}").touch()
    marker = Path(folder, "died")
    if i == 2 and not marker.exists():
        marker.touch()
        os._exit(1)  # the worker process dies mid-job, as on a lost node
    return i, 10 * i


# --------------------------------------------------------------------------- tests


def test_ray_gives_the_local_backends_trial_rows(local_ray, tmp_path: Path) -> None:
    """The same trial rows on one local worker as on two Ray workers."""
    from dsq.config import load_params
    from dsq.objects.primitives import Primitive, primitive_dsq
    from dsq.shape.surface import dsq_mesh
    from dsq.trials.grasp_stage import GraspSettings, run_jobs, trial_jobs
    from dsq.trials.trial_objects import TrialObject

    params = load_params(ROOT / "profiles" / "tiny.yaml")
    params["grasp"]["workers"] = 2
    part = primitive_dsq(Primitive("box", {"sx": 0.04, "sy": 0.06, "sz": 0.09}))
    box = TrialObject("box", "box", "thesis", [part], dsq_mesh(part, 8), "box-i0", np.array([0.04, 0.06, 0.09]),
                      mass=0.2)
    rows = {}
    for name in ("local", "ray"):
        # One local worker against two Ray workers: neither the backend nor the worker count
        # may change an outcome (same params and seed, same rows).
        run = {**params, "cluster": {"backend": name, "address": ""},
               "grasp": {**params["grasp"], "workers": 1 if name == "local" else 2}}
        (tmp_path / name).mkdir()
        jobs = trial_jobs([box], ["gt", "obb"], 2, 7, tmp_path / name)  # 4 trials, 2 placements: 2 tasks
        rows[name] = run_jobs(jobs, GraspSettings.from_params(run), Backend.from_params(run), tmp_path / "no-models")
        assert all(Path(r["log"]).is_file() for r in rows[name])
    keys = ("trial_id", "success", "failure_stage", "candidates", "observed_points", "seed")
    local, ray = ([{k: r[k] for k in keys} for r in rows[n]] for n in ("local", "ray"))
    assert len(local) == 4 and ray == local
    assert [r["trial_id"] for r in ray] == [j.trial_id for j in trial_jobs([box], ["gt", "obb"], 2, 7, tmp_path)]


def test_a_killed_workers_job_runs_again_and_counts_once(local_ray, tmp_path: Path) -> None:
    jobs = [(i, str(tmp_path)) for i in range(6)]
    results = run_in_workers(_dies_once, jobs, 2, _record_init, (str(tmp_path),), backend=RAY)
    assert results == [(i, 10 * i) for i in range(6)]  # every id once, in job order, each its own result
    assert (tmp_path / "died").exists()
    attempts = [p.name.split("-")[1] for p in tmp_path.glob("attempt-*")]
    assert sorted(attempts) == sorted(["0", "1", "2", "2", "3", "4", "5"])  # job 2 twice, the rest once
    # Every process that ran a job initialised once ("x" refuses a second time), with one
    # thread, importing this checkout's dsq.
    inits = {p.name: p.read_text().split(" ", 1) for p in tmp_path.glob("init-*")}
    ran = {p.name.rsplit("-", 1)[1] for p in tmp_path.glob("attempt-*")}
    assert {f"init-{pid}" for pid in ran} == set(inits)
    assert all(t == "1" and Path(f).is_relative_to(ROOT) for t, f in inits.values())


def test_ray_gives_the_local_backends_evaluation_rows(local_ray) -> None:
    """Stage evaluate's jobs (here the external table's, with the shipped weights): the same
    IoUs and primitives on either backend."""
    from dsq.config import load_params
    from dsq.eval.evaluation import EvaluateSettings, run_methods
    from dsq.eval.external import external_samples
    from dsq.render.settings import RenderSettings

    params = load_params(ROOT / "profiles" / "tiny.yaml")
    external = external_samples(params["seed"], 1, RenderSettings.from_params(params))[:2]  # 2 jobs
    rows = {}
    for name in ("local", "ray"):
        run = {**params, "cluster": {"backend": name, "address": ""}}
        rows[name] = [(r.sample_id, r.method, r.iou, r.primitives, repr(r.fit_loss_cm2))
                      for r in run_methods([], EvaluateSettings.from_params(run), Backend.from_params(run),
                                           ROOT / "dsq" / "weights", ROOT, "cpu", False, external)]
    assert len(rows["local"]) == 16 and rows["ray"] == rows["local"]


def _always_dies(job: tuple[int, str]) -> int:
    Path(job[1], f"attempt-{os.getpid()}").touch()
    os._exit(1)


def test_a_job_that_keeps_losing_its_worker_fails_in_one_line(local_ray, monkeypatch, tmp_path: Path) -> None:
    import dsq.workers_ray

    monkeypatch.setattr(dsq.workers_ray, "RETRIES", 1)
    with pytest.raises(WorkerBackendError, match=r"^ray: job 0 \(jobs\) lost its worker 2 times; last: \w+$"):
        run_in_workers(_always_dies, [(0, str(tmp_path))], 1, _no_init, (), backend=RAY)
    assert len(list(tmp_path.glob("attempt-*"))) == 2  # the first run and one retry


def test_a_failing_job_fails_the_run_with_its_own_error(local_ray) -> None:
    from dsq.config import ParamError

    with pytest.raises(ParamError, match="^bad job 3$"):  # a DsqError comes back as itself: one line
        run_in_workers(_raises_on_three, [1, 2, 3], 2, _no_init, (), backend=RAY)


def _no_init(threads: int) -> None:
    pass


def _raises_on_three(job: int) -> int:
    from dsq.config import ParamError

    if job == 3:
        raise ParamError(f"bad job {job}")
    return job


def test_without_ray_the_backend_is_one_line_naming_the_extra(monkeypatch, tmp_path: Path, capsys) -> None:
    import stages.grasp
    from dsq.config import load_params

    monkeypatch.setitem(sys.modules, "ray", None)  # `import ray` raises ImportError
    with pytest.raises(WorkerBackendError) as err:
        run_in_workers(abs, [-1], 1, _no_init, (), backend=RAY)
    assert isinstance(err.value, DsqError) and INSTALL in str(err.value) and "\n" not in str(err.value)
    # The stage refuses at start, before any work: one line, exit status 2.
    params = load_params(ROOT / "profiles" / "tiny.yaml")
    params["cluster"]["backend"] = "ray"
    params["grasp"]["methods"] = ["gt"]
    import yaml

    (tmp_path / "params.yaml").write_text(yaml.safe_dump(params))
    code = stages.grasp.main(["--params", str(tmp_path / "params.yaml"), "--models", str(tmp_path / "m"),
                              "--out", str(tmp_path / "out")])
    err_text = capsys.readouterr().err.strip()
    assert code == 2 and err_text.startswith("error: ") and INSTALL in err_text and "\n" not in err_text
    assert not (tmp_path / "out").exists()


def test_an_unknown_backend_is_refused() -> None:
    with pytest.raises(WorkerBackendError, match="unknown workers backend 'dask'"):
        run_in_workers(abs, [-1], 1, _no_init, (), backend=Backend("dask"))
