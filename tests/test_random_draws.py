"""Every random draw comes from ``dsq.seeding.rng_for`` (docs/ARCHITECTURE.md): no module
builds a numpy generator of its own, and the estimators draw from the params seed they are
given, not from a fixed one."""

from __future__ import annotations

import ast

import numpy as np
import pytest

from dsq.seeding import rng_for
from tests.conftest import ROOT

#: The one module that builds generators, and the one that seeds the global ones of torch
#: and numpy for training from the params seed (torch has no generator to pass around).
ALLOWED = {"dsq/seeding.py", "dsq/train/runtime.py"}
FORBIDDEN = {"default_rng", "RandomState", "Generator", "seed", "rand", "randn", "randint", "random", "choice",
             "normal", "uniform", "permutation", "shuffle"}


def _np_random_calls(source: str) -> list[str]:
    """Calls of ``np.random.<name>`` / ``numpy.random.<name>`` for the names above."""
    found = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) and node.func.attr in FORBIDDEN:
            owner = node.func.value
            if isinstance(owner, ast.Attribute) and owner.attr == "random" and isinstance(owner.value, ast.Name) \
                    and owner.value.id in ("np", "numpy"):
                found.append(f"line {node.lineno}: np.random.{node.func.attr}")
    return found


def test_the_scan_finds_a_generator_built_by_hand() -> None:
    assert _np_random_calls("import numpy as np\nrng = np.random.default_rng(0)\n") == ["line 2: np.random.default_rng"]
    assert _np_random_calls("rng.normal(size=3)\nx = np.random.Generator\n") == []  # drawing from a given one


def test_no_module_builds_its_own_generator() -> None:
    found = {}
    for path in sorted((ROOT / "dsq").rglob("*.py")):
        name = path.relative_to(ROOT).as_posix()
        calls = _np_random_calls(path.read_text())
        if calls and name not in ALLOWED:
            found[name] = calls
    assert not found, f"draw from dsq.seeding.rng_for instead: {found}"


def test_the_view_evidence_draws_from_its_seed() -> None:
    from dsq.estimate.visibility import view_evidence

    points = rng_for(3, "cloud").normal(size=(500, 3)) * 0.02 + np.array([0.0, 0.0, 0.5])
    camera = np.zeros(3)
    a, b = view_evidence(points, camera, seed=0), view_evidence(points, camera, seed=0)
    c = view_evidence(points, camera, seed=1)
    assert np.array_equal(a.observed, b.observed)
    assert not np.array_equal(a.observed, c.observed)


def test_the_recogniser_draws_from_the_params_seed(monkeypatch: pytest.MonkeyPatch) -> None:
    """Recogniser.load(…, seed) keys its resampling by that seed (it used to be 0 whatever the
    params said)."""
    from dsq.estimate import recognition

    seeds = []

    def spy(seed: int, *keys: int | str) -> np.random.Generator:
        seeds.append(seed)
        return rng_for(seed, *keys)

    monkeypatch.setattr(recognition, "rng_for", spy)
    recogniser = recognition.Recogniser.load(ROOT / "dsq" / "weights", "cpu", seed=11)
    points = rng_for(0, "cloud").normal(size=(400, 3)) * 0.03
    recogniser.recognise(points)
    assert seeds and set(seeds) == {11}


def test_the_estimates_follow_the_seed_and_the_stream() -> None:
    """A method's resampling is keyed by the seed, the caller's stream and the cloud's key."""
    from dsq.config import load_params
    from dsq.data.resample import resample
    from dsq.estimate.methods import CloudEstimates, EstimateSettings

    params = load_params(ROOT / "profiles" / "tiny.yaml")
    settings = EstimateSettings.from_params(params)
    points = rng_for(0, "cloud").normal(size=(3000, 3)) * 0.03

    def draw(seed: int, stream: str, key: tuple) -> np.ndarray:
        other = EstimateSettings(**{**settings.__dict__, "seed": seed})
        return CloudEstimates(points, None, other, None, stream, key).resampled(points, 64, "optim")

    base = draw(0, "evaluate", ("s1",))
    assert np.array_equal(base, draw(0, "evaluate", ("s1",)))
    # The key layout: rng_for(seed, "<stream>-<tag>", *key).
    expected = resample(points, 64, rng_for(0, "evaluate-optim", "s1"), settings.upsample_noise)[0]
    assert np.array_equal(base, expected)
    for changed in (draw(1, "evaluate", ("s1",)), draw(0, "grasp", ("s1",)), draw(0, "evaluate", ("s2",))):
        assert not np.array_equal(base, changed)
