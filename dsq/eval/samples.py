"""The evaluation's test samples: every test-split object seen from a few of its rendered
views, chosen at random from the seed (thesis §4.3: the same samples for every method).

A sample is the raw partial cloud of one view, in the object's mesh frame, exactly as stage
``render`` wrote it (sensor noise included, no resampling): each method resamples it the way
it needs.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dsq.errors import DsqError
from dsq.objects.table import read_object_table
from dsq.render.store import read_views
from dsq.seeding import rng_for
from dsq.shape.primitive import DSQ, primitives_from_json


class EvaluationInputError(DsqError):
    """Missing or inconsistent inputs of stage ``evaluate`` (one-line message)."""


@dataclass
class EvalSample:
    """One (object, view) test sample.

    ``points`` (n, 3) float64 partial cloud in the mesh frame; ``labels`` (n,) int64 true part
    index of each point; ``camera`` (3,) the optical centre in the mesh frame; ``mesh`` the
    repository-relative path of the ground-truth mesh; ``parts`` the true DSQs (mesh frame).
    """

    sample_id: str
    object_id: str
    cls: str
    view: int
    points: np.ndarray
    labels: np.ndarray
    camera: np.ndarray
    mesh: str
    parts: list[DSQ]


def pick_views(seed: int, object_id: str, available: list[int], count: int) -> list[int]:
    """``count`` distinct views (sorted) of ``available``, drawn from the seed and the object id
    alone, so adding objects or methods never changes another object's views."""
    rng = rng_for(seed, "evaluate-views", object_id)
    take = min(count, len(available))
    return sorted(int(v) for v in rng.choice(np.asarray(sorted(available)), size=take, replace=False))


def test_samples(objects_dir: Path, views_dir: Path, seed: int, views_per_object: int,
                 split: str = "test") -> list[EvalSample]:
    """The samples of every object of ``split`` (the test split unless told: ``val`` is for
    tuning), in object-table order, then view order."""
    rows = read_object_table(objects_dir, ("object_id", "class", "split", "parts", "mesh"))
    samples = []
    for row in rows:
        if row["split"] != split:
            continue
        path = Path(views_dir) / f"{row['object_id']}.parquet"
        if not path.is_file():
            raise EvaluationInputError(f"views of {split} object {row['object_id']} not found: {path}")
        views = {v.view: v for v in read_views(path)}
        parts = primitives_from_json(row["parts"])
        for index in pick_views(seed, row["object_id"], list(views), views_per_object):
            v = views[index]
            samples.append(EvalSample(
                sample_id=f"{row['object_id']}/v{index:02d}", object_id=row["object_id"], cls=row["class"],
                view=index, points=v.points.astype(np.float64), labels=v.labels.astype(np.int64),
                camera=v.camera_centre.copy(), mesh=row["mesh"], parts=parts))
    if not samples:
        raise EvaluationInputError(f"no {split}-split objects with views in {objects_dir} / {views_dir}")
    return samples
