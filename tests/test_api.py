"""The Python API (dsq/api.py): the same estimates, grasps and one-line errors as the command
line on the same cloud, the networks loaded once, and a light import."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh

from dsq.api import Dsq, InputError, load
from dsq.cli import SHIPPED_MODELS, choose_models
from dsq.cloud.io import CloudError
from dsq.errors import DsqError
from dsq.estimate.table import TablePlane, TablePlaneError
from dsq.shape.primitive import primitives_to_json
from tests.conftest import ROOT, run_in

#: Where the camera was, in the table's frame (z up, the table z = 0).
EYE = np.array([0.35, 0.1, 0.45])
#: The table z = 0 in the camera-centred frame of the cloud: n·x + d = 0 with d = n·EYE.
TABLE = "0,0,1,0.45"


def _box_seen_from_the_origin() -> np.ndarray:
    """A 6 × 4 × 10 cm box standing on a table, the faces a camera at :data:`EYE` sees, in a
    frame with that camera at the origin (the command line's default viewpoint): (n, 3)."""
    box = trimesh.creation.box((0.06, 0.04, 0.10))
    box.apply_translation((0.0, 0.0, 0.05))
    points, faces = trimesh.sample.sample_surface_even(box, 3000, seed=0)
    facing = np.einsum("ij,ij->i", box.face_normals[faces], EYE - points) > 0.0
    return points[facing] - EYE


@pytest.fixture(scope="module")
def cloud(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, np.ndarray]:
    """The box's cloud as an .npy file (exact float64, as the API gets it) and its points."""
    points = _box_seen_from_the_origin()
    path = tmp_path_factory.mktemp("cloud") / "box.npy"
    np.save(path, points)
    return path, points


@pytest.fixture(scope="module")
def model() -> Dsq:
    return load(SHIPPED_MODELS, "cpu")


def _cli(args: list[str]) -> "subprocess.CompletedProcess":  # noqa: F821
    return run_in([sys.executable, "-m", "dsq", *args], ROOT, timeout=300)


def _table() -> np.ndarray:
    return np.array([float(v) for v in TABLE.split(",")])


#: The API's side of the comparisons, in a fresh process as the command runs (``import dsq``
#: before numpy, so both get the pinned CPU dispatch of dsq/dispatch.py; a test process may have
#: imported numpy first). One load, then every call: JSON as the command prints it, by case.
API_CALLS = """
import json, sys
import numpy as np
from dsq.api import load
from dsq.cli import SHIPPED_MODELS

model = load(SHIPPED_MODELS, "cpu")
points, table = np.load(sys.argv[1]), np.array(json.loads(sys.argv[2]))
shapes = lambda dsqs: [d.to_json() for d in dsqs]
grasps = lambda found: [g.to_json() for g in found]
print(json.dumps({
    "recognise": {"primitives": shapes(model.recognise(points, table=table))},
    "recognise_no_table": {"primitives": shapes(model.recognise(points))},
    "grasp_table": grasps(model.grasp(points, table=table, max_grasps=5)),
    "grasp_table_normal_refused": grasps(model.grasp(points, table_normal=(0.0, 0.0, -1.0), max_grasps=5)),
    "grasp_default_normal": grasps(model.grasp(points, max_grasps=5)),
}))
"""


@pytest.fixture(scope="module")
def api(cloud) -> dict:
    path, _ = cloud
    run = run_in([sys.executable, "-c", API_CALLS, str(path), json.dumps(_table().tolist())], ROOT, timeout=600)
    assert run.returncode == 0, run.stderr[-2000:]
    return json.loads(run.stdout)


def test_recognise_equals_the_command(cloud, api: dict) -> None:
    path, _ = cloud
    run = _cli(["recognise", str(path), f"--table={TABLE}", "--models", str(SHIPPED_MODELS), "--device", "cpu"])
    assert run.returncode == 0, run.stderr[-2000:]
    assert api["recognise"]["primitives"] and run.stdout == json.dumps(api["recognise"], indent=2) + "\n"


@pytest.mark.parametrize("option,case,planned_on", [
    (f"--table={TABLE}", "grasp_table", "recognise"),
    ("--table-normal=0,0,-1", "grasp_table_normal_refused", "recognise_no_table"),
    (None, "grasp_default_normal", None),
], ids=["table", "table_normal_refused", "default_normal"])
def test_grasp_equals_the_command(cloud, api: dict, option: str | None, case: str, planned_on: str | None) -> None:
    """With ``--table``; with a ``--table-normal`` plane the camera is under (it bounds the grasps,
    the refinement leaves it out); and with the default plane through the lowest point (which
    the refinement uses: no estimate of the API's to compare its primitives with)."""
    path, _ = cloud
    extra = [] if option is None else [option]
    run = _cli(["grasp", str(path), *extra, "--max-grasps", "5", "--models", str(SHIPPED_MODELS), "--device", "cpu"])
    assert run.returncode == 0, run.stderr[-2000:]
    assert (case == "grasp_table_normal_refused") == ("the refinement does not use the table" in run.stderr)
    printed = json.loads(run.stdout)
    assert printed["grasps"] == api[case] and (api[case] or case == "grasp_table_normal_refused")
    if planned_on is not None:
        expected = {"grasps": api[case], "primitives": api[planned_on]["primitives"]}
        assert run.stdout == json.dumps(expected, indent=2) + "\n"


def test_loaded_once_the_calls_repeat_exactly(cloud, model: Dsq) -> None:
    _, points = cloud
    first, second = (primitives_to_json(model.recognise(points, table=_table())) for _ in range(2))
    assert first == second
    grasps = [[g.to_json() for g in model.grasp(points, table=TablePlane.from_array(_table()), max_grasps=3)]
              for _ in range(2)]
    assert grasps[0] == grasps[1] and grasps[0]


@pytest.mark.parametrize("content", [
    np.zeros((0, 3)),
    np.full((100, 3), np.nan),
    np.random.default_rng(0).normal(size=(20, 3)) * 0.05,
    np.random.default_rng(1).normal(size=(500, 3)) * 100.0,
    np.outer(np.linspace(-0.1, 0.1, 800), [1.0, 0.5, 0.2]),
], ids=["empty", "nan", "few", "millimetres", "line"])
def test_a_bad_cloud_gets_the_commands_error(tmp_path: Path, model: Dsq, content: np.ndarray) -> None:
    path = tmp_path / "cloud.npy"
    np.save(path, content)
    run = _cli(["recognise", str(path), "--models", str(SHIPPED_MODELS)])
    assert run.returncode == 2 and run.stderr.startswith(f"error: {path}: "), run.stderr
    with pytest.raises(CloudError) as raised:
        model.recognise(content)
    assert "\n" not in str(raised.value)
    assert str(raised.value).removeprefix("point cloud: ") == run.stderr.strip().removeprefix(f"error: {path}: ")


@pytest.mark.parametrize("plane", ["0,0,1,0.40", "0,0,-1,-0.45"], ids=["cuts_through", "faces_away"])
def test_a_bad_table_gets_the_commands_error(cloud, model: Dsq, plane: str) -> None:
    path, points = cloud
    run = _cli(["recognise", str(path), f"--table={plane}", "--models", str(SHIPPED_MODELS)])
    assert run.returncode == 2 and run.stderr.count("\n") == 1, run.stderr
    values = np.array([float(v) for v in plane.split(",")])
    for call in (model.recognise, model.grasp):
        with pytest.raises(TablePlaneError) as raised:
            call(points, table=values)
        assert run.stderr == f"error: {raised.value}\n"


@pytest.mark.parametrize("kwargs,message", [
    ({"viewpoint": (0.0, 1.0)}, "viewpoint must be three finite numbers"),
    ({"viewpoint": (0.0, np.nan, 1.0)}, "viewpoint must be three finite numbers"),
    ({"viewpoint": "here"}, "viewpoint must be three finite numbers"),
    ({"table": (0.0, 0.0, 1.0)}, "table plane must be four finite numbers"),
    ({"table": (0.0, 0.0, 0.0, 1.0)}, "normal a,b,c must not be zero"),
    ({"table": "0,0,1,0"}, "table plane must be"),
    ({"table_normal": (0.0, 0.0, 0.0)}, "table_normal must not be zero"),
    ({"table": (0.0, 0.0, 1.0, 0.45), "table_normal": (0.0, 0.0, 1.0)}, "not both"),
    ({"max_grasps": 0}, "max_grasps must be an integer >= 1"),
    ({"max_grasps": True}, "max_grasps must be an integer >= 1"),
], ids=["short_viewpoint", "nan_viewpoint", "text_viewpoint", "short_table", "zero_normal", "text_table",
        "zero_table_normal", "both_tables", "no_grasps", "bool_grasps"])
def test_arguments_of_the_wrong_form_are_one_line(cloud, model: Dsq, kwargs: dict, message: str) -> None:
    """Refused before any work, as the command refuses its options."""
    _, points = cloud
    with pytest.raises(DsqError) as raised:
        model.grasp(points, **kwargs)
    assert message in str(raised.value) and "\n" not in str(raised.value)


def test_load_chooses_the_models_as_the_command(tmp_path: Path, model: Dsq) -> None:
    assert (model.models, model.models_reason) == choose_models(SHIPPED_MODELS)
    assert model.seed == 0 and "seed=0" in repr(model)
    with pytest.raises(FileNotFoundError) as raised:
        load(tmp_path)
    with pytest.raises(FileNotFoundError) as by_the_command:
        choose_models(tmp_path)
    assert str(raised.value) == str(by_the_command.value)
    for bad in ({"device": "tpu"}, {"seed": "0"}):
        with pytest.raises(InputError):
            load(SHIPPED_MODELS, **bad)


def test_importing_the_api_loads_no_heavy_library() -> None:
    heavy = ("torch", "open3d", "trimesh", "scipy", "matplotlib")
    run = run_in([sys.executable, "-c", f"import sys, dsq.api; print([m for m in {heavy!r} if m in sys.modules])"],
                 ROOT)
    assert run.returncode == 0 and run.stdout.strip() == "[]", run.stdout + run.stderr


PIPELINE = ROOT / "dsq" / "scene" / "pipeline.py"


@pytest.mark.skipif(not PIPELINE.exists(), reason="dsq/scene/pipeline.py (run_scene) is not in this checkout")
def test_scene_runs_the_scene_pipeline_with_the_loaded_networks(model: Dsq) -> None:
    from dsq.scene.pipeline import run_scene
    from dsq.scene.synthetic import KINECT_NFOV, orbit_pose, render_tabletop
    from dsq.seeding import rng_for

    box = trimesh.creation.box((0.06, 0.05, 0.10))
    box.apply_translation((0.0, 0.0, 0.05))
    frame = render_tabletop([box], orbit_pose(), KINECT_NFOV, rng_for(0, "test-api-scene"))
    result = model.scene(frame.depth, frame.intrinsics, camera_pose=frame.camera_pose, max_grasps=3)
    assert result.frame == "robot" and len(result.objects) == 1 and result.objects[0].dsqs
    direct = run_scene(frame.depth, frame.intrinsics, model.recogniser, camera_pose=frame.camera_pose, max_grasps=3,
                       seed=0)
    assert primitives_to_json(direct.objects[0].dsqs) == primitives_to_json(result.objects[0].dsqs)
    with pytest.raises(InputError):
        model.scene(frame.depth, frame.intrinsics, max_grasps=0)


def test_complete_fills_the_box_behind_its_faces(cloud, model: Dsq, tmp_path: Path) -> None:
    """The shipped completion network on the box on the table: its occupancy holds more of the
    box than the visible faces alone and nothing below the table; a folder without
    ``complete.pt`` is one line."""
    _, points = cloud
    shape = model.complete(points, table=_table())
    box = trimesh.creation.box((0.06, 0.04, 0.10)).apply_translation((0.0, 0.0, 0.05) - EYE)
    grid = np.stack(np.meshgrid(*[np.linspace(lo, hi, 24) for lo, hi in zip(box.bounds[0], box.bounds[1])],
                                indexing="ij"), axis=-1).reshape(-1, 3)
    filled = shape.occupancy(grid).mean()
    assert filled > 0.3, filled  # the visible faces alone fill none of the box's volume
    below = grid.copy()
    below[:, 2] = -EYE[2] - 0.01
    assert not shape.occupancy(below).any()
    folder = tmp_path / "m"
    folder.mkdir()
    for name in ("seg.pt", "fit.pt"):
        (folder / name).write_bytes((SHIPPED_MODELS / name).read_bytes())
    with pytest.raises(DsqError, match="complete.pt: model file not found"):
        load(folder, "cpu").complete(points)


def test_recognise_many_gives_each_cloud_its_own_estimate(cloud, model: Dsq) -> None:
    _, points = cloud
    clouds = [points, points[::2] + [0.2, 0.0, 0.0]]
    for table in (None, _table()):
        together = model.recognise_many(clouds, table=table)
        for one, dsqs in zip(clouds, together):
            alone = model.recognise(one, table=table)
            assert len(dsqs) == len(alone)
            for a, b in zip(dsqs, alone):
                np.testing.assert_allclose(a.params, b.params, atol=2e-4)
                np.testing.assert_allclose(a.pose, b.pose, atol=2e-4)
    assert model.recognise_many([]) == []
    # A bad cloud is refused with the command's line before any cloud is estimated.
    with pytest.raises(CloudError, match="point cloud"):
        model.recognise_many([points, np.full((50, 3), np.nan)])


def test_recognise_many_names_the_cloud_of_each_note(cloud, model: Dsq, caplog) -> None:
    _, points = cloud
    far = np.array([[5.0, 5.0, 5.0]])  # one point far off each cloud: an outlier the filter removes
    with caplog.at_level("INFO", logger="dsq.api"):
        model.recognise_many([np.vstack([points, far]), np.vstack([points[::2], far])])
    notes = [r.getMessage() for r in caplog.records if "outliers" in r.getMessage()]
    assert [n.split(":")[0] for n in notes] == ["cloud 0", "cloud 1"], notes
