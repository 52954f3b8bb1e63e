"""Model files: ``data/models/<name>.pt`` = weights + the config that builds them + metrics.

A model file holds only tensors and plain Python values (dict, list, str, int, float, bool,
None), and is read with ``torch.load(weights_only=True)``: unpickling a file someone hands us
must never run code. Anything else in a file (a pickled object, a corrupt archive, a payload
of the wrong shape) is refused with one :class:`ModelError` line naming the file.
"""

from __future__ import annotations

import io
from pathlib import Path
from typing import Any, Callable

import numpy as np
import torch

from dsq.atomic import atomic_file
from dsq.errors import DsqError

#: 2: tensors and plain values only (format 1 pickled NumPy scalars and needed unpickling).
FORMAT_VERSION = 2

RETRAIN_HINT = "retrain it with `dvc repro train_seg train_fit`"

#: The largest model or checkpoint file read (the shipped ones are a few MB; paper-profile
#: models about 20 MB).
MAX_MODEL_BYTES = 512 << 20
#: The most points a model's config may ask its input to be resampled to (the paper profile
#: uses 3000); a larger value would only allocate.
MAX_INPUT_POINTS = 100_000


class ModelError(DsqError):
    """A model or checkpoint file that cannot be used; the message is one line naming it."""


def to_plain(value: Any, where: str = "payload") -> Any:
    """``value`` with NumPy scalars turned into Python ones; ``TypeError`` naming ``where`` for
    anything that is not a tensor or a plain value (the only types ``weights_only`` loads)."""
    if isinstance(value, np.generic):  # before float: np.float64 is a float subclass, but pickles as NumPy
        return value.item()
    if value is None or isinstance(value, (bool, int, float, str, torch.Tensor)):
        return value
    if isinstance(value, (list, tuple)):
        return [to_plain(v, f"{where}[{i}]") for i, v in enumerate(value)]
    if isinstance(value, dict):
        keys = [k.item() if isinstance(k, np.generic) else k for k in value]  # np.str_ keys pickle as NumPy too
        if not all(isinstance(k, (str, int)) for k in keys):
            raise TypeError(f"{where}: keys must be strings or integers")
        return {k: to_plain(v, f"{where}.{k}") for k, v in zip(keys, value.values())}
    raise TypeError(f"{where}: {type(value).__name__} is not a tensor or a plain Python value")


def save_model(path: Path, kind: str, config: dict[str, Any], states: dict[str, dict], metrics: dict[str, Any]) -> None:
    """Write a model file atomically; ``states`` maps member names to state dicts (CPU)."""
    payload = {
        "format": FORMAT_VERSION,
        "kind": kind,
        "config": to_plain(config, "config"),
        "states": {name: {k: v.detach().cpu() for k, v in s.items()} for name, s in states.items()},
        "metrics": to_plain(metrics, "metrics"),
    }
    write_tensors(payload, path)


def write_tensors(payload: Any, path: Path) -> None:
    """``torch.save`` of ``payload`` to ``path``, atomically and byte-for-byte reproducibly:
    saved to a path, torch names the archive's top folder after the file, which here is a
    temporary name, so the same weights would give different bytes (and DVC hashes) each run."""
    buffer = io.BytesIO()
    torch.save(payload, buffer)
    with atomic_file(path) as tmp:
        tmp.write_bytes(buffer.getvalue())


def safe_load(path: Path, what: str = "model file") -> Any:
    """``torch.load(path, weights_only=True)`` on the CPU, every failure as one :class:`ModelError` line."""
    path = Path(path)
    if not path.is_file():
        raise ModelError(f"{path}: {what} not found")
    if path.stat().st_size > MAX_MODEL_BYTES:
        raise ModelError(f"{path}: {path.stat().st_size >> 20} MiB, larger than any dsq {what} "
                         f"({MAX_MODEL_BYTES >> 20} MiB at most)")
    try:
        return torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # noqa: BLE001 - torch raises assorted types for hostile or broken files
        text = str(exc)
        if "Weights only load failed" in text or "Unsupported global" in text:
            problem = "it holds pickled Python objects, which are not loaded because they could run code"
        else:
            first = text.strip().splitlines()[0] if text.strip() else type(exc).__name__
            problem = f"not a readable torch file ({first[:120]})"
        raise ModelError(f"{path}: {problem}; a dsq {what} holds only tensors and plain values") from None


def load_payload(path: Path, kind: str) -> dict[str, Any]:
    """Read a model file and check its kind and layout; :class:`ModelError` (one line) otherwise."""
    path = Path(path)
    if not path.is_file():
        raise ModelError(f"{path}: model file not found (run `dvc repro` to train it)")
    try:
        payload = safe_load(path)
    except ModelError as exc:
        raise ModelError(f"{exc}; if an older dsq wrote it, {RETRAIN_HINT}") from None
    if not isinstance(payload, dict) or payload.get("kind") != kind:
        raise ModelError(f"{path}: not a dsq {kind} model")
    if payload.get("format") != FORMAT_VERSION:
        raise ModelError(f"{path}: dsq {kind} model of format {payload.get('format')!r}, this dsq reads format "
                         f"{FORMAT_VERSION}; {RETRAIN_HINT}")
    states = payload.get("states")
    layout_ok = (isinstance(payload.get("config"), dict) and isinstance(states, dict) and states
                 and all(isinstance(s, dict) and all(isinstance(t, torch.Tensor) for t in s.values())
                         for s in states.values()))
    if not layout_ok:
        raise ModelError(f"{path}: dsq {kind} model with a malformed payload (config or weights missing)")
    for member, state in states.items():
        for key, tensor in state.items():
            if tensor.is_floating_point() and not bool(torch.isfinite(tensor).all()):
                raise ModelError(f"{path}: weight {member}.{key} holds NaN or infinite values; {RETRAIN_HINT}")
    points = payload["config"].get("input_points")
    if points is not None and (not isinstance(points, int) or isinstance(points, bool)
                               or not 1 <= points <= MAX_INPUT_POINTS):
        raise ModelError(f"{path}: config input_points {points!r} is not an integer in [1, {MAX_INPUT_POINTS}]")
    return payload


#: The recognition networks' model files in a models folder, with their kinds.
RECOGNITION_FILES: tuple[tuple[str, str], ...] = (("seg.pt", "segmentation"), ("fit.pt", "fitting"))
#: The completion network's model file, with its kind.
COMPLETION_FILE: tuple[str, str] = ("complete.pt", "completion")


def check_model_files(models_dir: str | Path, files: tuple[tuple[str, str], ...] = RECOGNITION_FILES) -> None:
    """Read and check every (file name, kind) of ``files`` in ``models_dir`` with
    :func:`load_payload`: a stage calls it before any work, so a missing or unusable model is
    one :class:`ModelError` line and nothing written."""
    for name, kind in files:
        load_payload(Path(models_dir) / name, kind)


def build_checked(build: Callable[[], torch.nn.Module], state: dict[str, torch.Tensor], path: Path) -> torch.nn.Module:
    """The network ``build()`` makes from a model file's config, with ``state`` loaded.

    It is first built on torch's ``meta`` device, which allocates nothing, and its parameter
    shapes are compared with the file's: a config that asks for other (say, huge) widths than
    the weights have is one :class:`ModelError` line, before any memory is spent on it."""
    try:
        with torch.device("meta"):
            probe = build()
    except (KeyError, TypeError, ValueError, AttributeError, RuntimeError) as exc:
        raise ModelError(f"{path}: model config is incomplete or malformed ({type(exc).__name__}: {exc})") from None
    expected = {k: tuple(v.shape) for k, v in probe.state_dict().items()}
    found = {k: tuple(v.shape) for k, v in state.items()}
    if expected != found:
        key = next((k for k in sorted(set(expected) | set(found)) if expected.get(k) != found.get(k)), "?")
        raise ModelError(f"{path}: weights do not fit the network its config describes "
                         f"({key}: config {expected.get(key, 'none')}, file {found.get(key, 'none')})")
    net = build()
    load_weights(net, state, path)
    return net


def load_weights(net: torch.nn.Module, state: dict[str, torch.Tensor], path: Path) -> None:
    """``net.load_state_dict(state)``; a state that does not fit the network is one :class:`ModelError` line."""
    try:
        net.load_state_dict(state)
    except (RuntimeError, KeyError, TypeError) as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise ModelError(f"{path}: weights do not fit the network its config describes ({first[:120]})") from None
