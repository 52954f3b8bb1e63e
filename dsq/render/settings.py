"""The ``render`` parameters: schema, cross-field checks, and the validated settings object.

Kept free of open3d so that a stage can reject a bad profile before loading the renderer.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from dsq import params_schema
from dsq.config import Field, ParamError, lookup, validate
from dsq.render.camera import Intrinsics

#: The parameters this stage reads (validated at stage start).
FIELDS: list[Field] = params_schema.RENDER


@dataclass(frozen=True)
class RenderSettings:
    """Validated ``render`` parameters plus the top-level seed."""

    intrinsics: Intrinsics
    views: int
    distance: float
    noise_scale: float
    min_points: int
    workers: int
    seed: int

    @classmethod
    def from_params(cls, params: dict[str, Any]) -> "RenderSettings":
        """Validate ``params`` (the whole params mapping) and extract the render settings;
        raises :class:`ParamError` with a one-line message naming the key."""
        validate(params, FIELDS)
        cam = lookup(params, "render.camera")
        for c, size in (("cx", "width"), ("cy", "height")):
            if not 0.0 <= cam[c] <= cam[size]:
                raise ParamError(
                    f"params: 'render.camera.{c}' = {cam[c]!r} must lie in [0, {size} = {cam[size]}]"
                )
        r = params["render"]
        return cls(
            Intrinsics.from_params(cam),
            int(r["views"]),
            float(r["distance"]),
            float(r["noise_scale"]),
            int(r["min_points"]),
            int(r["workers"]),
            int(params["seed"]),
        )
