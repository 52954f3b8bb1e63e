"""Params loading and validation, profiles, atomic writes, seeding."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from dsq import params_schema
from dsq.atomic import atomic_dir, atomic_file, save_png, write_json
from dsq.config import Field, ParamError, check_keys, load_params, validate
from dsq.data.sharding import FIELDS as SHARD_FIELDS
from dsq.objects.synthesis import FIELDS as SYNTH_FIELDS
from dsq.profile import available, use
from dsq.render.settings import FIELDS as RENDER_FIELDS
from dsq.seeding import rng_for
from dsq.train.fitting import FIELDS as FIT_FIELDS
from dsq.train.segmentation import FIELDS as SEG_FIELDS

ROOT = Path(__file__).parents[1]


@pytest.mark.parametrize("name", ["tiny", "small", "paper"])
def test_every_profile_validates(name: str) -> None:
    params = load_params(ROOT / "profiles" / f"{name}.yaml")
    assert params["profile"] == name
    for fields in (SYNTH_FIELDS, RENDER_FIELDS, SHARD_FIELDS, SEG_FIELDS, FIT_FIELDS):
        validate(params, fields)


def test_params_yaml_is_the_small_profile() -> None:
    assert (ROOT / "params.yaml").read_text() == (ROOT / "profiles" / "small.yaml").read_text()


def test_profile_switch(tmp_path: Path) -> None:
    (tmp_path / "profiles").mkdir()
    for name in ("tiny", "small"):
        (tmp_path / "profiles" / f"{name}.yaml").write_text(yaml.safe_dump({"profile": name, "seed": 1}))
    assert available(tmp_path) == ["small", "tiny"]
    use("tiny", tmp_path)
    assert load_params(tmp_path / "params.yaml")["profile"] == "tiny"
    with pytest.raises(ParamError, match="unknown profile 'huge'; available: small, tiny"):
        use("huge", tmp_path)


def test_profile_switch_keeps_an_edited_params_file(tmp_path: Path) -> None:
    (tmp_path / "profiles").mkdir()
    for name in ("tiny", "small"):
        (tmp_path / "profiles" / f"{name}.yaml").write_text(yaml.safe_dump({"profile": name, "seed": 1}))
    use("small", tmp_path)
    edited = (tmp_path / "params.yaml").read_text().replace("seed: 1", "seed: 7")
    (tmp_path / "params.yaml").write_text(edited)
    with pytest.raises(ParamError, match="differs from every profile"):
        use("tiny", tmp_path)
    assert (tmp_path / "params.yaml").read_text() == edited
    use("tiny", tmp_path, force=True)
    assert load_params(tmp_path / "params.yaml")["profile"] == "tiny"


def test_profile_cli_error_is_one_line() -> None:
    run = subprocess.run([sys.executable, "-m", "dsq.profile", "use", "huge"], capture_output=True, text=True, cwd=ROOT)
    assert run.returncode == 2 and run.stderr.startswith("error: unknown profile") and run.stderr.count("\n") == 1


@pytest.mark.parametrize(
    "field,value,message",
    [
        (Field("a.n", "int", 1, 10), 0, r"'a.n' = 0 is out of range \[1, 10\]"),
        (Field("a.n", "int", 1, 10), 2.5, r"'a.n' must be an integer in \[1, 10\], got 2.5"),
        (Field("a.n", "int", 1, 10), True, "must be an integer"),
        (Field("a.n", "float", 0, 1), "x", r"'a.n' must be a number in \[0, 1\]"),
        (Field("a.n", "float", 0, None), float("nan"), "got nan"),
        (Field("a.n", "bool"), 1, "must be true or false"),
        (Field("a.n", "str", choices=("p", "q")), "r", "is not one of"),
        (Field("a.n", "list", choices=("p", "q")), ["p", "z"], "has \\['z'\\]"),
        (Field("a.n", "list", choices=("p", "q")), ["p", "p"], "lists a value twice"),
        (Field("a.n", "ints", 1, 8), [2, 9], r"list of integers in \[1, 8\]"),
        (Field("a.n", "ints", 1, 8), [], "non-empty list of integers"),
    ],
)
def test_validation_messages(field: Field, value: object, message: str) -> None:
    with pytest.raises(ParamError, match=message):
        validate({"a": {"n": value}}, [field])


def test_missing_key_and_file(tmp_path: Path) -> None:
    with pytest.raises(ParamError, match="missing key 'a.m'"):
        validate({"a": {"n": 1}}, [Field("a.m", "int")])
    with pytest.raises(ParamError, match="params file not found"):
        load_params(tmp_path / "none.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("a: [1, 2\n")
    with pytest.raises(ParamError, match="not valid YAML"):
        load_params(bad)
    bad.write_text("- 1\n- 2\n")
    with pytest.raises(ParamError, match="must be a mapping"):
        load_params(bad)


def test_atomic_file_leaves_nothing_on_failure(tmp_path: Path) -> None:
    target = tmp_path / "out.txt"
    target.write_text("old")
    with pytest.raises(RuntimeError):
        with atomic_file(target) as tmp:
            tmp.write_text("half")
            raise RuntimeError("interrupted")
    assert target.read_text() == "old" and sorted(p.name for p in tmp_path.iterdir()) == ["out.txt"]
    with atomic_file(target) as tmp:
        tmp.write_text("new")
    assert target.read_text() == "new"


def test_write_json_and_save_png_write_whole_files(tmp_path: Path) -> None:
    import json

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    write_json({"b": [1, 2.5], "a": {"z": None}}, tmp_path / "m.json")
    text = (tmp_path / "m.json").read_text()
    assert json.loads(text) == {"a": {"z": None}, "b": [1, 2.5]}
    assert text.index('"a"') < text.index('"b"') and text.endswith("}\n")
    with pytest.raises(TypeError):
        write_json({"x": object()}, tmp_path / "bad.json")
    assert not (tmp_path / "bad.json").exists()
    fig, ax = plt.subplots()
    ax.plot([0, 1], [1, 0])
    save_png(fig, tmp_path / "f.png", dpi=40)
    assert (tmp_path / "f.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not plt.fignum_exists(fig.number)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["f.png", "m.json"]


def test_atomic_dir_replaces_only_when_complete(tmp_path: Path) -> None:
    target = tmp_path / "out"
    with atomic_dir(target) as tmp:
        (tmp / "a").write_text("old")
    with pytest.raises(RuntimeError):
        with atomic_dir(target) as tmp:
            (tmp / "b").write_text("half")
            raise RuntimeError("interrupted")
    assert sorted(p.name for p in target.iterdir()) == [".dsq-output", "a"]  # the marker: see test_atomic.py
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]
    with atomic_dir(target) as tmp:
        (tmp / "b").write_text("new")
    assert sorted(p.name for p in target.iterdir()) == [".dsq-output", "b"]


def test_rng_for_is_keyed_and_stable() -> None:
    a = rng_for(0, "synth", "mug", 3).random(4)
    assert np.array_equal(a, rng_for(0, "synth", "mug", 3).random(4))
    assert not np.array_equal(a, rng_for(0, "synth", "mug", 4).random(4))
    assert not np.array_equal(a, rng_for(1, "synth", "mug", 3).random(4))


# --------------------------------------------------------------------- whole-file checks

SHIPPED = ["params.yaml", "profiles/tiny.yaml", "profiles/small.yaml", "profiles/paper.yaml"]
STAGE_NAMES = ["synth", "render", "shard", "train_seg", "train_fit", "train_complete", "evaluate", "report", "grasp",
               "clear_table"]


def tiny() -> dict:
    """A fresh copy of the tiny profile's params."""
    return load_params(ROOT / "profiles" / "tiny.yaml")


def run_stage_entry(stage: str, params: dict, tmp: Path) -> None:
    """Call the function a stage's entry point (``stages/<stage>.py``) hands its params to,
    with inputs that do not exist: only the params validation can stop it first."""
    thesis = ROOT / "references" / "thesis.yaml"
    if stage == "synth":
        from dsq.objects.synthesis import run_synth_stage

        run_synth_stage(params, tmp / "objects")
    elif stage == "render":
        from dsq.render.settings import RenderSettings

        RenderSettings.from_params(params)
    elif stage == "shard":
        from dsq.data.sharding import run_shard_stage

        run_shard_stage(params, tmp / "objects", tmp / "views", tmp / "shards")
    elif stage == "train_seg":
        from dsq.train.segmentation import run_train_seg_stage

        run_train_seg_stage(params, tmp / "shards", tmp / "seg.pt", tmp / "reports", None, progress=False)
    elif stage == "train_fit":
        from dsq.train.fitting import run_train_fit_stage

        run_train_fit_stage(params, tmp / "shards", tmp / "objects", tmp / "fit.pt", tmp / "reports", None, progress=False)
    elif stage == "train_complete":
        from dsq.completion.training import run_train_complete_stage

        run_train_complete_stage(params, tmp / "objects", tmp / "complete.pt", tmp / "reports", None)
    elif stage == "evaluate":
        from dsq.eval.evaluation import run_evaluate_stage

        run_evaluate_stage(params, tmp / "objects", tmp / "views", tmp / "models", tmp / "eval")
    elif stage == "report":
        from dsq.report.reporting import run_report_stage

        run_report_stage(params, tmp / "reports", thesis, tmp / "objects", tmp / "views")
    elif stage == "grasp":
        from dsq.trials.grasp_stage import run_grasp_stage

        run_grasp_stage(params, tmp / "models", tmp / "grasp")
    elif stage == "clear_table":
        from dsq.clutter.stage import run_clear_table_stage

        run_clear_table_stage(params, tmp / "models", tmp / "clear_table", tmp / "logs")
    else:  # pragma: no cover
        raise AssertionError(stage)


@pytest.mark.parametrize("path", SHIPPED)
def test_shipped_profiles_pass_every_stage(path: str) -> None:
    params = load_params(ROOT / path)
    assert set(params_schema.STAGES) == set(STAGE_NAMES)
    for fields in params_schema.STAGES.values():
        validate(params, fields)
    check_keys(params)


@pytest.mark.parametrize("stage", STAGE_NAMES)
def test_every_stage_rejects_the_same_seed_range(stage: str, tmp_path: Path) -> None:
    params = tiny()
    params["seed"] = 3_000_000_000
    with pytest.raises(ParamError) as info:
        run_stage_entry(stage, params, tmp_path)
    assert str(info.value) == "params: 'seed' = 3000000000 is out of range [0, 2147483647]"
    assert sorted(p.name for p in tmp_path.iterdir()) == []


def test_every_stage_module_uses_the_schema() -> None:
    from dsq.eval.evaluation import FIELDS as EVAL_FIELDS
    from dsq.trials.grasp_stage import FIELDS as GRASP_FIELDS

    modules = {"synth": SYNTH_FIELDS, "render": RENDER_FIELDS, "shard": SHARD_FIELDS, "train_seg": SEG_FIELDS,
               "train_fit": FIT_FIELDS, "evaluate": EVAL_FIELDS, "grasp": GRASP_FIELDS}
    from dsq.completion.training import TrainCompleteSettings

    assert TrainCompleteSettings.from_params(tiny()).urdfs == 6
    for stage, fields in modules.items():
        assert fields is params_schema.STAGES[stage], stage
    for fields in params_schema.STAGES.values():
        assert [f for f in fields if f.key == "seed"] == [params_schema.SEED]


def test_schema_choices_match_the_code() -> None:
    from dsq.estimate.optimisation import MAX_STARTS
    from dsq.objects.synthesis import CLASSES

    assert params_schema.CLASSES == CLASSES
    assert params_schema.MAX_OPTIM_STARTS == MAX_STARTS


def test_grasp_methods_are_the_registrys_trials_methods() -> None:
    from dsq.methods import table_methods
    from dsq.trials.grasp_stage import GraspSettings

    params = load_params(ROOT / "params.yaml")
    assert set(GraspSettings.from_params(params).methods) <= set(table_methods("trials"))
    params["grasp"]["methods"] = ["dsqnet_vis", "sdsfn"]
    with pytest.raises(ParamError, match=r"^params: 'grasp.methods' has 'sdsfn', now called 'dsqnet_vis' "):
        GraspSettings.from_params(params)
    params["grasp"]["methods"] = ["dsqnet_vis", "icp"]  # a method, but not one the trials run
    with pytest.raises(ParamError, match=r"^params: 'grasp.methods' has unknown method 'icp'; expected some of "):
        GraspSettings.from_params(params)


def test_schema_and_key_check_import_nothing_heavy() -> None:
    code = (
        "import sys\n"
        "from dsq import params_schema\n"
        "from dsq.config import load_params, validate\n"
        "validate(load_params('params.yaml'), params_schema.GRASP)\n"
        "print(sorted({'numpy', 'torch', 'open3d', 'mujoco', 'trimesh'} & set(sys.modules)))\n"
    )
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT)
    assert run.returncode == 0, run.stderr
    assert run.stdout.strip() == "[]"


# (where the typo goes, the typo, the key it should suggest)
TYPOS = [
    ("", "sed", "seed"),
    ("", "profil", "profile"),
    ("", "grap", "grasp"),
    ("synth", "objects_per_clas", "synth.objects_per_class"),
    ("render", "min_point", "render.min_points"),
    ("render.camera", "fxx", "render.camera.fx"),
    ("shard", "seg_point", "shard.seg_points"),
    ("train_seg", "epoch", "train_seg.epochs"),
    ("train_fit", "z_weights", "train_fit.z_weight"),
    ("evaluate", "worker", "evaluate.workers"),
    ("estimate.optim", "start", "estimate.optim.starts"),
    ("estimate.icp", "iteration", "estimate.icp.iterations"),
    ("report", "gallery", "report.gallery_per_class"),
    ("grasp", "mesh_set", "grasp.mesh_sets"),
]


@pytest.mark.parametrize("where,typo,meant", TYPOS)
def test_a_typo_in_any_section_stops_the_first_stage(where: str, typo: str, meant: str) -> None:
    params = tiny()
    node = params
    for part in filter(None, where.split(".")):
        node = node[part]
    node[typo] = 1
    key = f"{where}.{typo}" if where else typo
    with pytest.raises(ParamError) as info:
        validate(params, SYNTH_FIELDS)
    assert str(info.value) == f"params: unknown key '{key}' (did you mean '{meant}'?)"


def test_a_renamed_key_is_named_by_the_first_stage() -> None:
    params = tiny()
    params["shard"]["seg_point"] = params["shard"].pop("seg_points")
    with pytest.raises(ParamError, match=r"^params: unknown key 'shard.seg_point' \(did you mean 'shard.seg_points'\?\)$"):
        validate(params, SYNTH_FIELDS)
    with pytest.raises(ParamError, match="missing key 'shard.seg_points'"):
        validate(params, SHARD_FIELDS)


@pytest.mark.parametrize("stage", STAGE_NAMES)
def test_every_stage_rejects_an_unknown_key_anywhere(stage: str, tmp_path: Path) -> None:
    params = tiny()
    params["grasp"]["mesh_set"] = [{"folder": "meshes", "scale": 0.001}]
    with pytest.raises(ParamError) as info:
        run_stage_entry(stage, params, tmp_path)
    assert str(info.value) == "params: unknown key 'grasp.mesh_set' (did you mean 'grasp.mesh_sets'?)"


def test_mesh_set_entries_and_several_unknown_keys() -> None:
    params = tiny()
    params["grasp"]["mesh_sets"] = [{"folder": "a", "scale": 0.001, "name": "mine"}, {"folder": "b", "scal": 0.01}]
    params["zzz"] = {"x": 1}
    with pytest.raises(ParamError) as info:
        check_keys(params)
    assert str(info.value) == (
        "params: unknown keys 'grasp.mesh_sets[1].scal' (did you mean 'grasp.mesh_sets[1].scale'?), 'zzz'"
    )
    del params["zzz"]
    params["grasp"]["mesh_sets"][1] = {"folder": "b", "scale": 0.01}
    validate(params, params_schema.GRASP)


def test_unknown_key_check_accepts_the_fields_it_is_given() -> None:
    validate({"a": {"n": 1}}, [Field("a.n", "int")])
    with pytest.raises(ParamError, match=r"^params: unknown key 'a.m' \(did you mean 'a.n'\?\)$"):
        validate({"a": {"n": 1, "m": 2}}, [Field("a.n", "int")])


def test_duplicate_keys_are_rejected_with_their_line(tmp_path: Path) -> None:
    path = tmp_path / "params.yaml"
    path.write_text("seed: 0\nrender:\n  views: 16\n  distance: 0.6\n  views: 8\n")
    with pytest.raises(ParamError) as info:
        load_params(path)
    assert str(info.value) == f"{path}: duplicate key 'render.views' on line 5 (first on line 3)"
    path.write_text("seed: 0\nrender: {camera: {fx: 1.0, fx: 2.0}}\nseed: 1\n")
    with pytest.raises(ParamError, match=r"duplicate key '(seed|render.camera.fx)' on line [23]"):
        load_params(path)
    path.write_text("grasp:\n  mesh_sets:\n    - {folder: a, folder: b}\n")
    with pytest.raises(ParamError, match=r"duplicate key 'grasp.mesh_sets\[0\].folder' on line 3"):
        load_params(path)
    # YAML merge keys keep their meaning: the explicit key overrides the merged one.
    path.write_text("base: &b {x: 1, y: 2}\nother:\n  <<: *b\n  x: 3\n")
    assert load_params(path)["other"] == {"x": 3, "y": 2}
