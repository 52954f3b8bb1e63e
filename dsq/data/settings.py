"""The typed settings of stage ``shard``: a frozen dataclass built from the params by
:func:`dsq.params_schema.build_settings`, after the stage's fields are validated; the driver
(:func:`dsq.data.sharding.run_shard_stage`) builds it once and hands it to its worker jobs.
Every value comes from the profile: none has a default here.

Kept free of numpy and pyarrow, so that a stage can reject a bad profile before loading them.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from dsq import params_schema
from dsq.config import validate
from dsq.params_schema import build_settings, from_key

__all__ = ["SampleSettings", "ShardSettings"]


@dataclass(frozen=True)
class SampleSettings:
    """What one view's samples are made with (:mod:`dsq.data.samples`): the counts and the
    noise of the ``shard`` section (:meth:`ShardSettings.samples`)."""

    seg_points: int
    fit_points: int
    surface_points: int
    fit_min_points: int
    upsample_noise: float
    composite_parts: bool


@dataclass(frozen=True)
class ShardSettings:
    """The ``shard`` section and the top-level ``seed``: points per segmentation cloud, per
    fitting cloud and per ground-truth surface, the fewest visible points of a part that
    gives a fitting sample, whether composites' parts give fitting samples, rows per Parquet
    shard, the upsampling noise, and the worker processes."""

    seg_points: int
    fit_points: int
    surface_points: int
    fit_min_points: int
    composite_parts: bool
    rows_per_shard: int
    upsample_noise: float
    workers: int
    seed: int = from_key(params_schema.SEED.key)

    @classmethod
    def from_params(cls, params: dict[str, Any]) -> ShardSettings:
        """Validate the stage's fields (:data:`dsq.params_schema.SHARD`) and build the
        settings; :class:`~dsq.config.ParamError` (one line, naming the key) if not."""
        validate(params, params_schema.SHARD)
        return build_settings(cls, params, "shard")

    def samples(self) -> SampleSettings:
        """What one view's samples are made with (:mod:`dsq.data.samples`); also written to
        the stage's ``summary.json``."""
        return SampleSettings(
            seg_points=self.seg_points,
            fit_points=self.fit_points,
            surface_points=self.surface_points,
            fit_min_points=self.fit_min_points,
            upsample_noise=self.upsample_noise,
            composite_parts=self.composite_parts,
        )
