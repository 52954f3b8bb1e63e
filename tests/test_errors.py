"""One error root: every error class dsq defines derives from DsqError; stages and the command
line turn a DsqError into one line and exit status 2, and let anything else (a bug) through."""

from __future__ import annotations

import importlib
import inspect
import pkgutil
from pathlib import Path

import pytest

import dsq
from dsq.errors import DsqError

STAGES = ("synth", "render", "shard", "train_seg", "train_fit", "evaluate", "grasp", "clear_table", "report")


def _dsq_modules() -> list[str]:
    return [m.name for m in pkgutil.walk_packages(dsq.__path__, "dsq.") if not m.name.endswith("__main__")]


def test_every_error_class_derives_from_the_root() -> None:
    found = {}
    for name in _dsq_modules():
        module = importlib.import_module(name)
        for cls_name, cls in inspect.getmembers(module, inspect.isclass):
            # Warning categories (e.g. dsq.grasp.planner.HeavyObjectWarning) are not errors:
            # they are filtered with the warnings module, never raised at a user.
            if cls.__module__ == name and issubclass(cls, Exception) and not issubclass(cls, Warning) \
                    and not cls_name.startswith("_"):
                found[f"{name}.{cls_name}"] = cls
    assert len(found) >= 18, sorted(found)
    strays = [n for n, c in found.items() if not issubclass(c, DsqError)]
    assert not strays, f"not under DsqError: {strays}"


@pytest.mark.parametrize("stage", STAGES)
def test_every_stage_exits_2_with_one_line_on_bad_input(stage: str, tmp_path: Path, capsys) -> None:
    main = importlib.import_module(f"stages.{stage}").main
    bad = tmp_path / "params.yaml"
    bad.write_text("seed: -1\n")
    assert main(["--params", str(bad)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: ") and "\n" not in err
    assert main(["--params", str(tmp_path / "missing.yaml")]) == 2


def test_a_generation_failure_is_exit_2_and_a_bug_keeps_its_traceback(monkeypatch, tmp_path: Path, capsys) -> None:
    import stages.synth
    from dsq.objects.synthesis import SynthError
    from tests.conftest import ROOT

    def fails(*_args, **_kwargs):
        raise SynthError("synth: could not generate box-0000 in 11 attempts")

    monkeypatch.setattr(stages.synth, "run_synth_stage", fails)
    assert stages.synth.main(["--params", str(ROOT / "params.yaml"), "--out", str(tmp_path / "o")]) == 2
    assert capsys.readouterr().err.strip() == "error: synth: could not generate box-0000 in 11 attempts"

    def bug(*_args, **_kwargs):
        raise ValueError("a coding bug")

    monkeypatch.setattr(stages.synth, "run_synth_stage", bug)
    with pytest.raises(ValueError, match="a coding bug"):
        stages.synth.main(["--params", str(ROOT / "params.yaml"), "--out", str(tmp_path / "o")])


def test_the_command_line_lets_a_bug_through(monkeypatch, tmp_path: Path) -> None:
    import numpy as np

    from dsq import cli

    cloud = tmp_path / "c.npy"
    np.save(cloud, np.random.default_rng(0).normal(size=(500, 3)) * 0.03)

    def bug(_args):
        raise KeyError("a coding bug")

    monkeypatch.setattr(cli, "recognise_command", bug)
    with pytest.raises(KeyError):
        cli.main(["recognise", str(cloud)])
    assert cli.main(["grasp", str(cloud), "--max-grasps", "0"]) == 2
