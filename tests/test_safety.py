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


def _box_view(eye: np.ndarray = np.zeros(3)) -> np.ndarray:
    """The faces of a 6 × 4 × 10 cm box at (0, 0, 0.5), turned so that three of its faces are
    seen, that face a camera at ``eye`` (3,): what that camera sees of it."""
    from scipy.spatial.transform import Rotation

    pose = np.eye(4)
    pose[:3, :3] = Rotation.from_euler("xyz", [35, 40, 0], degrees=True).as_matrix()
    pose[:3, 3] = [0.0, 0.0, 0.5]
    box = trimesh.creation.box((0.06, 0.04, 0.10), transform=pose)
    points, faces = trimesh.sample.sample_surface_even(box, 3000, seed=0)
    facing = np.einsum("ij,ij->i", box.face_normals[faces], eye - points) > 0.0
    return points[facing]


@pytest.fixture(scope="module")
def cloud(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 6 × 4 × 10 cm box as a camera at the origin sees it (three faces)."""
    path = tmp_path_factory.mktemp("cloud") / "box.ply"
    write_cloud_ply(path, _box_view())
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
    removed = int(run.stderr.split(" removed ")[1].split()[0])  # the injected ones, and a few edge points at most
    assert len(outliers) <= removed <= len(outliers) + len(points) // 100, run.stderr
    assert f" of {len(points) + len(outliers)} points as outliers" in run.stderr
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


# --------------------------------------------------------------------------- the output rule

_LIMIT_AS = 1 << 30  # 1 GiB of address space: a bomb case that allocated would fail, not pass
_LIMIT_AS_TORCH = 6 << 30  # where torch and open3d load: their libraries alone map several GiB


def _bounded(args: list[str], cwd: Path, limit: int = _LIMIT_AS) -> subprocess.CompletedProcess:
    """``args`` in a child limited to ``limit`` bytes of address space and 60 s (the targets,
    5 s and 1 GB of memory, are measured by benchmarks/safety.py)."""
    import resource

    def set_limit() -> None:
        resource.setrlimit(resource.RLIMIT_AS, (limit, limit))

    return subprocess.run(args, cwd=cwd, capture_output=True, text=True, timeout=60, preexec_fn=set_limit,
                          env={**os.environ, "PYTHONPATH": str(ROOT)})


def _user_folder(tmp_path: Path) -> tuple[Path, dict[str, bytes]]:
    folder = tmp_path / "u"
    folder.mkdir()
    files = {"metrics.json": b"MY\n", "summary.csv": b"mine\n", "REPORT.md": b"my report\n",
             "seg_metrics.json": b"MY\n"}
    for name, data in files.items():
        (folder / name).write_bytes(data)
    return folder, files


@pytest.mark.parametrize("stage, option", [("grasp", "--out"), ("evaluate", "--out"), ("report", "--reports"),
                                           ("train_seg", "--reports"), ("train_fit", "--reports")])
def test_no_stage_writes_into_a_users_folder(tmp_path: Path, stage: str, option: str) -> None:
    folder, files = _user_folder(tmp_path)
    run = _stage(stage, ["--params", str(ROOT / "profiles" / "tiny.yaml"), option, str(folder)], tmp_path)
    assert run.returncode == 2 and _one_line(run.stderr) and "did not write" in run.stderr, run.stderr
    assert {p.name: p.read_bytes() for p in folder.iterdir()} == files


def test_a_results_folder_is_marked_and_used_again(tmp_path: Path) -> None:
    from dsq.atomic import MARKER, OutputError, claim_results_dir, open_results_dir

    made = open_results_dir(tmp_path / "reports" / "train")  # reports/ is new too: dsq's
    assert (made / MARKER).is_file() and (tmp_path / "reports" / MARKER).is_file()
    (made / "seg_metrics.json").write_text("{}")
    claim_results_dir(made)  # an earlier run's folder: accepted
    from dsq.atomic import atomic_dir

    with atomic_dir(tmp_path / "objects", "synth") as tmp:
        (tmp / "a.ply").write_text("x")
    with pytest.raises(OutputError, match="written by dsq stage synth"):  # a stage's own folder is not one
        claim_results_dir(tmp_path / "objects")


@pytest.mark.parametrize("name", ["../../victim", "a/b", "..", ".hidden", "-rf", "x\ny", ""])
def test_a_mesh_set_name_that_leaves_its_folder_is_refused(tmp_path: Path, name: str) -> None:
    import yaml

    params = load_params(ROOT / "profiles" / "tiny.yaml")
    (tmp_path / "meshes").mkdir()
    trimesh.creation.box((0.05, 0.05, 0.05)).export(tmp_path / "meshes" / "cube.stl")
    params["grasp"]["mesh_sets"] = [{"folder": str(tmp_path / "meshes"), "name": name}]
    (tmp_path / "p.yaml").write_text(yaml.safe_dump(params))
    out = tmp_path / "deep" / "out"
    run = _stage("grasp", ["--params", str(tmp_path / "p.yaml"), "--out", str(out)], tmp_path)
    assert run.returncode == 2 and _one_line(run.stderr) and "not a plain name" in run.stderr, run.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["meshes", "p.yaml"]


def test_names_from_files_stay_in_their_folder(tmp_path: Path) -> None:
    from dsq.atomic import OutputError, check_plain_name, path_inside
    from dsq.trials.trial_objects import TrialObjectError, load_mesh_set

    assert check_plain_name("banana-i2 v1.0", "name") == "banana-i2 v1.0"
    for bad in ("../x", "a/b", "..", ".x", "-x", "x" * 101, "ends.", 3):
        with pytest.raises(OutputError):
            check_plain_name(bad, "name")
    with pytest.raises(OutputError, match="leads out of"):
        (tmp_path / "logs").mkdir()
        (tmp_path / "logs" / "link.mcap").symlink_to(tmp_path / "elsewhere.mcap")
        path_inside(tmp_path / "logs", "link.mcap", "trial log")
    (tmp_path / "m").mkdir()
    trimesh.creation.box((0.05, 0.05, 0.05)).export(tmp_path / "m" / ".hidden.stl")
    trimesh.creation.box((0.05, 0.05, 0.05)).export(tmp_path / "m" / "-rf.stl")
    with pytest.raises(TrialObjectError, match="not a plain name"):
        load_mesh_set(tmp_path / "m")


def test_two_runs_into_one_output_the_second_is_refused(tmp_path: Path) -> None:
    from dsq.atomic import OutputError, lock_output

    holder = subprocess.Popen([sys.executable, "-c", "import sys, time; from dsq.atomic import lock_output;"
                               f"lock_output({str(tmp_path / 'out')!r}); print('held', flush=True); time.sleep(30)"],
                              stdout=subprocess.PIPE, text=True, cwd=ROOT)
    try:
        assert holder.stdout.readline().strip() == "held"
        with pytest.raises(OutputError, match="another dsq run is writing this output now"):
            lock_output(tmp_path / "out")
    finally:
        holder.kill()
        holder.wait()
    lock_output(tmp_path / "out")  # released with its process
    lock_output(tmp_path / "out")  # and held again by this one: a no-op


# --------------------------------------------------------------------------- bounded inputs


def _pcd(path: Path, declared: int, held: int, data: str = "ascii") -> Path:
    header = (f"# .PCD v0.7\nVERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH {declared}\n"
              f"HEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {declared}\nDATA {data}\n")
    rng = np.random.default_rng(0)
    pts = rng.normal(size=(held, 3)) * 0.03 + [0, 0, 0.5]
    if data == "ascii":
        path.write_text(header + "".join(f"{x:.5f} {y:.5f} {z:.5f}\n" for x, y, z in pts))
    else:
        path.write_bytes(header.encode() + pts.astype("<f4").tobytes())
    return path


def _cloud_cases(tmp: Path) -> dict[str, tuple[Path, str]]:
    npy_huge = tmp / "huge.npy"
    with open(npy_huge, "wb") as handle:  # a 30-million-point header, 1 KB of data
        np.lib.format.write_array_header_1_0(handle, {"descr": "<f8", "fortran_order": False,
                                                      "shape": (30_000_000, 3)})
        handle.write(b"\0" * 1024)
    npy_short = tmp / "short.npy"
    np.save(npy_short, np.zeros((2000, 3)))
    npy_short.write_bytes(npy_short.read_bytes()[:5000])
    ply = tmp / "lie.ply"
    ply.write_bytes(b"ply\nformat binary_little_endian 1.0\nelement vertex 100000000\nproperty float x\n"
                    b"property float y\nproperty float z\nend_header\n" + b"\0" * 120)
    ply_short = tmp / "short.ply"
    ply_short.write_bytes(b"ply\nformat binary_little_endian 1.0\nelement vertex 2000\nproperty float x\n"
                          b"property float y\nproperty float z\nend_header\n" + b"\0" * 1200)
    return {
        "pcd claims 1e8 points": (_pcd(tmp / "bomb.pcd", 100_000_000, 2), "declares 100,000,000 points"),
        "pcd truncated ascii": (_pcd(tmp / "cut.pcd", 2000, 300), "truncated PCD"),
        "pcd truncated binary": (_pcd(tmp / "cutb.pcd", 2000, 300, "binary"), "truncated PCD"),
        "npy of 3e7 points": (npy_huge, "holds 30,000,000 points"),
        "npy truncated": (npy_short, "truncated"),
        "ply claims 1e8 points": (ply, "declares 100,000,000 points"),
        "ply truncated": (ply_short, "truncated"),
    }


@pytest.mark.parametrize("case", ["pcd claims 1e8 points", "pcd truncated ascii", "pcd truncated binary",
                                  "npy of 3e7 points", "npy truncated", "ply claims 1e8 points", "ply truncated"])
def test_declared_sizes_are_checked_before_anything_is_allocated(tmp_path: Path, case: str) -> None:
    path, expected = _cloud_cases(tmp_path)[case]
    out = tmp_path / "o.json"
    run = _bounded([sys.executable, "-m", "dsq", "recognise", str(path), "--out", str(out)], tmp_path)
    assert run.returncode == 2 and _one_line(run.stderr) and expected in run.stderr, run.stderr
    assert not out.exists()


@pytest.mark.parametrize("case", ["aliases", "deep", "not utf-8", "too large"])
def test_a_hostile_params_file_is_one_line(tmp_path: Path, case: str) -> None:
    path = tmp_path / "p.yaml"
    if case == "aliases":  # nine levels of nine aliases: 9^9 values once expanded, 3 KB on disk
        lines = ["a0: &a0 [x, x, x, x, x, x, x, x, x]"]
        lines += [f"a{i}: &a{i} [{', '.join([f'*a{i - 1}'] * 9)}]" for i in range(1, 10)]
        path.write_text("\n".join(lines) + "\n")
        expected = "once its aliases are expanded"
    elif case == "deep":
        path.write_text("seed: " + "[" * 20000 + "]" * 20000 + "\n")
        expected = "nested deeper than"
    elif case == "not utf-8":
        path.write_bytes(b"seed: 0\nname: caf\xe9\n")
        expected = "not UTF-8 text (byte 0xe9 at offset 17)"
    else:
        path.write_text("seed: 0\n" + "# padding\n" * 120_000)
        expected = "larger than 1 MiB"
    run = _bounded([sys.executable, "-m", "stages.synth", "--params", str(path), "--out", str(tmp_path / "o")],
                   tmp_path)
    assert run.returncode == 2 and _one_line(run.stderr) and expected in run.stderr, run.stderr
    assert not (tmp_path / "o").exists()


def test_params_with_a_few_aliases_still_load(tmp_path: Path) -> None:
    path = tmp_path / "p.yaml"
    path.write_text("base: &b {a: 1, b: [1, 2]}\nx: *b\ny: {<<: *b, a: 2}\n")
    assert load_params(path) == {"base": {"a": 1, "b": [1, 2]}, "x": {"a": 1, "b": [1, 2]}, "y": {"a": 2, "b": [1, 2]}}


def test_a_mesh_beyond_the_face_limit_is_refused_before_it_loads(tmp_path: Path) -> None:
    from dsq.input_limits import MAX_MESH_FACES, InputSizeError, check_mesh_file
    from dsq.trials.trial_objects import TrialObjectError, load_mesh_set

    (tmp_path / "m").mkdir()
    faces = MAX_MESH_FACES + 1
    big = tmp_path / "m" / "big.stl"  # binary STL: 84 bytes + 50 per face
    with open(big, "wb") as handle:
        handle.write(b"\0" * 80 + np.uint32(faces).tobytes() + b"\0" * (50 * faces))
    with pytest.raises(TrialObjectError, match=f"{faces:,} faces; meshes of at most {MAX_MESH_FACES:,}"):
        load_mesh_set(tmp_path / "m")
    lie = tmp_path / "lie.stl"
    lie.write_bytes(b"\0" * 80 + np.uint32(10_000_000).tobytes() + b"\0" * 100)
    with pytest.raises(InputSizeError, match="truncated binary STL"):
        check_mesh_file(lie)
    obj = tmp_path / "big.obj"
    obj.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\n" + "f 1 2 3\n" * faces)
    with pytest.raises(InputSizeError, match="faces; meshes of at most"):
        check_mesh_file(obj)
    cube = trimesh.creation.box((0.05, 0.05, 0.05))
    for suffix in (".stl", ".ply", ".obj"):
        cube.export(tmp_path / f"cube{suffix}")
        assert check_mesh_file(tmp_path / f"cube{suffix}") == 12


# --------------------------------------------------------------------------- model files, beyond their format


def test_nan_weights_are_refused_naming_the_tensor(models: Path, cloud: Path, tmp_path: Path) -> None:
    for name, kind in (("seg.pt", "segmentation"), ("fit.pt", "fitting")):
        folder = _copy_models(models, tmp_path / name.replace(".", "_"))
        payload = torch.load(folder / name, weights_only=True)
        member = next(iter(payload["states"]))
        key = next(k for k, v in payload["states"][member].items() if v.is_floating_point())
        payload["states"][member][key] = torch.full_like(payload["states"][member][key], float("nan"))
        torch.save(payload, folder / name)
        with pytest.raises(ModelError, match=rf"weight {member}\.{key} holds NaN"):
            load_payload(folder / name, kind)
        run = _recognise([str(cloud), "--models", str(folder), "--viewpoint", "none"])
        assert run.returncode == 2 and _one_line(run.stderr) and "NaN" in run.stderr, run.stderr


def test_a_config_that_asks_for_huge_widths_is_refused_without_allocating(models: Path, cloud: Path,
                                                                           tmp_path: Path) -> None:
    folder = _copy_models(models, tmp_path / "m")
    payload = torch.load(folder / "seg.pt", weights_only=True)
    widths = [k for k, v in payload["config"].items() if isinstance(v, list) and v and isinstance(v[0], int)]
    assert widths, payload["config"]
    payload["config"][widths[0]] = [10**6 for _ in payload["config"][widths[0]]]
    torch.save(payload, folder / "seg.pt")
    run = _bounded([sys.executable, "-m", "dsq", "recognise", str(cloud), "--models", str(folder)], tmp_path,
                   limit=_LIMIT_AS_TORCH)  # 10^6 widths would be terabytes
    assert run.returncode == 2 and _one_line(run.stderr) and "weights do not fit" in run.stderr, run.stderr


# --------------------------------------------------------------------------- viewpoints and units


@pytest.mark.parametrize("viewpoint, expected", [
    ("0,0,0.5", "inside the cloud"),            # the box's centre, outside the visible points' box
    ("0,0,0.49", "inside the cloud"),
    ("0,0,-1e300", "more than 100 m from the cloud"),
    ("1e300,0,0", "more than 100 m from the cloud"),
    ("0,0,150", "more than 100 m from the cloud"),
])
def test_a_viewpoint_that_cannot_have_seen_the_cloud_is_refused(models: Path, cloud: Path, viewpoint: str,
                                                                expected: str) -> None:
    run = _recognise([str(cloud), "--models", str(models), f"--viewpoint={viewpoint}"])
    assert run.returncode == 2 and _one_line(run.stderr) and expected in run.stderr, run.stderr
    assert "overflow" not in run.stderr.lower()


def test_a_viewpoint_that_sees_the_points_edge_on_is_refused(tmp_path: Path) -> None:
    from dsq.cloud.viewpoint import ViewpointError, check_viewpoint

    rng = np.random.default_rng(0)
    patch = np.column_stack([rng.uniform(-0.05, 0.05, 2000), rng.uniform(-0.05, 0.05, 2000),
                             0.5 + rng.normal(0, 0.001, 2000)])  # a 10 cm square seen from above, 1 mm noise
    np.testing.assert_array_equal(check_viewpoint(patch, np.array([0.0, 0.0, 0.0])), 0.0)
    with pytest.raises(ViewpointError, match="edge-on"):
        check_viewpoint(patch, np.array([0.6, 0.0, 0.5]))  # in the patch's plane, beside it


def test_the_true_viewpoint_is_accepted() -> None:
    from dsq.cloud.viewpoint import check_viewpoint

    for eye in ([0.0, 0.0, 0.0], [0.1, -0.05, 0.0], [-0.1, 0.1, 0.1]):
        np.testing.assert_array_equal(check_viewpoint(_box_view(np.array(eye)), np.array(eye)), eye)


@pytest.mark.parametrize("scale, expected", [(100.0, "centimetres (then"), (1e-3, "in kilometres"),
                                             (1000.0, "looks like millimetres"), (75.0, "if it is in centimetres")])
def test_clouds_in_other_units_get_a_hint(models: Path, cloud: Path, tmp_path: Path, scale: float,
                                          expected: str) -> None:
    from dsq.cloud.io import read_cloud

    path = tmp_path / "scaled.ply"
    write_cloud_ply(path, read_cloud(cloud) * scale)
    run = _recognise([str(path), "--models", str(models), "--viewpoint", "none"])
    assert run.returncode == 2 and _one_line(run.stderr) and expected in run.stderr, run.stderr


def test_a_grasp_stage_without_sdsfn_writes_an_empty_comparison_table(tmp_path: Path) -> None:
    from dsq.tables import read_csv, write_csv
    from dsq.trials.grasp_stage import COMPARISON_COLUMNS, summarise_trials

    rows = [{"set": "thesis", "object": "mug", "method": m, "seed": k, "success": k % 2 == 0, "failure_stage": "",
             "plan_ms": 1.0, "wall_s": 1.0} for m in ("gt", "hull") for k in range(4)]
    per_object, failures, headline, comparisons = summarise_trials(rows, ["gt", "hull"])
    assert comparisons == [] and set(headline["thesis"]) == {"gt", "hull"}
    write_csv(comparisons, tmp_path / "comparisons.csv", columns=COMPARISON_COLUMNS)
    assert (tmp_path / "comparisons.csv").read_text() == ",".join(COMPARISON_COLUMNS) + "\n"
    assert read_csv(tmp_path / "comparisons.csv") == []
    with pytest.raises(ValueError, match="no rows and no columns"):
        write_csv([], tmp_path / "x.csv")
