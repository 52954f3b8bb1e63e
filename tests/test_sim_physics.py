"""The trials' physical constants: closed forms, and that the compiled scene carries them."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from dsq.sim import panda
from dsq.sim.physics import (
    FINGER_PAD_RADIUS,
    GRIP_FORCE,
    GRIP_SATURATION,
    ROLLING_LEVER_ARM,
    SLIDING_FRICTION,
    TrialPhysics,
    torsional_friction,
)
from dsq.sim.scene import SceneConfig, build_scene


def test_the_torsional_coefficient_is_that_of_a_uniform_pressure_disc() -> None:
    # M = ∫∫ μ p r dA over a disc of radius a with p = N / (π a²): M = (2/3) μ N a.
    a, mu = FINGER_PAD_RADIUS, SLIDING_FRICTION
    r = np.linspace(0.0, a, 200_001)
    torque_per_newton = float(np.trapezoid(mu / (np.pi * a * a) * r * 2 * np.pi * r, r))
    assert torsional_friction(mu) == pytest.approx(torque_per_newton, rel=1e-6)
    assert torsional_friction(0.5) == pytest.approx(2 * 0.5 * 0.008 / 3)


def test_defaults_are_the_sourced_values_and_bad_ones_are_refused() -> None:
    physics = TrialPhysics()
    assert (physics.grip_force, physics.finger_friction, physics.object_friction, physics.rolling) == \
        (70.0, 0.5, 0.5, 0.002) == (GRIP_FORCE, SLIDING_FRICTION, SLIDING_FRICTION, ROLLING_LEVER_ARM)
    with pytest.raises(ValueError, match="grip_force"):
        TrialPhysics(grip_force=200.0)  # above the hand's 140 N maximum
    with pytest.raises(ValueError, match="finger_friction"):
        TrialPhysics(finger_friction=0.0)
    assert physics.pad_radius == FINGER_PAD_RADIUS
    with pytest.raises(ValueError, match="pad_radius"):
        TrialPhysics(pad_radius=0.05)  # larger than the pad itself


def test_the_pad_radius_sets_the_finger_torsion_alone() -> None:
    wide = TrialPhysics(pad_radius=0.010)
    assert wide.finger[1] == pytest.approx(2 * 0.5 * 0.010 / 3)
    assert wide.object == TrialPhysics().object  # the object's own patches are not the pads'


@pytest.mark.parametrize("force", [20.0, 70.0])
def test_the_gripper_servo_squeezes_with_the_set_force(force: float) -> None:
    scene = build_scene(config=SceneConfig(physics=TrialPhysics(grip_force=force)))
    model, data = scene.model, scene.data
    grip = panda.gripper_actuator_id(model)
    np.testing.assert_allclose(model.actuator_forcerange[grip], [-force, force])
    panda.set_configuration(model, data, panda.HOME, 0.04)
    fingers = panda.finger_dof_indices(model)
    for squeeze, expected in ((GRIP_SATURATION, -force), (0.4 * GRIP_SATURATION, -0.4 * force), (0.03, -force)):
        data.ctrl[grip] = 0.04 - squeeze
        mujoco.mj_forward(model, data)
        assert data.actuator_force[grip] == pytest.approx(expected, rel=1e-6), squeeze
        # Each finger joint passes the whole force on (the URDF's 20 N joint effort is lifted).
        np.testing.assert_allclose(data.qfrc_actuator[fingers], [expected, expected], rtol=1e-6)


def test_the_scene_carries_the_friction_of_fingers_and_world() -> None:
    physics = TrialPhysics(finger_friction=0.8, object_friction=0.4, pad_radius=0.005)
    model = build_scene(config=SceneConfig(physics=physics)).model
    fingers = {model.body(b).id for b in panda.FINGER_BODIES}
    finger_geoms = [g for g in range(model.ngeom) if model.geom_bodyid[g] in fingers]
    assert finger_geoms
    for g in finger_geoms:
        np.testing.assert_allclose(model.geom_friction[g], physics.finger)
        assert model.geom_priority[g] == 1  # the finger's friction decides every finger contact
    np.testing.assert_allclose(model.geom_friction[model.geom("table").id], physics.object)
    assert physics.object == pytest.approx((0.4, torsional_friction(0.4), ROLLING_LEVER_ARM))


def test_the_fingers_move_as_one_rack_under_the_full_force() -> None:
    scene = build_scene(config=SceneConfig())
    model, data = scene.model, scene.data
    np.testing.assert_allclose(model.eq_solref[: model.neq], [panda.FINGER_SOLREF] * model.neq)
    panda.set_configuration(model, data, panda.HOME, 0.04)
    # One finger held back by 30 N (as by an object it touched first): the rack keeps both
    # fingers together, so the other does not run ahead and shove the object.
    left, right = panda.finger_dof_indices(model)
    data.ctrl[panda.gripper_actuator_id(model)] = 0.0
    spread = []
    for _ in range(200):
        data.qfrc_applied[left] = 30.0
        mujoco.mj_step(model, data)
        spread.append(abs(data.qpos[panda.finger_qpos_indices(model)[0]] - data.qpos[panda.finger_qpos_indices(model)[1]]))
    assert max(spread) < 1e-3
