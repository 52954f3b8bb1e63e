"""Model files: ``data/models/<name>.pt`` = weights + the config that builds them + metrics."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch

from dsq.atomic import atomic_file

FORMAT_VERSION = 1


def save_model(path: Path, kind: str, config: dict[str, Any], states: dict[str, dict], metrics: dict[str, Any]) -> None:
    """Write a model file atomically; ``states`` maps member names to state dicts (CPU)."""
    payload = {
        "format": FORMAT_VERSION,
        "kind": kind,
        "config": config,
        "states": {name: {k: v.detach().cpu() for k, v in s.items()} for name, s in states.items()},
        "metrics": metrics,
    }
    with atomic_file(path) as tmp:
        torch.save(payload, tmp)


def load_payload(path: Path, kind: str) -> dict[str, Any]:
    """Read a model file and check its kind; ``ValueError`` with one line otherwise."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: model file not found (run `dvc repro` to train it)")
    payload = torch.load(path, map_location="cpu", weights_only=False)
    if not isinstance(payload, dict) or payload.get("kind") != kind or payload.get("format") != FORMAT_VERSION:
        raise ValueError(f"{path}: not a dsq {kind} model (format {FORMAT_VERSION})")
    return payload
