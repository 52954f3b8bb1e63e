"""One MCAP file per simulated pick-and-place trial, and its reader (docs/trial_logs.md).

A trial (perceive → recognise → plan → move → grasp → lift → carry → release) is written by
:class:`TrialLogger` as JSON messages with JSON Schemas (message encoding ``json``, schema
encoding ``jsonschema``), so that Foxglove displays it directly:

===================  ========================  ==============================================
topic                schema                    content
===================  ========================  ==============================================
/cloud               foxglove.PointCloud       the observed cloud, world frame, float32 x/y/z
/scene/primitives    foxglove.SceneUpdate      one triangle-list entity per estimated DSQ
/scene/grasps        foxglove.SceneUpdate      candidate grasps (arrows), the chosen one
/tf                  foxglove.FrameTransforms  world → object over time
/log                 foxglove.Log              stage events (and the outcome)
/trial/metadata      dsq.TrialMetadata         seed, params, versions, object, method
/trial/primitives    dsq.Primitives            DESIGN.md §2 JSON list, world frame
/trial/grasps        dsq.Grasps                candidates {pose, width, score}, chosen
/trial/joint_states  dsq.JointState            7 arm joint positions (rad), finger width (m)
/trial/object_pose   dsq.ObjectPose            4×4 object pose in the world frame
/trial/events        dsq.TrialEvent            stage name and message
/trial/outcome       dsq.TrialOutcome          success, failure stage, plan time, durations
===================  ========================  ==============================================

Files are deterministic: the log time of a message is :data:`LOG_EPOCH_NS` plus the simulation
time ``t`` in nanoseconds, the writer adds no wall-clock time, chunks are zstd-compressed
(deterministic for a given zstandard build), so the same inputs give byte-identical files.

Two departures from a literal JSON Schema transcription, both because Foxglove's JSON-schema
parser rejects them: a value that may be null is *omitted* (it is declared with its non-null
type and left out of ``required``), and the 4×4 matrices (``pose``: ``[[4×4]]`` row-major, as in
DESIGN.md §2 and §6) are declared under ``patternProperties`` rather than ``properties``
(Foxglove does not support arrays of arrays; it ignores ``patternProperties``).

The package's modules: ``schema`` (the format's constants, :class:`TrialLogError` and the JSON
Schema of every topic), ``encode`` (value checks and conversions), ``writer``
(:class:`TrialLogger`) and ``reader`` (:func:`read_trial_log`, :class:`TrialLog`).
"""

from dsq.trial_log.encode import package_versions
from dsq.trial_log.reader import JointStates, ObjectPoses, TrialLog, read_trial_log
from dsq.trial_log.schema import (
    ARM_JOINT_NAMES,
    FORMAT,
    LOG_EPOCH_NS,
    MESH_RESOLUTION,
    OBJECT_FRAME,
    REQUIRED_METADATA,
    RESERVED_METADATA,
    STAGES,
    TOPIC_SCHEMAS,
    WORLD_FRAME,
    TrialLogError,
)
from dsq.trial_log.writer import TrialLogger

__all__ = [
    "ARM_JOINT_NAMES",
    "FORMAT",
    "LOG_EPOCH_NS",
    "MESH_RESOLUTION",
    "OBJECT_FRAME",
    "REQUIRED_METADATA",
    "RESERVED_METADATA",
    "STAGES",
    "TOPIC_SCHEMAS",
    "WORLD_FRAME",
    "JointStates",
    "ObjectPoses",
    "TrialLog",
    "TrialLogError",
    "TrialLogger",
    "package_versions",
    "read_trial_log",
]
