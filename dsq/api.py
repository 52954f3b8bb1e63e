"""Recognition and grasping from Python, with the networks loaded once.

    from dsq.api import load

    model = load()                                    # --models' rule: data/models, else the shipped weights
    dsqs = model.recognise(points, viewpoint=camera)  # points (n, 3) metres, camera (3,) same frame
    grasps = model.grasp(points, viewpoint=camera, table=[0, 0, 1, -0.72])

:meth:`Dsq.recognise_many` recognises several clouds (a frame's segments) in one batch.
:meth:`Dsq.recognise` and :meth:`Dsq.grasp` run the steps of ``python -m dsq recognise`` and
``python -m dsq grasp`` (:func:`dsq.cli.check_for_recognise`, :func:`~dsq.cli.check_for_grasp`,
:func:`~dsq.cli.estimate`, :func:`~dsq.cli.plan`): the same checks, outlier filter, estimate
and planner call, so the results equal the commands' JSON for the same points, viewpoint, table
and models. :meth:`Dsq.scene` runs :func:`dsq.scene.pipeline.run_scene` on a depth frame.

Bad input raises a :class:`~dsq.errors.DsqError` whose message is one line: the cloud's
(:class:`dsq.cloud.io.CloudError`, naming it "point cloud"), the viewpoint's against the cloud,
the table's (:class:`dsq.estimate.table.TablePlaneError`, the command's messages) and
:class:`InputError` for an argument of the wrong form. Missing model files raise
``FileNotFoundError``. What the command prints as notes (outliers removed, a table the refinement
does not use) goes to the ``dsq.api`` logger at INFO.

Importing this module loads neither torch nor open3d: :func:`load` imports torch, the first
cloud open3d (its outlier filter).
"""

from __future__ import annotations

import logging
import numbers
from pathlib import Path
from typing import TYPE_CHECKING, Any, Sequence

import numpy as np

from dsq.cli import (
    CheckedCloud,
    check_for_grasp,
    check_for_recognise,
    choose_models,
    estimate,
    estimate_many,
    plan,
)
from dsq.cloud.io import check_points
from dsq.errors import DsqError
from dsq.estimate.table import TablePlane, TablePlaneError

if TYPE_CHECKING:  # torch, the planner's libraries and the scene's load only where they are used
    from dsq.estimate.recognition import Recogniser
    from dsq.grasp.planner import Grasp
    from dsq.render.camera import Intrinsics
    from dsq.scene.pipeline import SceneResult
    from dsq.shape.primitive import DSQ

__all__ = ["DEVICES", "ORIGIN", "Dsq", "InputError", "load"]

#: The default viewpoint, as the command's: a depth camera's own frame has the sensor at the origin.
ORIGIN: tuple[float, float, float] = (0.0, 0.0, 0.0)
#: What ``device`` may be (``--device``): CUDA when present, the CPU, or CUDA required.
DEVICES: tuple[str, ...] = ("auto", "cpu", "cuda")

_LOG = logging.getLogger(__name__)


class InputError(DsqError):
    """An argument of :mod:`dsq.api` of the wrong form; the message is one line naming it."""


def _three(value: Any, name: str, what: str) -> np.ndarray:
    """``value`` as (3,) finite float64; :class:`InputError` naming ``name`` otherwise."""
    try:
        array = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError(f"{name} must be {what}, got a {type(value).__name__}") from None
    if array.shape != (3,):
        raise InputError(f"{name} must be {what}, got shape {array.shape}")
    if not np.all(np.isfinite(array)):
        raise InputError(f"{name} must be {what}, got {array.tolist()}")
    return array


def _viewpoint(value: Any) -> np.ndarray | None:
    return None if value is None else _three(value, "viewpoint", "three finite numbers x,y,z or None")


def _normal(value: Any) -> np.ndarray:
    """The unit normal (3,) of ``table_normal`` (None: up, (0, 0, 1)), as ``--table-normal``."""
    values = _three((0.0, 0.0, 1.0) if value is None else value, "table_normal", "three finite numbers x,y,z")
    if np.linalg.norm(values) < 1e-9:
        raise InputError(f"table_normal must not be zero, got {values.tolist()}")
    return values / np.linalg.norm(values)


def _table(value: Any) -> TablePlane | None:
    """``table`` as a plane: a :class:`TablePlane`, four numbers a, b, c, d, or None."""
    if value is None or isinstance(value, TablePlane):
        return value
    try:
        values = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise TablePlaneError(f"table plane must be a TablePlane or four finite numbers a,b,c,d, "
                              f"got a {type(value).__name__}") from None
    return TablePlane.from_array(values)


def _count(value: Any, name: str) -> int:
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < 1:
        raise InputError(f"{name} must be an integer >= 1, got {value!r}")
    return int(value)


def _noted(checked: CheckedCloud, which: str = "") -> CheckedCloud:
    """``checked``, its notes logged (the command prints them on stderr), each after ``which``
    (e.g. ``"cloud 2: "`` when several clouds are checked at once)."""
    if checked.removed:
        _LOG.info("%sremoved %d of %d points as outliers", which, checked.removed, checked.read)
    if checked.unused_support is not None:
        _LOG.info("%sthe refinement does not use the table: %s", which, checked.unused_support)
    return checked


class Dsq:
    """The loaded networks and what the estimates need; make one with :func:`load`.

    ``recogniser`` the :class:`~dsq.estimate.recognition.Recogniser`, ``models`` the folder its
    files came from and ``models_reason`` why that one (``--models``, trained by ``dvc repro``,
    or shipped), ``seed`` the seed of every random draw. One object serves any number of calls;
    a call's result depends only on its arguments, the models and the seed.
    """

    def __init__(self, recogniser: Recogniser, models: Path, models_reason: str) -> None:
        self.recogniser = recogniser
        self.models = models
        self.models_reason = models_reason
        self._completer: Any = None

    @property
    def seed(self) -> int:
        """The seed of the estimate's random draws and of the planner's samples."""
        return self.recogniser.seed

    def __repr__(self) -> str:
        return f"Dsq(models={str(self.models)!r}, device={str(self.recogniser.device)!r}, seed={self.seed})"

    def recognise(self, points: np.ndarray, viewpoint: np.ndarray | tuple[float, float, float] | None = ORIGIN,
                  table: TablePlane | np.ndarray | None = None, *, remove_outliers: bool = True) -> list[DSQ]:
        """The DSQs of the object seen as ``points`` (n, 3) metres, in their frame, as
        ``python -m dsq recognise`` estimates them.

        ``viewpoint`` (3,) is where the sensor was in that frame (default the origin, a depth
        camera's own frame; None skips the refinement against the view, as ``--viewpoint
        none``). ``table`` is the plane the object rests on: a :class:`TablePlane` or (4,)
        a, b, c, d of n·x + d = 0, n pointing up (``--table``); None: no table. Statistical
        outliers are removed unless ``remove_outliers`` is False (``--keep-outliers``).
        """
        plane = _table(table)
        checked = check_for_recognise(check_points(points), _viewpoint(viewpoint), plane,
                                      remove_outliers=remove_outliers)
        if plane is not None and checked.viewpoint is None:
            _LOG.info("the table is not used without a viewpoint: it constrains the refinement only")
        return estimate(self.recogniser, _noted(checked))

    def recognise_many(self, clouds: Sequence[np.ndarray],
                       viewpoint: np.ndarray | tuple[float, float, float] | None = ORIGIN,
                       table: TablePlane | np.ndarray | None = None, *,
                       remove_outliers: bool = True) -> list[list[DSQ]]:
        """:meth:`recognise` of several objects seen by one sensor in one frame (``clouds``,
        each (n_i, 3) metres, e.g. the segments of one depth frame), with the same
        ``viewpoint``, ``table`` and ``remove_outliers`` for each. Every cloud is checked before
        any is estimated; the networks and the refinement then take them in one batch
        (:meth:`dsq.estimate.recognition.Recogniser.recognise_many`), which costs little more
        than one cloud. Each cloud's DSQs are those :meth:`recognise` gives it to float32
        rounding (the batch sums in another order), not bit for bit."""
        plane, sensor = _table(table), _viewpoint(viewpoint)
        checked = [_noted(check_for_recognise(check_points(points), sensor, plane, remove_outliers=remove_outliers),
                          f"cloud {k}: ") for k, points in enumerate(clouds)]
        if plane is not None and sensor is None:
            _LOG.info("the table is not used without a viewpoint: it constrains the refinement only")
        return estimate_many(self.recogniser, checked) if checked else []

    def grasp(self, points: np.ndarray, viewpoint: np.ndarray | tuple[float, float, float] | None = ORIGIN,
              table: TablePlane | np.ndarray | None = None, max_grasps: int = 20, *,
              table_normal: np.ndarray | None = None, remove_outliers: bool = True) -> list[Grasp]:
        """At most ``max_grasps`` collision-free Panda grasps of the object seen as ``points``
        (n, 3), best first, in their frame (:class:`dsq.grasp.planner.Grasp`: ``pose`` (4, 4),
        ``width``, ``score``, …), as ``python -m dsq grasp`` plans them; empty when nothing fits
        the hand.

        ``viewpoint``, ``table`` and ``remove_outliers`` as in :meth:`recognise`; the grasps keep
        the hand clear of ``table``. Without one, the plane with the upward ``table_normal``
        (3,) (default (0, 0, 1), ``--table-normal``) through the lowest point bounds the grasps,
        and the refinement uses it only where the viewpoint is above it.
        """
        if table is not None and table_normal is not None:
            raise InputError("give table or table_normal, not both")
        plane, normal = _table(table), _normal(table_normal)
        count = _count(max_grasps, "max_grasps")
        checked = _noted(check_for_grasp(check_points(points), _viewpoint(viewpoint), plane, normal,
                                         remove_outliers=remove_outliers))
        return plan(checked, estimate(self.recogniser, checked), count, self.seed)

    def complete(self, points: np.ndarray, viewpoint: np.ndarray | tuple[float, float, float] = ORIGIN,
                 table: TablePlane | np.ndarray | None = None, *, remove_outliers: bool = True) -> Any:
        """The class-agnostic completion of the object seen as ``points`` (n, 3) from
        ``viewpoint`` (3,), resting on ``table`` where it is known (as in :meth:`recognise`): a
        :class:`dsq.completion.completer.ShapeCompletion`, whose ``occupancy(queries)`` ((m, 3)
        → (m,) bool) says which points the object fills. The network (``complete.pt`` of the
        models folder) is loaded on the first call; a folder without one is one
        :class:`~dsq.nets.model_file.ModelError` line."""
        from dsq.completion.completer import Completer

        plane = _table(table)
        sensor = _viewpoint(viewpoint)
        if sensor is None:
            raise InputError("the completion needs the viewpoint the cloud was seen from")
        checked = _noted(check_for_recognise(check_points(points), sensor, plane, remove_outliers=remove_outliers))
        if self._completer is None:
            self._completer = Completer.load(self.models / "complete.pt")
        return self._completer.complete(checked.points, checked.viewpoint, checked.table, self.seed)

    def scene(self, depth: np.ndarray, intrinsics: Intrinsics, camera_pose: np.ndarray | None = None,
              max_grasps: int = 20, creases: bool = True) -> SceneResult:
        """Every object on the table in one depth frame, with its DSQs and grasps ranked together
        (:func:`dsq.scene.pipeline.run_scene`): ``depth`` (H, W) metres, camera-frame z (0, NaN or
        inf: no return), ``intrinsics`` a :class:`dsq.render.camera.Intrinsics` of W × H pixels,
        ``camera_pose`` (4, 4) camera-to-robot (results in the robot's frame; None: the camera's),
        at most ``max_grasps`` grasps per object; ``creases`` False parts the objects at depth
        jumps only (a lone object's handle stays on it; objects that touch merge)."""
        from dsq.scene.pipeline import run_scene

        return run_scene(depth, intrinsics, self.recogniser, camera_pose=camera_pose,
                         max_grasps=_count(max_grasps, "max_grasps"), seed=self.seed, creases=bool(creases))


def load(models: str | Path | None = None, device: str = "auto", seed: int = 0) -> Dsq:
    """The networks of ``models`` (a folder with ``seg.pt`` and ``fit.pt``), loaded once.

    None chooses as the command line does: ``data/models`` (relative to the working folder)
    when ``dvc repro`` has trained them there, else the weights shipped in ``dsq/weights``.
    ``device``: one of :data:`DEVICES`. ``seed`` seeds every random draw (the command line
    uses 0). ``FileNotFoundError`` when a model file is missing; a
    :class:`~dsq.errors.DsqError` (one line) for a model file that cannot be used.
    """
    if device not in DEVICES:
        raise InputError(f"device must be one of {', '.join(DEVICES)}, got {device!r}")
    if isinstance(seed, bool) or not isinstance(seed, numbers.Integral):
        raise InputError(f"seed must be an integer, got {seed!r}")
    folder, reason = choose_models(None if models is None else Path(models))
    from dsq.estimate.recognition import Recogniser

    return Dsq(Recogniser.load(folder, device, int(seed)), folder, reason)
