"""The Bullet replay of a trial's executed grasp: MuJoCo's verdicts, and one real trial
replayed end to end."""

from __future__ import annotations

import numpy as np
import pytest

from dsq.objects.primitives import Primitive, primitive_dsq
from dsq.shape.surface import dsq_mesh
from dsq.sim.collision import geometry_from_parts
from dsq.trials.engine_agreement import HELD, mujoco_verdict, replay_trial
from dsq.trials.trial import run_trial
from tests.test_trials_trial import _settings, _true_parts_perception


@pytest.mark.parametrize("success, stage, verdict", [
    (True, None, HELD), (False, "missed_bin", HELD), (False, "slipped_on_lift", "slipped_on_lift"),
    (False, "dropped_in_transit", "dropped_in_transit"), (False, "no_grasp", None), (False, "unreachable", None),
    (False, "collision_on_approach", None),
])
def test_mujocos_verdict_follows_the_failure_stage(success: bool, stage: str | None, verdict: str | None) -> None:
    assert mujoco_verdict(success, stage) == verdict


def test_a_held_box_is_held_in_bullet_too() -> None:
    part = primitive_dsq(Primitive("box", {"sx": 0.05, "sy": 0.06, "sz": 0.08}))
    geometry, settings = geometry_from_parts([part]), _settings(0.3)
    result = run_trial(geometry, np.asarray(dsq_mesh(part, 8).vertices), [part], "gt", np.random.default_rng(3),
                       settings, _true_parts_perception, None)
    assert result.success and result.chosen is not None and result.chosen["opening"] > result.chosen["width"]
    assert replay_trial(geometry, settings, result.settled_pose, result.chosen) == HELD
