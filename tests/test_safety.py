"""Hostile but fair use: model files that try to run code, outputs over the user's files,
a reader that closes stdout early, typos in params. Nothing may run, nothing of the user's
may be lost, and every refusal is one line."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
import trimesh

from dsq import cli
from dsq.cloud.io import write_cloud_ply
from dsq.config import load_params
from dsq.nets.model_file import FORMAT_VERSION, ModelError, load_payload, save_model
from dsq.nets.sdsfn import build_sdsfn
from dsq.nets.segmentation import build_segmentation_net
from dsq.train.fitting import members
from tests.conftest import ROOT, run_in


class _RunsAShellCommand:
    """Unpickling this object runs ``touch <marker>``: what a hostile model file would hide."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


def _one_line(stderr: str) -> bool:
    return stderr.startswith("error: ") and stderr.count("\n") == 1 and "Traceback" not in stderr


@pytest.fixture(scope="module")
def models(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Untrained but well-formed seg.pt and fit.pt of the tiny profile's networks."""
    params = load_params(ROOT / "profiles" / "tiny.yaml")
    folder = tmp_path_factory.mktemp("models")
    torch.manual_seed(0)
    seg_cfg = {**params["train_seg"], "input_points": params["shard"]["seg_points"],
               "upsample_noise": params["shard"]["upsample_noise"]}
    save_model(folder / "seg.pt", "segmentation", seg_cfg, {"net": build_segmentation_net(seg_cfg).state_dict()},
               {"test_accuracy": np.float64(0.5), "per_class": {np.str_("box"): np.float32(0.5)}})
    fit_cfg = {**params["train_fit"], "members": members(params["train_fit"]),
               "input_points": params["shard"]["fit_points"], "upsample_noise": params["shard"]["upsample_noise"]}
    states = {name: build_sdsfn(fit_cfg, spec["bending"]).state_dict() for name, spec in fit_cfg["members"].items()}
    save_model(folder / "fit.pt", "fitting", fit_cfg, states, {"test_iou_dsq_mean": np.float32(0.5)})
    return folder


@pytest.fixture(scope="module")
def cloud(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """One side of a 6 × 4 × 10 cm box, as a camera would see it."""
    box = trimesh.creation.box((0.06, 0.04, 0.10))
    points, _ = trimesh.sample.sample_surface_even(box, 1500, seed=0)
    path = tmp_path_factory.mktemp("cloud") / "box.ply"
    write_cloud_ply(path, points[points[:, 0] > 0.0] + [0.0, 0.0, 0.5])
    return path


def _copy_models(models: Path, to: Path) -> Path:
    to.mkdir()
    for name in ("seg.pt", "fit.pt"):
        (to / name).write_bytes((models / name).read_bytes())
    return to


def _recognise(args: list[str], cwd: Path = ROOT, **kwargs) -> subprocess.CompletedProcess:
    return run_in([sys.executable, "-m", "dsq", "recognise", *args], cwd, timeout=300, **kwargs)


# --------------------------------------------------------------------------- model files


def test_model_files_hold_only_tensors_and_plain_values(models: Path) -> None:
    payload = torch.load(models / "fit.pt", weights_only=True)  # raises if anything needs unpickling
    assert payload["format"] == FORMAT_VERSION
    assert type(payload["metrics"]["test_iou_dsq_mean"]) is float  # the NumPy scalar was converted
    per_class = torch.load(models / "seg.pt", weights_only=True)["metrics"]["per_class"]
    assert [type(k) for k in per_class] == [str] and type(per_class["box"]) is float


def test_save_model_refuses_what_weights_only_cannot_load(tmp_path: Path) -> None:
    with pytest.raises(TypeError, match="config.bad"):
        save_model(tmp_path / "m.pt", "fitting", {"bad": object()}, {"net": {}}, {})
    assert not (tmp_path / "m.pt").exists()


def test_the_same_weights_give_the_same_bytes_whatever_the_file_name(tmp_path: Path) -> None:
    # DVC hashes model files: a retrained, identical model must not look changed.
    torch.manual_seed(0)
    states = {"net": torch.nn.Linear(3, 2).state_dict()}
    save_model(tmp_path / "a.pt", "fitting", {"widths": [1]}, states, {"iou": 0.5})
    save_model(tmp_path / "other-name.pt", "fitting", {"widths": [1]}, states, {"iou": 0.5})
    assert (tmp_path / "a.pt").read_bytes() == (tmp_path / "other-name.pt").read_bytes()
    assert load_payload(tmp_path / "a.pt", "fitting")["metrics"] == {"iou": 0.5}


def test_a_model_file_that_runs_code_is_refused_and_nothing_runs(models: Path, cloud: Path, tmp_path: Path) -> None:
    hostile = _copy_models(models, tmp_path / "hostile")
    marker = tmp_path / "pwned"
    payload = torch.load(models / "seg.pt", weights_only=True)
    payload["config"]["extra"] = _RunsAShellCommand(marker)
    torch.save(payload, hostile / "seg.pt")

    run = _recognise([str(cloud), "--models", str(hostile), "--out", str(tmp_path / "o.json")])
    assert run.returncode == 2 and _one_line(run.stderr), run.stderr
    assert str(hostile / "seg.pt") in run.stderr and "could run code" in run.stderr
    assert not marker.exists() and not (tmp_path / "o.json").exists()
    # The grasp and evaluate stages read models through the same loader.
    with pytest.raises(ModelError, match="could run code"):
        load_payload(hostile / "seg.pt", "segmentation")
    assert not marker.exists()


def test_a_checkpoint_that_runs_code_is_refused(tmp_path: Path) -> None:
    from dsq.train.loop import LoopConfig, run_epochs

    marker, checkpoint = tmp_path / "pwned", tmp_path / "fit.pt"
    torch.save({"fingerprint": _RunsAShellCommand(marker)}, checkpoint)
    net = torch.nn.Linear(2, 1)
    optimiser = torch.optim.SGD(net.parameters(), lr=0.1)
    config = LoopConfig(1, "val", True, checkpoint, progress=False)
    with pytest.raises(ModelError, match="checkpoint.*delete it"):
        run_epochs(net, optimiser, None, lambda e: [], lambda b: 0.0, lambda: {"val": 0.0}, config)
    assert not marker.exists()


def test_checkpoints_resume_under_weights_only(tmp_path: Path) -> None:
    from dsq.train.loop import LoopConfig, run_epochs

    def train(epochs: int) -> list[dict]:
        torch.manual_seed(0)
        net = torch.nn.Linear(2, 1)
        optimiser = torch.optim.Adam(net.parameters(), lr=0.1)
        scheduler = torch.optim.lr_scheduler.CosineAnnealingLR(optimiser, T_max=3)
        x = torch.randn(8, 2)

        def step(_: int) -> float:
            loss = net(x).pow(2).mean()
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()
            return float(loss.detach())

        config = LoopConfig(epochs, "val", False, tmp_path / "ck.pt", identity={"a": 1}, progress=False)
        return run_epochs(net, optimiser, scheduler, lambda e: [0, 1], step,
                          lambda: {"val": np.float64(net(x).pow(2).mean().item())}, config).history

    first = train(2)
    resumed = train(3)  # picks up after epoch 2 from the checkpoint
    assert [r["epoch"] for r in resumed] == [1, 2, 3] and resumed[:2] == first


@pytest.mark.parametrize("damage", ["truncated", "garbage", "old_format", "wrong_kind", "wrong_shapes"])
def test_broken_model_files_get_one_line(models: Path, cloud: Path, tmp_path: Path, damage: str) -> None:
    broken = _copy_models(models, tmp_path / "broken")
    seg = broken / "seg.pt"
    payload = torch.load(seg, weights_only=True)
    if damage == "truncated":
        seg.write_bytes(seg.read_bytes()[: seg.stat().st_size // 2])
    elif damage == "garbage":
        seg.write_bytes(b"not a model\n" * 10)
    elif damage == "old_format":
        torch.save({**payload, "format": 1, "metrics": {"acc": np.float64(0.5)}}, seg)
    elif damage == "wrong_kind":
        torch.save({**payload, "kind": "fitting"}, seg)
    else:
        payload["states"]["net"] = {k: torch.zeros(1) for k in payload["states"]["net"]}
        torch.save(payload, seg)
    run = _recognise([str(cloud), "--models", str(broken)])
    assert run.returncode == 2 and _one_line(run.stderr), run.stderr
    assert str(seg) in run.stderr
    if damage == "old_format":
        assert "retrain" in run.stderr


def test_cuda_on_a_cpu_only_torch_is_one_line(models: Path, cloud: Path) -> None:
    if torch.cuda.is_available():
        pytest.skip("this machine has CUDA")
    run = _recognise([str(cloud), "--models", str(models), "--device", "cuda"])
    assert run.returncode == 2 and _one_line(run.stderr) and "cuda" in run.stderr, run.stderr


# --------------------------------------------------------------------------- outputs


def test_all_outputs_are_written_together(models: Path, cloud: Path, tmp_path: Path) -> None:
    out, mesh, png = tmp_path / "o.json", tmp_path / "m.stl", tmp_path / "p.png"
    run = _recognise([str(cloud), "--models", str(models), "--out", str(out), "--mesh", str(mesh), "--png", str(png)])
    assert run.returncode == 0, run.stderr
    assert out.is_file() and png.read_bytes()[:4] == b"\x89PNG"
    assert trimesh.load(mesh, file_type="stl").is_watertight  # the suffix's format, not PLY bytes
    assert not list(tmp_path.glob(".*.tmp"))


def test_a_failing_output_leaves_none_written(models: Path, cloud: Path, tmp_path: Path,
                                              monkeypatch: pytest.MonkeyPatch, capsys) -> None:
    import dsq.visualise

    def read_only_folder(*args, **kwargs) -> None:
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(dsq.visualise, "cloud_and_shapes_png", read_only_folder)
    out, mesh, png = tmp_path / "o.json", tmp_path / "m.ply", tmp_path / "p.png"
    status = cli.main(["recognise", str(cloud), "--models", str(models), "--out", str(out), "--mesh", str(mesh),
                       "--png", str(png)])
    err = capsys.readouterr().err
    assert status == 2 and _one_line(err) and "--png" in err and "nothing was written" in err
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("case", ["existing_folder", "missing_folder", "parent_is_a_file", "input_path",
                                  "mesh_suffix", "png_suffix"])
def test_bad_output_paths_are_refused_before_any_work(models: Path, cloud: Path, tmp_path: Path, case: str) -> None:
    (tmp_path / "afile").write_text("user data\n")
    own_cloud = tmp_path / "cloud.ply"
    own_cloud.write_bytes(cloud.read_bytes())
    option, target = {
        "existing_folder": ("--out", tmp_path),
        "missing_folder": ("--out", tmp_path / "nowhere" / "o.json"),
        "parent_is_a_file": ("--png", tmp_path / "afile" / "p.png"),
        "input_path": ("--mesh", own_cloud),
        "mesh_suffix": ("--mesh", tmp_path / "m.xyz"),
        "png_suffix": ("--png", tmp_path / "p.jpg"),
    }[case]
    before = own_cloud.read_bytes()
    run = _recognise([str(own_cloud), "--models", str(models), option, str(target)])
    assert run.returncode == 2 and _one_line(run.stderr) and option in run.stderr, run.stderr
    assert own_cloud.read_bytes() == before and (tmp_path / "afile").read_text() == "user data\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afile", "cloud.ply"]


def test_argument_errors_come_before_torch_is_imported(tmp_path: Path) -> None:
    run = run_in([sys.executable, "-X", "importtime", "-m", "dsq", "recognise", str(tmp_path / "missing.ply")], ROOT)
    assert run.returncode == 2 and "no such file" in run.stderr
    imported = {line.split("|")[-1].strip() for line in run.stderr.splitlines() if line.startswith("import time:")}
    assert "torch" not in imported and "open3d" not in imported


@pytest.mark.parametrize("command", ["recognise", "grasp"])
def test_a_reader_that_closes_stdout_early_is_not_an_error(models: Path, cloud: Path, tmp_path: Path,
                                                          command: str) -> None:
    out = tmp_path / "o.json"
    script = (f'"{sys.executable}" -m dsq {command} "{cloud}" --models "{models}" --out "{out}" | head -c 10 '
              '>/dev/null; exit ${PIPESTATUS[0]}')
    run = subprocess.run(["bash", "-c", script], cwd=ROOT, capture_output=True, text=True, timeout=300,
                         env={**os.environ, "PYTHONUNBUFFERED": "1"})
    assert run.returncode == 0, run.stderr
    assert "Traceback" not in run.stderr and "BrokenPipe" not in run.stderr
    assert out.read_text().strip().endswith("}")


# --------------------------------------------------------------------------- clouds


def test_a_collinear_cloud_is_refused(models: Path, tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    line = np.outer(rng.uniform(-0.1, 0.1, 800), [1.0, 0.5, 0.2]) + rng.normal(0, 2e-4, (800, 3))
    np.save(tmp_path / "line.npy", line)
    run = _recognise([str(tmp_path / "line.npy"), "--models", str(models)])
    assert run.returncode == 2 and _one_line(run.stderr) and "line" in run.stderr, run.stderr


def test_far_outliers_are_removed_and_counted(models: Path, cloud: Path, tmp_path: Path) -> None:
    from dsq.cloud.io import read_cloud

    points = read_cloud(cloud)
    rng = np.random.default_rng(1)
    outliers = rng.uniform(-4.0, 4.0, (len(points) // 4, 3))  # 20 % of the result
    np.save(tmp_path / "dirty.npy", np.concatenate([points, outliers]))
    run = _recognise([str(tmp_path / "dirty.npy"), "--models", str(models), "--out", str(tmp_path / "o.json")])
    assert run.returncode == 0, run.stderr
    assert f"removed {len(outliers)} of {len(points) + len(outliers)} points as outliers" in run.stderr
    kept = _recognise([str(tmp_path / "dirty.npy"), "--models", str(models), "--keep-outliers"])
    assert kept.returncode == 2 and _one_line(kept.stderr), kept.stderr
    assert "outlier" in kept.stderr and "millimetres" not in kept.stderr


# --------------------------------------------------------------------------- stages


def _stage(name: str, args: list[str], cwd: Path) -> subprocess.CompletedProcess:
    return run_in([sys.executable, "-m", f"stages.{name}", *args], cwd, timeout=120)


def test_a_stage_refuses_an_out_folder_with_user_files(tmp_path: Path) -> None:
    data = tmp_path / "data"
    (data / "models").mkdir(parents=True)
    (data / "models" / "seg.pt").write_bytes(b"the user's weights")
    (data / "notes.txt").write_text("keep me\n")
    run = _stage("synth", ["--params", str(ROOT / "profiles" / "tiny.yaml"), "--out", str(data)], tmp_path)
    assert run.returncode == 2 and _one_line(run.stderr) and "did not write" in run.stderr, run.stderr
    assert (data / "models" / "seg.pt").read_bytes() == b"the user's weights"
    assert sorted(p.name for p in data.iterdir()) == ["models", "notes.txt"]


def test_a_stage_names_an_unknown_params_key_with_its_nearest_known_key(tmp_path: Path) -> None:
    text = (ROOT / "profiles" / "tiny.yaml").read_text().replace("  mesh_sets:", "  mesh_set:")
    assert "mesh_set:" in text
    (tmp_path / "params.yaml").write_text(text)
    run = _stage("synth", ["--params", str(tmp_path / "params.yaml"), "--out", str(tmp_path / "objects")], tmp_path)
    assert run.returncode == 2 and _one_line(run.stderr), run.stderr
    assert "'grasp.mesh_set'" in run.stderr and "did you mean 'grasp.mesh_sets'" in run.stderr
    assert not (tmp_path / "objects").exists()


def test_a_read_only_output_folder_is_refused_before_any_work(cloud: Path, tmp_path: Path,
                                                              monkeypatch: pytest.MonkeyPatch, capsys) -> None:
    import errno
    import tempfile

    def read_only(*args, **kwargs):  # what mkstemp raises in a read-only folder (root ignores chmod)
        raise OSError(errno.EROFS, "Read-only file system")

    monkeypatch.setattr(tempfile, "mkstemp", read_only)
    status = cli.main(["recognise", str(cloud), "--out", str(tmp_path / "o.json"), "--models", str(tmp_path)])
    err = capsys.readouterr().err
    assert status == 2 and _one_line(err) and "--out" in err and "Read-only file system" in err, err
    assert list(tmp_path.iterdir()) == []
