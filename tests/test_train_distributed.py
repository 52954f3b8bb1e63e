"""Data-parallel training (dsq.train.distributed): two gloo processes give the weights of one
process with the same global batch, rank 0 alone writes, checkpoints resume at another world
size, and one process without torchrun runs the code path of before.

The two-process runs happen once (module fixture: one ``torch.multiprocessing`` spawn doing
every job in turn); the one-process references run in this process, which never creates a
process group.
"""

from __future__ import annotations

import dataclasses
import datetime
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any, Iterator
from unittest import mock

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
import torch
import torch.distributed as dist
import torch.multiprocessing as mp
import yaml

from dsq.config import ParamError
from dsq.data.schema import fixed_array, points_array
from dsq.nets.fit_loss import fit_loss
from dsq.nets.matching import matched_cross_entropy
from dsq.nets.model_file import load_payload, safe_load
from dsq.shape.primitive import DSQ
from dsq.shape.surface import sample_surface
from dsq.train import fitting
from dsq.train.datasets import FitData, TrainingInputError, epoch_sizes, load_fit
from dsq.train.distributed import (
    GlobalBatchNorm,
    Runtime,
    distributed_runtime,
    free_port,
    measure_steps_per_second,
    relaunch,
    set_env,
    torchrun_command,
)
from dsq.train.fitting import members, run_train_fit_stage, train_member
from dsq.train.segmentation import run_train_seg_stage
from dsq.train.settings import LauncherSettings, TrainFitSettings, TrainSegSettings

ROOT = Path(__file__).resolve().parents[1]
#: Float32 (the stage drivers): weights of one and of two processes agree within this.
ATOL = 1e-5
#: Float64 (the SDSFN member runs): the same computation, rounded otherwise, so these agree to
#: rounding, while float32 rounding differences can grow through Adam's first steps.
ATOL64 = 1e-9
EPOCHS = 4
#: 11 training samples in batches of 4: [4, 4, 3], so the last batch splits unevenly (2 + 1).
TRAIN, VAL, TEST = 11, 4, 4

FIT = {"widths": [8, 8], "k": 6, "embedding": 16, "head": [16], "epochs": EPOCHS, "samples_per_epoch": 0,
       "batch_size": 4, "lr": 1e-3, "weight_decay": 0.0, "z_weight": 0.1, "relative_loss": True, "balance": True,
       "networks": "one", "augment_scale": 0.1, "val_iou_resolution": 8, "device": "cpu"}
SEG = {"max_parts": 2, "widths": [8, 8], "k": 6, "embedding": 16, "head": [16, 8], "dropout": 0.2, "epochs": 2,
       "samples_per_epoch": 0, "batch_size": 4, "lr": 3e-3, "weight_decay": 1e-4, "augment_scale": 0.1,
       "augment_jitter": 0.001, "device": "cpu"}


def _params() -> dict[str, Any]:
    return {"seed": 3, "shard": {"seg_points": 48, "fit_points": 64, "upsample_noise": 0.0},
            "train_seg": dict(SEG), "train_fit": {**FIT, "epochs": 1, "lr": 1e-4}}


def _fit_settings() -> TrainFitSettings:
    """FIT (not the stage's shorter run) with seed 0: the SDSFN member runs."""
    return TrainFitSettings.from_params({**_params(), "seed": 0, "train_fit": dict(FIT)})


# --------------------------------------------------------------------------- tiny data


def _fit_rows(count: int, seed: int) -> dict[str, Any]:
    rng = np.random.default_rng(seed)
    shapes = [("cylinder", DSQ.from_named(label="cylinder", a1=0.02, a2=0.02, a3=0.05, e1=0.1, e2=1)),
              ("truncated_torus", DSQ.from_named(label="truncated_torus", a1=0.01, a2=0.01, a3=0.06, e1=0.1, e2=1, b=20)),
              ("box", DSQ.from_named(label="box", a1=0.03, a2=0.02, a3=0.04, e1=0.1, e2=0.1))]
    rows: dict[str, list] = {k: [] for k in ("points", "surface", "dsq", "primitive")}
    for i in range(count):
        label, dsq = shapes[i % len(shapes)]
        s, n = sample_surface(dsq, 300, rng)
        visible = s[n @ np.array([0.0, -1.0, 0.3]) > 0]
        rows["points"].append(visible[rng.choice(len(visible), 64)])
        rows["surface"].append(s[:128])
        rows["dsq"].append(json.dumps(dsq.to_json()))
        rows["primitive"].append(label)
    return rows


def _seg_rows(count: int, seed: int) -> dict[str, Any]:
    rng = np.random.default_rng(seed)
    points, labels = [], []
    for _ in range(count):
        lab = (rng.random(48) < 0.5).astype(np.uint8)
        centre = np.where(lab[:, None] == 1, [0.03, 0.0, 0.0], [-0.03, 0.0, 0.0])
        points.append(centre + rng.normal(0, 0.01, (48, 3)))
        labels.append(lab)
    return {"points": points, "labels": labels}


def _write_inputs(root: Path) -> None:
    """Seg and fit shards of every split and an objects table (its class matches no
    primitive, so no mesh is read)."""
    for i, (split, count) in enumerate((("train", TRAIN), ("val", VAL), ("test", TEST))):
        seg = _seg_rows(count, i)
        table = pa.table({"class": pa.array(["a", "b"] * (count // 2) + ["a"] * (count % 2)),
                          "points": points_array(np.stack(seg["points"])),
                          "labels": fixed_array(np.stack(seg["labels"]), pa.uint8())})
        (root / "shards/seg" / f"split={split}").mkdir(parents=True)
        pq.write_table(table, root / "shards/seg" / f"split={split}" / "shard-00000.parquet")
        fit = _fit_rows(count, 10 + i)
        table = pa.table({"object_id": pa.array(["obj"] * count), "primitive": pa.array(fit["primitive"]),
                          "points": points_array(np.stack(fit["points"])),
                          "surface": points_array(np.stack(fit["surface"])), "dsq": pa.array(fit["dsq"]),
                          "canonical_from_mesh": fixed_array(np.tile(np.eye(4).reshape(1, 16), (count, 1)),
                                                             pa.float64())})
        (root / "shards/fit" / f"split={split}").mkdir(parents=True)
        pq.write_table(table, root / "shards/fit" / f"split={split}" / "shard-00000.parquet")
    (root / "objects").mkdir()
    pq.write_table(pa.table({"object_id": ["obj"], "class": ["mug"], "mesh": ["none.obj"]}),
                   root / "objects" / "objects.parquet")


def _fit_data(root: Path, split: str) -> FitData:
    return load_fit(root / "shards/fit", split)


class _Interrupted(Exception):
    """Stands for a killed run: raised as the third epoch starts."""


def _double(data: FitData) -> FitData:
    return dataclasses.replace(data, **{f.name: getattr(data, f.name).double() for f in dataclasses.fields(data)
                                         if isinstance(getattr(data, f.name), torch.Tensor)})


def _train_fit_member(root: Path, checkpoint: Path, runtime: Runtime | None = None, stop_after: int | None = None
                      ) -> None:
    """train_fit's member "all" in float64 on the tiny shards for EPOCHS epochs, checkpointing;
    with ``stop_after``, the run is interrupted when that many epochs are done."""
    train, val = _double(_fit_data(root, "train")), _double(_fit_data(root, "val"))
    calls = []
    original, build = fitting.scale_augment, fitting.build_sdsfn
    per_epoch = len(epoch_sizes(TRAIN, FIT["batch_size"], True))

    def counting(*args: Any) -> Any:
        if stop_after is not None and len(calls) == stop_after * per_epoch:
            raise _Interrupted
        calls.append(1)
        return original(*args)

    torch.manual_seed(0)
    with (mock.patch.object(fitting, "scale_augment", counting),
          mock.patch.object(fitting, "build_sdsfn", lambda *a: build(*a).double())):
        try:
            train_member("all", members(FIT["networks"])["all"], _fit_settings(), train, val, torch.device("cpu"),
                         checkpoint, False, runtime)
        except _Interrupted:
            pass


# --------------------------------------------------------------------------- the two-process runs


def _outputs(root: Path, tag: str) -> dict[str, Path]:
    out = root / tag
    return {"dir": out, "seg_model": out / "models/seg.pt", "seg_reports": out / "reports", "seg_checkpoint": out / "ck/seg.pt",
            "fit_model": out / "models/fit.pt", "fit_reports": out / "reports", "fit_checkpoints": out / "ck/fit",
            "interrupted": out / "partial/interrupted.pt"}


def _stages(root: Path, tag: str) -> None:
    """Both stage drivers on the tiny shards, outputs under ``root/tag``."""
    o = _outputs(root, tag)
    run_train_seg_stage(_params(), root / "shards", o["seg_model"], o["seg_reports"], o["seg_checkpoint"], False)
    run_train_fit_stage(_params(), root / "shards", root / "objects", o["fit_model"], o["fit_reports"],
                        o["fit_checkpoints"], False, root)


def _rank(rank: int, world: int, port: int, root: Path) -> None:
    set_env(rank, world, port)
    # A short timeout, so that a failing rank does not leave the other waiting for an hour;
    # the drivers use this group and leave it to us.
    dist.init_process_group("gloo", rank=rank, world_size=world, timeout=datetime.timedelta(seconds=120))
    try:
        tag = f"world{world}/rank{rank}"
        with distributed_runtime("cpu") as runtime:
            torch.set_num_threads(1)
            _train_fit_member(root, _outputs(root, tag)["interrupted"], runtime, stop_after=2)
            _train_fit_member(root, root / "resume/from-world1.pt", runtime)  # a world-1 checkpoint, resumed
        _stages(root, tag)
    finally:
        dist.destroy_process_group()


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("distributed")
    _write_inputs(root)
    for rank in range(2):
        _outputs(root, f"world2/rank{rank}")["dir"].mkdir(parents=True)
    # One process: the references, and a checkpoint after 2 epochs for world 2 to resume.
    _train_fit_member(root, _outputs(root, "world1")["interrupted"], stop_after=2)
    (root / "resume").mkdir()
    shutil.copy(_outputs(root, "world1")["interrupted"], root / "resume/from-world1.pt")
    _train_fit_member(root, root / "world1/full.pt")
    _stages(root, "world1")
    assert not dist.is_initialized()
    mp.start_processes(_rank, args=(2, free_port(), root), nprocs=2, join=True, start_method="spawn")
    return root


def _states_close(a: dict[str, torch.Tensor], b: dict[str, torch.Tensor], atol: float = ATOL) -> None:
    assert a.keys() == b.keys()
    for key in a:
        if a[key].is_floating_point():
            torch.testing.assert_close(a[key], b[key], atol=atol, rtol=0.0, msg=key)
        else:
            assert torch.equal(a[key], b[key]), key


# --------------------------------------------------------------------------- tests


def test_two_processes_train_the_weights_of_one(runs: Path) -> None:
    one = safe_load(_outputs(runs, "world1")["interrupted"], "checkpoint")
    two = safe_load(_outputs(runs, "world2/rank0")["interrupted"], "checkpoint")
    assert one["epoch"] == two["epoch"] == 1  # two epochs of three steps, the last split 2 + 1
    assert one["model"]["head.0.weight"].dtype == torch.float64
    _states_close(one["model"], two["model"], ATOL64)
    for moments in zip(one["optimiser"]["state"].values(), two["optimiser"]["state"].values(), strict=True):
        _states_close(*moments, ATOL64)
    assert torch.equal(one["torch_rng"], two["torch_rng"])
    for a, b in zip(one["history"], two["history"], strict=True):
        assert a["train_loss"] == pytest.approx(b["train_loss"], rel=1e-12)
        assert a["val_iou"] == pytest.approx(b["val_iou"], rel=1e-6)


def test_stage_drivers_give_the_models_of_one_process(runs: Path) -> None:
    """train_seg has batch norm, dropout (0.2) and the Hungarian-matched loss; train_fit batch
    norm and the SDSFN loss."""
    one, two = _outputs(runs, "world1"), _outputs(runs, "world2/rank0")
    for kind, model in (("segmentation", "seg_model"), ("fitting", "fit_model")):
        a, b = load_payload(one[model], kind), load_payload(two[model], kind)
        assert a["config"] == b["config"]
        for member in a["states"]:
            _states_close(a["states"][member], b["states"][member])
    for name in ("seg", "fit"):
        m1 = json.loads((one["seg_reports"] / f"{name}_metrics.json").read_text())
        m2 = json.loads((two["seg_reports"] / f"{name}_metrics.json").read_text())
        assert m1.keys() == m2.keys() and m1["samples"] == m2["samples"] and m1["device"] == m2["device"] == "cpu"
    rows1 = (one["seg_reports"] / "seg_curves.csv").read_text().splitlines()
    rows2 = (two["seg_reports"] / "seg_curves.csv").read_text().splitlines()
    assert rows1[0] == rows2[0] and len(rows1) == len(rows2) == SEG["epochs"] + 1


def test_rank_0_alone_writes(runs: Path) -> None:
    assert list(_outputs(runs, "world2/rank1")["dir"].iterdir()) == []
    written = sorted(p.relative_to(runs / "world2/rank0").as_posix() for p in (runs / "world2/rank0").rglob("*")
                     if p.is_file())
    # The drivers open their results folders (marked) on rank 0 alone.
    assert written == ["ck/.dsq-output", "ck/fit/.dsq-output", "ck/fit/fit-all.pt", "ck/seg.pt", "models/.dsq-output",
                       "models/fit.pt", "models/seg.pt", "partial/interrupted.pt", "reports/.dsq-output",
                       "reports/fit_curves.csv", "reports/fit_metrics.json", "reports/seg_curves.csv",
                       "reports/seg_metrics.json"]


def test_resume_across_world_sizes(runs: Path) -> None:
    full = safe_load(runs / "world1/full.pt", "checkpoint")
    assert full["epoch"] == EPOCHS - 1
    # 2 epochs at world 1, then 2 more at world 2 (in the fixture)
    from_one = safe_load(runs / "resume/from-world1.pt", "checkpoint")
    # 2 epochs at world 2, then 2 more here at world 1
    checkpoint = runs / "resume/from-world2.pt"
    shutil.copy(_outputs(runs, "world2/rank0")["interrupted"], checkpoint)
    _train_fit_member(runs, checkpoint)
    from_two = safe_load(checkpoint, "checkpoint")
    for resumed in (from_one, from_two):
        assert resumed["epoch"] == EPOCHS - 1 and len(resumed["history"]) == EPOCHS
        _states_close(full["model"], resumed["model"], ATOL64)
        assert [r["train_loss"] for r in resumed["history"]] == pytest.approx([r["train_loss"] for r in full["history"]],
                                                                              rel=1e-12)


def test_one_process_without_torchrun_creates_no_process_group(monkeypatch: pytest.MonkeyPatch) -> None:
    for name in ("WORLD_SIZE", "RANK", "LOCAL_RANK"):
        monkeypatch.delenv(name, raising=False)
    net = torch.nn.Sequential(torch.nn.Linear(3, 4), torch.nn.BatchNorm1d(4), torch.nn.Dropout(0.5))
    batch = (torch.zeros(5, 3), torch.ones(5))
    with distributed_runtime("cpu") as runtime:
        assert not dist.is_initialized() and not runtime.parallel and runtime.is_main
        assert runtime.prepare(net) is net and type(net[1]) is torch.nn.BatchNorm1d and type(net[2]) is torch.nn.Dropout
        local = runtime.local(batch)
        assert all(a is b for a, b in zip(local, batch)) and runtime.current == (0, 5, 5)
        loss = (net[0](local[0]) ** 2).mean()
        runtime.backward(loss)
        assert runtime.loss_value(loss) == float(loss.detach())
        assert runtime.broadcast(lambda: 7) == 7
    assert not dist.is_initialized()


def test_losses_are_means_over_samples() -> None:
    """What makes DDP's average of slice gradients the global batch's: both losses, the
    Hungarian-matched one too, equal the count-weighted mean of their values on slices, and
    so do their gradients; here for an uneven split 3 + 2."""
    rng = np.random.default_rng(0)
    logits = torch.tensor(rng.normal(size=(5, 20, 3)), dtype=torch.float64, requires_grad=True)
    labels = torch.tensor(rng.integers(0, 3, (5, 20)))
    rows = _fit_rows(5, 1)
    dsqs = [DSQ.from_json(json.loads(t)) for t in rows["dsq"]]
    params = torch.tensor(np.stack([d.params for d in dsqs]) * 1.1, dtype=torch.float64, requires_grad=True)
    pose = torch.tensor(np.stack([d.pose for d in dsqs]), dtype=torch.float64)
    surface = torch.tensor(np.stack(rows["surface"]), dtype=torch.float64)
    z = pose[:, :3, 2].clone()
    z[:, 0] += 0.1

    def seg(s: slice) -> torch.Tensor:
        return matched_cross_entropy(logits[s], labels[s])

    def fit(s: slice) -> torch.Tensor:
        return fit_loss(params[s], pose[s], surface[s], z[s], 0.1, True)[0]

    for loss, leaf in ((seg, logits), (fit, params)):
        whole = loss(slice(0, 5))
        (g_whole,) = torch.autograd.grad(whole, leaf)
        parts = [loss(slice(0, 3)) * 3 / 5, loss(slice(3, 5)) * 2 / 5]
        (g_parts,) = torch.autograd.grad(sum(parts), leaf)
        assert float(sum(parts).detach()) == pytest.approx(float(whole.detach()), rel=1e-12)
        torch.testing.assert_close(g_parts, g_whole, rtol=1e-10, atol=1e-12)


def test_batch_sizes_must_suit_the_world_size() -> None:
    runtime = Runtime(rank=1, world_size=4)
    runtime.check_batches("train_fit", 8, [8, 8, 4])
    with pytest.raises(TrainingInputError, match=r"^train_fit.batch_size = 6 is not divisible by the world size 4"):
        runtime.check_batches("train_fit", 6, [6])
    with pytest.raises(TrainingInputError, match="a batch of 3 samples, fewer than the 4 training processes"):
        runtime.check_batches("train_seg", 8, [8, 3])
    assert epoch_sizes(11, 4) == [4, 4, 3] and epoch_sizes(9, 4) == [4, 4] and epoch_sizes(5, 4, count=30) == [4]
    assert epoch_sizes(5, 4, weighted=True, count=30) == [4] * 7 + [2]
    # rank 1 of 4 takes samples 3..4 of 10 (the first 10 % 4 ranks take one more)
    assert [t.tolist() for t in runtime.local((torch.arange(10),))] == [[3, 4, 5]] and runtime.current == (3, 3, 10)


def test_global_batch_norm_keeps_the_state_dict() -> None:
    net = torch.nn.Sequential(torch.nn.Linear(3, 4), torch.nn.Sequential(torch.nn.BatchNorm1d(4)))
    before = {k: v.clone() for k, v in net.state_dict().items()}
    weight = net[1][0].weight
    assert GlobalBatchNorm.convert(net) is net and type(net[1][0]) is GlobalBatchNorm and net[1][0].weight is weight
    assert net.state_dict().keys() == before.keys()
    x = torch.randn(6, 3)
    torch.testing.assert_close(net(x), torch.nn.functional.batch_norm(
        net[0](x), None, None, weight, net[1][0].bias, True))  # one process: plain batch norm


def test_launcher_switch(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("WORLD_SIZE", raising=False)
    params = _params()
    assert TrainFitSettings.from_params(params).launcher == LauncherSettings("single", 1)
    params["train_fit"]["launcher"] = {"kind": "mpi"}
    with pytest.raises(ParamError, match=r"'train_fit.launcher.kind' = 'mpi' is not one of \['single', 'torchrun'\]"):
        TrainFitSettings.from_params(params)
    params["train_fit"]["launcher"] = {"kind": "torchrun", "nprocs": 2}
    with pytest.raises(ParamError, match="unknown key 'train_fit.launcher.nprocs'"):
        TrainFitSettings.from_params(params)
    params["train_fit"]["launcher"] = {"kind": "torchrun", "nproc_per_node": 2.5}
    with pytest.raises(ParamError, match="'train_fit.launcher.nproc_per_node' must be an integer"):
        TrainFitSettings.from_params(params)
    params["train_fit"]["launcher"] = "torchrun"
    with pytest.raises(ParamError, match="missing key 'train_fit.launcher.kind'"):
        TrainFitSettings.from_params(params)
    params["train_fit"]["launcher"] = {"kind": "torchrun"}
    assert TrainFitSettings.from_params(params).launcher == LauncherSettings("torchrun", 1)
    params["train_fit"]["launcher"] = {"kind": "torchrun", "nproc_per_node": 3}
    calls = []
    monkeypatch.setattr(os, "execv", lambda path, args: calls.append(args))
    relaunch(TrainFitSettings.from_params(params).launcher, "train_fit", "stages.train_fit", ["--params", "p.yaml"])
    assert calls == [torchrun_command("stages.train_fit", ["--params", "p.yaml"], 3)]
    assert calls[0][1:] == ["-m", "torch.distributed.run", "--standalone", "--nnodes", "1", "--nproc_per_node", "3",
                            "-m", "stages.train_fit", "--params", "p.yaml"]
    monkeypatch.setenv("WORLD_SIZE", "3")  # already under torchrun: no second launch
    relaunch(TrainFitSettings.from_params(params).launcher, "train_fit", "stages.train_fit", [])
    params["train_seg"]["launcher"] = {"kind": "single", "nproc_per_node": 4}
    relaunch(TrainSegSettings.from_params(params).launcher, "train_seg", "stages.train_seg", [])
    assert len(calls) == 1


def test_dvc_style_launch_under_torchrun(runs: Path, tmp_path: Path) -> None:
    """``python -m stages.train_seg`` with ``launcher: {kind: torchrun, nproc_per_node: 2}``
    re-executes itself under torchrun; the model equals the one-process one."""
    params = _params()
    params["train_seg"]["launcher"] = {"kind": "torchrun", "nproc_per_node": 2}
    (tmp_path / "params.yaml").write_text(yaml.safe_dump(params))
    env = {k: v for k, v in os.environ.items() if k not in ("WORLD_SIZE", "RANK", "LOCAL_RANK")}
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), env.get("PYTHONPATH", "")])
    run = subprocess.run([sys.executable, "-m", "stages.train_seg", "--params", str(tmp_path / "params.yaml"),
                          "--shards", str(runs / "shards"), "--model", "out/seg.pt", "--reports", "out/reports",
                          "--checkpoints", "out/ck"], cwd=tmp_path, env=env, capture_output=True, text=True,
                         timeout=300)
    assert run.returncode == 0, run.stderr[-3000:]
    assert "torch.distributed.run --standalone --nnodes 1 --nproc_per_node 2 -m stages.train_seg" in run.stderr
    lines = run.stdout.strip().splitlines()
    assert "test_accuracy" in json.loads(lines[-1])  # printed once, by rank 0
    assert [line.split(":")[0] for line in lines[:-1]] == [f"train_seg epoch {e + 1}/2" for e in range(2)]
    one = load_payload(_outputs(runs, "world1")["seg_model"], "segmentation")
    _states_close(one["states"]["net"], load_payload(tmp_path / "out/seg.pt", "segmentation")["states"]["net"])


def test_measure_steps_per_second() -> None:
    """The timing that scaling benchmarks reuse runs at world size 2 (and refuses an uneven split)."""
    result = measure_steps_per_second(2, steps=2, batch_size=4, points=32, widths=(8,), k=4, embedding=8, head=(8,),
                                      warmup=1)
    assert result["world_size"] == 2 and result["seconds_per_step"] > 0
    assert result["samples_per_second"] == pytest.approx(4 / result["seconds_per_step"])
    with pytest.raises(ValueError, match="not divisible"):
        measure_steps_per_second(3, batch_size=4)


@pytest.fixture(autouse=True)
def _no_process_group_leaks() -> Iterator[None]:
    yield
    assert not dist.is_initialized()
