"""The ``render`` parameters: schema, cross-field checks, and the validated settings object.

Kept free of open3d so that a stage can reject a bad profile before loading the renderer.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from dsq import params_schema
from dsq.config import Field, ParamError, validate
from dsq.params_schema import build_settings, from_key
from dsq.render.camera import Intrinsics

__all__ = ["FIELDS", "RenderSettings"]

#: The parameters this stage reads (validated at stage start).
FIELDS: list[Field] = params_schema.RENDER


@dataclass(frozen=True)
class RenderSettings:
    """Validated ``render`` parameters plus the top-level seed: the camera's ``intrinsics``
    (``render.camera``), views per object, camera distance (m), noise scale, the fewest points
    a kept view has, worker processes."""

    intrinsics: Intrinsics = from_key("render.camera")
    views: int
    distance: float
    noise_scale: float
    min_points: int
    workers: int
    seed: int = from_key(params_schema.SEED.key)

    @classmethod
    def from_params(cls, params: dict[str, Any]) -> RenderSettings:
        """Validate ``params`` (the whole params mapping) and build the render settings;
        raises :class:`ParamError` with a one-line message naming the key."""
        validate(params, FIELDS)
        settings = build_settings(cls, params, "render")
        cam = settings.intrinsics
        for c, size in (("cx", "width"), ("cy", "height")):
            if not 0.0 <= getattr(cam, c) <= getattr(cam, size):
                raise ParamError(f"params: 'render.camera.{c}' = {getattr(cam, c)!r} must lie in "
                                 f"[0, {size} = {getattr(cam, size)}]")
        return settings
