"""Every stage's params schema in one place, cheap to import (no numpy, torch, open3d, mujoco).

Each stage validates its own :class:`~dsq.config.Field` list from here, and
:func:`dsq.config.validate` checks the whole params file's keys against :data:`KNOWN_KEYS`,
so a typo anywhere stops the first stage that runs, before any expensive work.

The typed settings of the stages (frozen dataclasses in the packages that own each stage)
are built here too, by :func:`build_settings`: it is the one place that reads params keys.

The choices below repeat constants of the heavy modules (object classes, grasp methods, the
optimisation baseline's start count); ``tests/test_config.py`` keeps them equal.
"""

from __future__ import annotations

import dataclasses
import types
import typing
from collections.abc import Mapping, Sequence
from typing import Any, TypeVar

from dsq.fields import Field, ParamError, lookup

#: ``dsq.objects.synthesis.CLASSES``: the six primitive families, then the six composites.
CLASSES: tuple[str, ...] = (
    "box", "cylinder", "ellipsoid", "cone", "truncated_cone", "truncated_torus",
    "bottle", "mug", "screwdriver", "padlock", "hammer", "dumbbell",
)
#: ``dsq.estimate.optimisation.MAX_STARTS``: starts of the gradient-descent baseline.
MAX_OPTIM_STARTS = 6
DEVICES: tuple[str, ...] = ("auto", "cpu", "cuda")
#: How a training stage starts: one process, or re-executed under torchrun
#: (``dsq.train.distributed.relaunch``; docs/recognition.md, "Data-parallel training").
LAUNCHERS: tuple[str, ...] = ("single", "torchrun")

#: The one top-level seed, the same range for every stage (numpy and torch seeds both fit).
SEED = Field("seed", "int", 0, 2**31 - 1)

SYNTH: list[Field] = [
    SEED,
    Field("synth.classes", "list", choices=CLASSES),
    Field("synth.objects_per_class", "int", 1, 9999),
    Field("synth.splits.train", "float", 0.0, 1.0),
    Field("synth.splits.val", "float", 0.0, 1.0),
    Field("synth.splits.test", "float", 0.0, 1.0),
    Field("synth.max_regenerations", "int", 0, 1000),
    # Objects of the training-only class "composition" (dsq.objects.compositions); 0: none.
    Field("synth.compositions", "int", 0, 99_999),
    # Below 24 segments a polygonal circle loses over 1 % of its area and the meshes stop
    # matching their DSQs; above 256 the meshes grow with no visible gain.
    Field("synth.circle_segments", "int", 24, 256),
]

RENDER: list[Field] = [
    SEED,
    Field("render.views", "int", 1, 64),
    Field("render.distance", "float", 0.2, 3.0),
    Field("render.camera.width", "int", 1, 8192),
    Field("render.camera.height", "int", 1, 8192),
    Field("render.camera.fx", "float", 1.0, 1e5),
    Field("render.camera.fy", "float", 1.0, 1e5),
    Field("render.camera.cx", "float", 0.0, 8192),
    Field("render.camera.cy", "float", 0.0, 8192),
    Field("render.noise_scale", "float", 0.0, 10.0),
    Field("render.min_points", "int", 1, 10_000_000),
    Field("render.workers", "int", 1, 64),
]

SHARD: list[Field] = [
    SEED,
    Field("shard.seg_points", "int", 64, 20000),
    Field("shard.fit_points", "int", 64, 20000),
    Field("shard.surface_points", "int", 64, 20000),
    Field("shard.fit_min_points", "int", 3, 20000),
    Field("shard.composite_parts", "bool"),
    Field("shard.rows_per_shard", "int", 1, 1_000_000),
    Field("shard.upsample_noise", "float", 0.0, 0.01),
    Field("shard.workers", "int", 1, 64),
]

TRAIN_SEG: list[Field] = [
    SEED,
    Field("train_seg.max_parts", "int", 2, 16),
    Field("train_seg.widths", "ints", 4, 1024),
    Field("train_seg.k", "int", 2, 64),
    Field("train_seg.embedding", "int", 8, 4096),
    Field("train_seg.head", "ints", 4, 4096),
    Field("train_seg.dropout", "float", 0.0, 0.9),
    Field("train_seg.epochs", "int", 1, 10000),
    Field("train_seg.samples_per_epoch", "int", 0, 10_000_000),
    Field("train_seg.batch_size", "int", 2, 4096),
    Field("train_seg.lr", "float", 1e-6, 1.0),
    Field("train_seg.weight_decay", "float", 0.0, 1.0),
    Field("train_seg.augment_scale", "float", 0.0, 0.5),
    Field("train_seg.augment_jitter", "float", 0.0, 0.01),
    Field("train_seg.device", "str", choices=DEVICES),
]

#: ``<stage>.launcher`` of the training stages: optional (left out: ``{kind: single,
#: nproc_per_node: 1}``, which the shipped profiles are), so that ``params.yaml`` and the
#: ``dvc.lock`` of trained models stay as they were. The defaults are those of
#: ``dsq.train.settings.LauncherSettings``, filled in (:func:`with_defaults`) before these
#: fields are checked.
LAUNCHER: dict[str, list[Field]] = {
    stage: [Field(f"{stage}.launcher.kind", "str", choices=LAUNCHERS),
            Field(f"{stage}.launcher.nproc_per_node", "int", 1, 256)]
    for stage in ("train_seg", "train_fit")
}

TRAIN_FIT: list[Field] = [
    SEED,
    Field("train_fit.widths", "ints", 4, 1024),
    Field("train_fit.k", "int", 2, 64),
    Field("train_fit.embedding", "int", 8, 4096),
    Field("train_fit.head", "ints", 4, 4096),
    Field("train_fit.epochs", "int", 1, 10000),
    Field("train_fit.samples_per_epoch", "int", 0, 10_000_000),
    Field("train_fit.batch_size", "int", 2, 4096),
    Field("train_fit.lr", "float", 1e-6, 1.0),
    Field("train_fit.weight_decay", "float", 0.0, 1.0),
    Field("train_fit.z_weight", "float", 0.0, 100.0),
    # Weight of the squareness term (e1, e2 against the ground truth's); 0: the thesis's loss.
    Field("train_fit.shape_weight", "float", 0.0, 100.0),
    Field("train_fit.relative_loss", "bool"),
    Field("train_fit.balance", "bool"),
    Field("train_fit.networks", "str", choices=("one", "two")),
    Field("train_fit.augment_scale", "float", 0.0, 0.5),
    Field("train_fit.val_iou_resolution", "int", 8, 128),
    Field("train_fit.device", "str", choices=DEVICES),
]

#: Stage ``train_complete`` (``dsq.completion.training.TrainCompleteSettings``).
TRAIN_COMPLETE: list[Field] = [
    SEED,
    # The first this many of pybullet_data's random_urdfs 100-999 (000-099 are evaluation's).
    Field("train_complete.urdfs", "int", 0, 900),
    # At most this many of synth's train-split objects (in table order) join them.
    Field("train_complete.max_objects", "int", 0, 1_000_000),
    Field("train_complete.views", "int", 1, 64),
    Field("train_complete.points", "int", 16, 20_000),
    Field("train_complete.queries", "int", 2, 100_000),
    Field("train_complete.batch_size", "int", 1, 4096),
    Field("train_complete.batch_queries", "int", 1, 100_000),
    Field("train_complete.epochs", "int", 1, 10_000),
    Field("train_complete.steps_per_epoch", "int", 1, 1_000_000),
    Field("train_complete.lr", "float", 1e-6, 1.0),
    Field("train_complete.point_width", "int", 4, 4096),
    Field("train_complete.code", "int", 4, 4096),
    Field("train_complete.width", "int", 4, 4096),
    Field("train_complete.blocks", "int", 1, 64),
    # Visible neighbours whose distances the decoder reads per query (0: the shape code alone);
    # at most train_complete.points.
    Field("train_complete.local_k", "int", 0, 64),
    Field("train_complete.workers", "int", 1, 64),
]

#: ``dsq.workers.run_in_workers``'s backends: spawned processes here, or Ray tasks.
BACKENDS: tuple[str, ...] = ("local", "ray")

#: The ``cluster`` section, one for evaluate and grasp: where their jobs run (``backend``) and
#: the Ray cluster's address (``""``: ``$RAY_ADDRESS``, else a local Ray instance). It is no
#: dvc.yaml param of theirs: the backend changes where the results are computed, not what
#: they are (tests/test_workers_ray.py).
CLUSTER: list[Field] = [
    Field("cluster.backend", "str", choices=BACKENDS),
    Field("cluster.address", "str"),
]

#: The grasp planners' rankings (``dsq.grasp.planner.RANKINGS``, which a test holds equal) and
#: the library's default, the thesis's top-down one.
PLANNER_RANKINGS: tuple[str, ...] = ("top_down", "weight_aware", "torque_only")
DEFAULT_PLANNER_RANKING = "top_down"

#: The ``estimate`` section: how the registry's methods estimate shapes
#: (``dsq.estimate.methods.EstimateSettings``), the same in evaluate and in the trials.
ESTIMATE: list[Field] = [
    SEED,
    Field("estimate.upsample_noise", "float", 0.0, 0.01),
    Field("estimate.optim.starts", "int", 1, MAX_OPTIM_STARTS),
    Field("estimate.optim.iterations", "int", 1, 100_000),
    Field("estimate.optim.lr", "float", 1e-6, 1.0),
    Field("estimate.optim.points", "int", 16, 20_000),
    Field("estimate.refine.steps", "int", 1, 100_000),
    Field("estimate.refine.lr", "float", 1e-6, 1.0),
    Field("estimate.visibility.steps", "int", 1, 100_000),
    Field("estimate.visibility.lr", "float", 1e-6, 1.0),
    Field("estimate.visibility.optim_iterations", "int", 1, 100_000),
    Field("estimate.icp.values", "int", 2, 9),
    Field("estimate.icp.refine_top", "int", 0, 100_000),
    Field("estimate.icp.points", "int", 16, 20_000),
    Field("estimate.icp.template_points", "int", 100, 100_000),
    Field("estimate.icp.max_distance", "float", 1e-3, 1.0),
    Field("estimate.icp.fitness_distance", "float", 1e-3, 1.0),
    Field("estimate.icp.iterations", "int", 1, 1000),
]

EVALUATE: list[Field] = [
    *ESTIMATE,
    *CLUSTER,
    # The tables are grouped by the synthesised classes (dvc.yaml: params synth.classes).
    Field("synth.classes", "list", choices=CLASSES),
    Field("evaluate.views_per_object", "int", 1, 64),
    Field("evaluate.iou_resolution", "int", 64, 512),
    Field("evaluate.workers", "int", 1, 64),
    # Primitive samples per batch of the whole-cloud optimisation (one torch batch).
    Field("evaluate.optim_batch", "int", 1, 4096),
    Field("evaluate.external.views_per_mesh", "int", 1, 100),
    # The first this many meshes of dsq.eval.external.EXTERNAL_MESHES (there are 40).
    Field("evaluate.external.meshes", "int", 1, 40),
]

GRASP: list[Field] = [
    *ESTIMATE,
    *CLUSTER,
    Field("grasp.objects", "list"),
    Field("grasp.trials_per_object", "int", 1, 10_000),
    Field("grasp.instances_per_object", "int", 1, 100),
    # Names of the registry's ``trials`` table (dsq/methods.py), checked by the grasp stage's
    # settings so that the registry stays out of every other stage's dependencies.
    Field("grasp.methods", "list"),
    Field("grasp.camera", "str", choices=("fixed", "hand")),
    Field("grasp.workers", "int", 1, 64),
    Field("grasp.grasp_samples", "int", 20, 100_000),
    Field("grasp.max_attempts", "int", 1, 1000),
    Field("grasp.density", "float", 10.0, 20_000.0),
    Field("grasp.log_rate", "float", 1.0, 500.0),
    # The planners' ranking in the trials: top_down (the thesis's) or the weight-aware ones.
    Field("grasp.ranking", "str", choices=PLANNER_RANKINGS),
    # How far (mm) a grasp may back off along its approach to clear the table, the contacts
    # still on the finger pad (dsq.grasp.planner.back_off; 0: not at all).
    Field("grasp.standoff_mm", "float", 0.0, 8.75),
    # Whether the DSQ planner keeps the points an estimate was made from out of the hand
    # (dsq.grasp.selection.UnionGeometry; never for gt).
    Field("grasp.observed_points", "bool"),
    # The trials' cameras render like stage render (dvc.yaml: params render): checked at start
    # here too, not only once the trial workers build their RenderSettings.
    *RENDER[1:],
]

#: ``dsq.clutter.planning.CLUTTER_METHODS``: the clear-the-table benchmark's methods.
CLUTTER_METHODS: tuple[str, ...] = ("dsqnet_vis", "gt", "hull", "obb")
#: ``dsq.clutter.layouts.LAYOUTS``: its scene layouts.
CLUTTER_LAYOUTS: tuple[str, ...] = ("packed", "pile")
#: ``dsq.clutter.runner.POOL_SETS``: the object sets its scenes draw from.
CLUTTER_SETS: tuple[str, ...] = ("thesis", "household")

#: Stage ``clear_table`` (``dsq.clutter.runner.BenchmarkSettings``; docs/clear_table.md).
CLEAR_TABLE: list[Field] = [
    SEED,
    # The layouts run, in this order: packed (standing side by side), pile (dropped into a box).
    Field("clear_table.layouts", "list", choices=CLUTTER_LAYOUTS),
    # Seeded scenes per layout (scene i of packed and scene i of pile are different scenes).
    Field("clear_table.scenes", "int", 1, 10_000),
    # The methods that clear every scene; dsqnet_vis is paired against each of the others.
    Field("clear_table.methods", "list", choices=CLUTTER_METHODS),
    # Distinct objects drawn per scene (at most the pool's size, checked by the settings).
    Field("clear_table.objects", "int", 1, 24),
    # The pool: thesis (the 14 Table 4.3 objects), household (the 10 household meshes).
    Field("clear_table.sets", "list", choices=CLUTTER_SETS),
    # YCB-sized instances of each Table 4.3 object; a scene draws one of them.
    Field("clear_table.instances", "int", 1, 100),
    # Antipodal samples per object of the grasp planners.
    Field("clear_table.grasp_samples", "int", 20, 100_000),
    # The first this many grasps of a round's ranking are tried for reachability.
    Field("clear_table.max_attempts", "int", 1, 1000),
    # A scene's loop ends after this many rounds, ...
    Field("clear_table.max_rounds", "int", 1, 100),
    # ... after this many failed grasps in a row, when a round finds no grasp, or when the table is clear.
    Field("clear_table.max_failures", "int", 1, 100),
    # Worker processes, one scene at a time each (the records do not depend on their number).
    Field("clear_table.workers", "int", 1, 64),
    # The planners' ranking in the rounds (optional: absent, the library's top_down).
    Field("clear_table.ranking", "str", choices=PLANNER_RANKINGS),
]

REPORT: list[Field] = [
    SEED,
    # The galleries of the evaluation's estimates: samples shown per class.
    Field("report.gallery_per_class", "int", 0, 20),
]

#: Stage name → the fields it validates before doing any work.
STAGES: dict[str, list[Field]] = {
    "synth": SYNTH,
    "render": RENDER,
    "shard": SHARD,
    "train_seg": TRAIN_SEG,
    "train_fit": TRAIN_FIT,
    "train_complete": TRAIN_COMPLETE,
    "evaluate": EVALUATE,
    "grasp": GRASP,
    "clear_table": CLEAR_TABLE,
    "report": REPORT,
}

#: Keys that may be left out; the code that reads them checks their values.
OPTIONAL_KEYS: tuple[str, ...] = (
    "profile",  # the profile's name, shown in the report
    "grasp.mesh_sets",  # check_mesh_sets
    # Added after the first profiles; a params file without them keeps its former meaning.
    "synth.compositions",
    "train_fit.shape_weight",
    "evaluate.external.meshes",
    "grasp.ranking",  # the planners' ranking in the trials (dsq.grasp.planner.RANKINGS)
    "grasp.standoff_mm",  # the planners' standoff from the table in the trials (dsq.grasp.planner.back_off)
    "grasp.observed_points",  # the DSQ planner's test of the observed points in the trials
    "clear_table.ranking",  # the planners' ranking in the clear-the-table rounds (dsq.grasp.planner.RANKINGS)
    # The physics sweep of the grasp stage (dsq.trials.sensitivity checks the values).
    "grasp.sensitivity.methods",
    "grasp.sensitivity.trials_per_object",
    "grasp.sensitivity.finger_friction",
    "grasp.sensitivity.pad_radius_mm",
    *(f.key for fields in LAUNCHER.values() for f in fields),  # dsq.train.settings.LauncherSettings
)

#: Keys whose value is a list of mappings → the keys those mappings may have.
ENTRY_KEYS: dict[str, tuple[str, ...]] = {
    "grasp.mesh_sets": ("builtin", "folder", "scale", "name"),
}

#: Every key a params file may hold (leaves; mappings above them are known by prefix).
KNOWN_KEYS: frozenset[str] = frozenset(
    [f.key for fields in STAGES.values() for f in fields] + list(OPTIONAL_KEYS)
)


Settings = TypeVar("Settings")


def seed_of(params: Mapping[str, Any]) -> int:
    """The top-level ``seed`` of ``params`` (validated before), as an int."""
    return int(lookup(params, "seed"))


def profile_of(params: Mapping[str, Any]) -> str:
    """The optional top-level ``profile`` name of ``params`` ("" when absent)."""
    return str(params.get("profile", ""))


def _convert(value: Any, hint: Any, key: str) -> Any:
    """``value`` as the annotated type ``hint`` (int, float, bool, str, tuple[...] or a
    union with None); the value was validated against its :class:`Field` before."""
    origin = typing.get_origin(hint)
    if origin in (typing.Union, types.UnionType):
        if value is None:
            return None
        hint = next(a for a in typing.get_args(hint) if a is not type(None))
        origin = typing.get_origin(hint)
    if origin is tuple:
        inner = typing.get_args(hint)[0]
        return tuple(_convert(v, inner, key) for v in value)
    if hint in (int, float, str, bool):
        return hint(value)
    if hint is Any:
        return value
    raise TypeError(f"build_settings: {key}: unsupported annotation {hint!r}")


def build_settings(cls: type[Settings], params: Mapping[str, Any], section: str, **given: Any) -> Settings:
    """The frozen dataclass ``cls`` read from ``params[section]`` (already validated): each
    field from the key of its name (a :func:`from_key` field from its own dotted key), a field
    whose type is a dataclass from the mapping of its name (recursively), a field with a
    default from it when the key is absent (optional keys), and the ``given`` fields as they
    are (e.g. the top-level ``seed``)."""
    hints = typing.get_type_hints(cls)
    values: dict[str, Any] = {}
    for f in dataclasses.fields(cls):  # type: ignore[arg-type]
        key = f.metadata.get(PARAMS_KEY, f"{section}.{f.name}")  # from_key: a key of its own
        hint = hints[f.name]
        if f.name in given:
            values[f.name] = given[f.name]
        elif dataclasses.is_dataclass(hint):
            values[f.name] = build_settings(hint, params, key)
        else:
            try:
                raw = lookup(params, key)
            except ParamError:
                if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
                    raise
                continue
            values[f.name] = _convert(raw, hint, key)
    return cls(**values)


#: The metadata entry of a settings field that :func:`build_settings` reads from a dotted key
#: of its own instead of ``<section>.<name>`` (:func:`from_key`).
PARAMS_KEY = "dsq.params_key"


def from_key(key: str) -> Any:
    """A settings field (no default) that :func:`build_settings` reads from the dotted ``key``
    of the whole params, not from its section: ``seed: int = from_key("seed")``, or another
    stage's value (``input_points: int = from_key("shard.seg_points")``); a dataclass-typed one
    is built from the mapping at ``key``."""
    return dataclasses.field(metadata={PARAMS_KEY: key})


def with_defaults(cls: type, params: Mapping[str, Any], section: str) -> dict[str, Any]:
    """A copy of ``params`` (itself unchanged) in which every key of ``section`` that is absent
    and that ``cls`` has a default for holds that default, in the sections of nested
    dataclasses too: the params as :func:`build_settings` reads them, so that an optional key
    (``train_seg.launcher.kind``) is validated, with its default, like any other field. A
    value that is not a mapping where one is expected is left for the validation to name."""
    out = dict(params)
    node: dict[str, Any] = out
    *parents, last = section.split(".")
    for part in parents:
        child = node.get(part)
        if not isinstance(child, Mapping):
            return out
        node[part] = dict(child)
        node = node[part]
    node[last] = _filled(cls, node.get(last, {}))
    return out


def _filled(cls: type, node: Any) -> Any:
    """``node`` (the mapping of a ``cls`` section) with the defaults of ``cls``'s absent fields."""
    if not isinstance(node, Mapping):
        return node
    out = dict(node)
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        if PARAMS_KEY in f.metadata:
            continue
        hint = hints[f.name]
        if dataclasses.is_dataclass(hint):
            out[f.name] = _filled(hint, out.get(f.name, {}))  # type: ignore[arg-type]
        elif f.name not in out and f.default is not dataclasses.MISSING:
            out[f.name] = f.default
        elif f.name not in out and f.default_factory is not dataclasses.MISSING:
            out[f.name] = f.default_factory()
    return out


#: Mesh sets that installed packages ship, by the name a ``grasp.mesh_sets`` entry gives.
BUILTIN_MESH_SETS: tuple[str, ...] = ("household",)
#: Trial method names of earlier versions → today's (the same computation, one name everywhere).
RENAMED_METHODS: dict[str, str] = {"sdsfn": "dsqnet_vis", "optim": "seg_optim"}


def check_mesh_sets(params: Mapping[str, Any]) -> list[dict[str, Any]]:
    """``grasp.mesh_sets`` (optional): a list of ``{builtin: household}`` or ``{folder: path,
    scale: number > 0, name: optional plain name}``; :class:`ParamError` naming the entry."""
    from dsq.atomic import OutputError, check_plain_name

    sets = params.get("grasp", {}).get("mesh_sets") or []
    shape = f"{{builtin: {'|'.join(BUILTIN_MESH_SETS)}}} or {{folder: path, scale: number > 0}}"
    if not isinstance(sets, list):
        raise ParamError(f"params: 'grasp.mesh_sets' must be a list of {shape}, got {sets!r}")
    for i, entry in enumerate(sets):
        if isinstance(entry, dict) and set(entry) == {"builtin"}:
            ok = entry["builtin"] in BUILTIN_MESH_SETS
        else:
            scale = entry.get("scale", 1.0) if isinstance(entry, dict) else None
            ok = isinstance(entry, dict) and isinstance(entry.get("folder"), str) and \
                isinstance(scale, (int, float)) and not isinstance(scale, bool) and scale > 0
        if not ok:
            raise ParamError(f"params: 'grasp.mesh_sets[{i}]' must be {shape}, got {entry!r}")
        if "name" in entry:  # it names trial ids and log files: a plain name only
            try:
                check_plain_name(entry["name"], f"params: 'grasp.mesh_sets[{i}].name'")
            except OutputError as exc:
                raise ParamError(str(exc)) from None
    return sets


def check_grasp_methods(methods: Sequence[str], known: Sequence[str]) -> None:
    """Every name of ``grasp.methods`` in ``known`` (the registry's trials methods); a renamed
    one gets its new name in the error."""
    for name in methods:
        if name in RENAMED_METHODS:
            raise ParamError(f"params: 'grasp.methods' has {name!r}, now called {RENAMED_METHODS[name]!r} "
                             f"(the same estimate under the name it has in every table; dsq/methods.py)")
        if name not in known:
            raise ParamError(f"params: 'grasp.methods' has unknown method {name!r}; expected some of "
                             f"{', '.join(known)}")
