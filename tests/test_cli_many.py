"""Several clouds in one ``recognise`` or ``grasp`` run: the models load once, every input and
output is checked before any work, ``--out``/``--mesh``/``--png`` name folders that are
replaced whole, and each cloud's result is the one a run on it alone gives."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh

from dsq import cli
from dsq.atomic import MARKER
from dsq.cli import SHIPPED_MODELS
from dsq.cloud.io import write_cloud_ply
from tests.conftest import ROOT, run_in

MODELS = ["--models", str(SHIPPED_MODELS), "--device", "cpu"]


def _box_view(sides: tuple[float, float, float], eye: np.ndarray) -> np.ndarray:
    """The faces of a box of ``sides`` (m) on the table z = 0 that a camera at ``eye`` (3,)
    sees, in a frame with that camera at the origin (the default viewpoint): (n, 3)."""
    box = trimesh.creation.box(sides)
    box.apply_translation((0.0, 0.0, sides[2] / 2))
    points, faces = trimesh.sample.sample_surface_even(box, 2500, seed=0)
    facing = np.einsum("ij,ij->i", box.face_normals[faces], eye - points) > 0.0
    return points[facing] - eye


@pytest.fixture(scope="module")
def clouds(tmp_path_factory: pytest.TempPathFactory) -> list[Path]:
    """Two box views as PLY files, ``a.ply`` and ``b.ply``."""
    folder = tmp_path_factory.mktemp("clouds")
    paths = [folder / "a.ply", folder / "b.ply"]
    write_cloud_ply(paths[0], _box_view((0.06, 0.04, 0.10), np.array([0.35, 0.1, 0.45])))
    write_cloud_ply(paths[1], _box_view((0.05, 0.05, 0.08), np.array([-0.3, 0.2, 0.5])))
    return paths


def _dsq(args: list[str], importtime: bool = False) -> "subprocess.CompletedProcess":  # noqa: F821
    flags = ["-X", "importtime"] if importtime else []
    return run_in([sys.executable, *flags, "-m", "dsq", *args], ROOT, timeout=600)


def _one_line(stderr: str) -> bool:
    return stderr.startswith("error: ") and stderr.count("\n") == 1 and "Traceback" not in stderr


def test_recognise_writes_one_folder_and_prints_by_path(clouds: list[Path], tmp_path: Path) -> None:
    folder = tmp_path / "shapes"
    run = _dsq(["recognise", *map(str, clouds), "--out", str(folder), "--mesh", str(folder), "--png", str(folder),
                *MODELS])
    assert run.returncode == 0, run.stderr[-2000:]
    assert run.stderr.count("models: ") == 1
    printed = json.loads(run.stdout)
    assert list(printed) == [str(c) for c in clouds]
    assert sorted(p.name for p in folder.iterdir()) == [MARKER, "a.json", "a.ply", "a.png", "b.json", "b.ply", "b.png"]
    for cloud in clouds:
        assert json.loads((folder / f"{cloud.stem}.json").read_text()) == printed[str(cloud)]
        assert trimesh.load(folder / f"{cloud.stem}.ply", force="mesh").is_watertight
        assert (folder / f"{cloud.stem}.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    alone = _dsq(["recognise", str(clouds[1]), "--out", str(tmp_path / "b.json"), *MODELS])
    assert alone.returncode == 0, alone.stderr[-2000:]
    assert (tmp_path / "b.json").read_bytes() == (folder / "b.json").read_bytes()
    assert json.loads(alone.stdout) == printed[str(clouds[1])]
    assert not list(tmp_path.glob(".*"))


def test_grasp_writes_a_folder_of_the_single_runs_files(clouds: list[Path], tmp_path: Path) -> None:
    folder = tmp_path / "grasps"
    run = _dsq(["grasp", *map(str, clouds), "--out", str(folder), "--max-grasps", "3", *MODELS])
    assert run.returncode == 0, run.stderr[-2000:]
    printed = json.loads(run.stdout)
    assert list(printed) == [str(c) for c in clouds] and all(printed[str(c)]["grasps"] for c in clouds)
    alone = _dsq(["grasp", str(clouds[0]), "--out", str(tmp_path / "a.json"), "--max-grasps", "3", *MODELS])
    assert alone.returncode == 0, alone.stderr[-2000:]
    assert (tmp_path / "a.json").read_bytes() == (folder / "a.json").read_bytes()
    assert json.loads((folder / "b.json").read_text()) == printed[str(clouds[1])]


def test_a_folder_the_command_wrote_is_replaced_whole(clouds: list[Path], tmp_path: Path) -> None:
    folder = tmp_path / "shapes"
    third = tmp_path / "c.npy"
    np.save(third, _box_view((0.07, 0.05, 0.06), np.array([0.3, -0.2, 0.4])))
    for names in ([clouds[0], clouds[1]], [clouds[0], third]):
        run = _dsq(["recognise", *map(str, names), "--out", str(folder), "--viewpoint", "none", *MODELS])
        assert run.returncode == 0, run.stderr[-2000:]
    assert sorted(p.name for p in folder.iterdir()) == [MARKER, "a.json", "c.json"]  # b.json went with the old run


def _marked(folder: Path, writer: str) -> Path:
    """``folder`` made and marked as dsq's ``writer`` marks its outputs (dsq/atomic.py)."""
    folder.mkdir()
    (folder / MARKER).write_text(json.dumps({"writer": writer}) + "\n")
    return folder


@pytest.mark.parametrize("case,message", [
    ("file_name", "names a folder"),
    ("users_folder", "did not write"),
    ("other_commands_folder", "did not write"),
    ("missing_parent", "does not exist"),
    ("cloud_inside", "holds the input cloud"),
    ("mesh_inside_out", "holds the other"),
    ("same_name", "would have the name"),
    ("given_twice", "given twice"),
    ("not_plain", "not a plain name"),
    ("second_missing", "no such file"),
])
def test_bad_inputs_and_outputs_are_refused_before_any_work(clouds: list[Path], tmp_path: Path, case: str,
                                                            message: str) -> None:
    first, second = clouds
    out = tmp_path / "out"
    extra: list[str] = []
    if case == "file_name":
        out = tmp_path / "shapes.json"
    elif case == "users_folder":
        out.mkdir()
        (out / "notes.txt").write_text("mine\n")
    elif case == "other_commands_folder":
        _marked(out, "grasp")
    elif case == "missing_parent":
        out = tmp_path / "nowhere" / "out"
    elif case == "cloud_inside":
        second = _marked(out, "recognise") / "b.ply"
        second.write_bytes(clouds[1].read_bytes())
    elif case == "mesh_inside_out":
        out.mkdir()
        extra = ["--mesh", str(out / "meshes")]
    elif case == "same_name":
        (tmp_path / "other").mkdir()
        second = tmp_path / "other" / "a.npy"
        np.save(second, np.zeros((100, 3)))
    elif case == "given_twice":
        second = first
    elif case == "not_plain":
        second = tmp_path / "b (1).ply"
        second.write_bytes(clouds[1].read_bytes())
    elif case == "second_missing":
        second = tmp_path / "missing.ply"
    before = sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*"))
    run = _dsq(["recognise", str(first), str(second), "--out", str(out), *extra, *MODELS], importtime=True)
    errors = "\n".join(line for line in run.stderr.splitlines() if not line.startswith("import time:")) + "\n"
    assert run.returncode == 2 and _one_line(errors) and message in errors, errors
    imported = {line.split("|")[-1].strip() for line in run.stderr.splitlines() if line.startswith("import time:")}
    assert "torch" not in imported
    assert sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*")) == before


def test_the_models_load_once(clouds: list[Path], monkeypatch: pytest.MonkeyPatch, capsys) -> None:
    from dsq.estimate.recognition import Recogniser

    loads = []
    original = Recogniser.load.__func__

    def counted(cls, *args, **kwargs):
        loads.append(args)
        return original(cls, *args, **kwargs)

    monkeypatch.setattr(Recogniser, "load", classmethod(counted))
    status = cli.main(["recognise", *map(str, clouds), "--viewpoint", "none", *MODELS])
    out = capsys.readouterr().out
    assert status == 0 and len(loads) == 1 and list(json.loads(out)) == [str(c) for c in clouds]


def test_a_failing_output_leaves_no_folder(clouds: list[Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                          capsys) -> None:
    import dsq.visualise

    def read_only_folder(*args, **kwargs) -> None:
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(dsq.visualise, "cloud_and_shapes_png", read_only_folder)
    out, pictures = tmp_path / "shapes", tmp_path / "pictures"
    status = cli.main(["recognise", *map(str, clouds), "--out", str(out), "--png", str(pictures),
                       "--viewpoint", "none", *MODELS])
    captured = capsys.readouterr()
    assert status == 2 and _one_line(captured.err) and "--png" in captured.err and "nothing was written" in captured.err
    assert captured.out == "" and list(tmp_path.iterdir()) == []
