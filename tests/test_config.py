"""Params loading and validation, profiles, atomic writes, seeding."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from dsq.atomic import atomic_dir, atomic_file, save_png, write_json
from dsq.config import Field, ParamError, load_params, validate
from dsq.data.sharding import FIELDS as SHARD_FIELDS
from dsq.objects.synthesis import FIELDS as SYNTH_FIELDS
from dsq.profile import available, use
from dsq.render.settings import FIELDS as RENDER_FIELDS
from dsq.train.fitting import FIELDS as FIT_FIELDS
from dsq.train.segmentation import FIELDS as SEG_FIELDS
from dsq.seeding import rng_for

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
    target.mkdir()
    (target / "a").write_text("old")
    with pytest.raises(RuntimeError):
        with atomic_dir(target) as tmp:
            (tmp / "b").write_text("half")
            raise RuntimeError("interrupted")
    assert sorted(p.name for p in target.iterdir()) == ["a"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]
    with atomic_dir(target) as tmp:
        (tmp / "b").write_text("new")
    assert sorted(p.name for p in target.iterdir()) == ["b"]


def test_rng_for_is_keyed_and_stable() -> None:
    a = rng_for(0, "synth", "mug", 3).random(4)
    assert np.array_equal(a, rng_for(0, "synth", "mug", 3).random(4))
    assert not np.array_equal(a, rng_for(0, "synth", "mug", 4).random(4))
    assert not np.array_equal(a, rng_for(1, "synth", "mug", 3).random(4))
