"""Clutter scenes: the upright pose, the packed and pile layouts (deterministic, no
interpenetration, at rest on the table, packed objects standing), parking and snapshots."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from dsq.clutter.layouts import LayoutSettings, lay_out, tipping_angle, upright_rotation
from dsq.clutter.scene import ClutterObject, build_clutter_scene, render_depth
from dsq.objects.primitives import Primitive, primitive_dsq
from dsq.seeding import rng_for
from dsq.shape.surface import dsq_mesh
from dsq.sim.collision import geometry_from_parts
from dsq.sim.perception import noise_free
from dsq.trials.trial import trial_scene_config


def primitive_object(name: str, kind: str, **size: float) -> ClutterObject:
    """A one-part clutter object (a box or cylinder of ``size``, m) with a mass of 0.1 kg."""
    part = primitive_dsq(Primitive(kind, size))
    mesh = dsq_mesh(part, 8)
    return ClutterObject(name, "test", name, geometry_from_parts([part]), np.asarray(mesh.vertices),
                         np.asarray(mesh.faces), [part], 0.1)


def _objects() -> list[ClutterObject]:
    # A flat box (its own z is its shortest side), a tall can, a cube and a small box.
    return [primitive_object("flat_box", "box", sx=0.10, sy=0.04, sz=0.06),
            primitive_object("can", "cylinder", radius=0.03, height=0.14),
            primitive_object("cube", "box", sx=0.05, sy=0.05, sz=0.05),
            primitive_object("brick", "box", sx=0.06, sy=0.03, sz=0.03)]


def _laid_out(layout: str, seed: int = 3):
    settings = LayoutSettings()
    objects = _objects()
    scene = build_clutter_scene(objects, trial_scene_config(), settings.wall_box() if layout == "pile" else None)
    on = lay_out(scene, layout, rng_for(seed, "test-layout"), settings)
    return scene, on, settings


def test_upright_stands_an_object_on_its_tallest_stable_side() -> None:
    box = primitive_object("b", "box", sx=0.10, sy=0.04, sz=0.06)  # z is neither longest nor standing-tallest
    rot = upright_rotation(box.vertices, box.faces)
    extents = np.ptp(box.vertices @ rot.T, axis=0)
    assert extents[2] == pytest.approx(0.10, abs=1e-6)  # 10 cm tall on its 4 x 6 cm end: tips at 22°
    stick = primitive_object("s", "box", sx=0.03, sy=0.03, sz=0.2)  # on its end it tips at 8.5°
    rot = upright_rotation(stick.vertices, stick.faces)
    assert np.ptp(stick.vertices @ rot.T, axis=0)[2] == pytest.approx(0.03, abs=1e-6)  # it lies down
    ball = primitive_object("o", "ellipsoid", ax=0.03, ay=0.03, az=0.03)  # stands nowhere: its own frame
    assert np.allclose(upright_rotation(ball.vertices, ball.faces), np.eye(3))
    # The tipping angle of a cube on a face: 45°; of the same cube balanced on an edge: 0.
    cube = primitive_object("q", "box", sx=0.05, sy=0.05, sz=0.05)
    assert tipping_angle(cube.vertices, np.zeros(3)) == pytest.approx(math.pi / 4, abs=0.05)  # edges rounded
    turn = np.array([[1, 0, 0], [0, math.cos(0.785398), -math.sin(0.785398)], [0, math.sin(0.785398), math.cos(0.785398)]])
    assert tipping_angle(cube.vertices @ turn.T, np.zeros(3)) < math.radians(3.0)  # the rounded edge: a sliver


@pytest.mark.parametrize("layout", ["packed", "pile"])
def test_a_layout_is_deterministic_at_rest_on_the_table_and_without_interpenetration(layout: str) -> None:
    scene, on, settings = _laid_out(layout)
    again, on_again, _ = _laid_out(layout)
    assert on == on_again and len(on) >= 3
    assert np.array_equal(scene.data.qpos, again.data.qpos)  # bit-identical: the same seed, the same scene
    assert scene.penetration() < 0.002  # MuJoCo's soft contacts sink a fraction of a millimetre
    area = settings.area_box(scene.config.table_top)
    for i in on:
        assert np.linalg.norm(scene.velocity(i)[:3]) < 0.01
        assert scene.on_table(i, area)
        assert scene.world_vertices(i)[:, 2].min() > scene.config.table_top - 0.002
    if layout == "packed":  # every object stands on the table itself, upright
        for i in on:
            assert scene.world_vertices(i)[:, 2].min() < scene.config.table_top + 0.002
            obj = scene.objects[i]
            wanted = upright_rotation(obj.vertices, obj.faces)
            up = wanted.T @ np.array([0.0, 0.0, 1.0])  # the object axis that should point up
            assert float(scene.pose(i)[:3, :3] @ up @ [0.0, 0.0, 1.0]) > math.cos(math.radians(5.0))
        heights = {scene.objects[i].name: np.ptp(scene.world_vertices(i)[:, 2]) for i in on}
        assert heights["flat_box"] == pytest.approx(0.10, abs=0.003) and heights["can"] == pytest.approx(0.14, abs=0.003)
        # Side by side: no two footprints overlap, and neighbours are a few centimetres apart.
        boxes = [(scene.world_vertices(i)[:, :2].min(axis=0), scene.world_vertices(i)[:, :2].max(axis=0)) for i in on]
        for a in range(len(boxes)):
            for b in range(a + 1, len(boxes)):
                gap = np.maximum(boxes[b][0] - boxes[a][1], boxes[a][0] - boxes[b][1]).max()
                assert gap > 0.01
    else:  # the walls are gone
        assert not scene.walls_up and np.all(scene.model.geom_contype[scene.wall_geoms] == 0)


def test_parking_takes_an_object_out_and_a_snapshot_restores_the_scene_exactly() -> None:
    scene, on, settings = _laid_out("packed")
    saved = scene.snapshot()
    scene.park(on[0])
    mujoco.mj_forward(scene.model, scene.data)
    view = render_depth(scene, noise_free(), np.random.default_rng(0), settings.area_box(0.0))
    assert on[0] not in set(view.owner.ravel().tolist()) and set(on[1:]) <= set(view.owner.ravel().tolist())
    scene.step(200)
    assert np.allclose(scene.pose(on[0])[:3, 3], [5.0 + on[0], 5.0, 2.0], atol=1e-6)  # it floats where it was put
    scene.restore(saved)
    scene.step(100)
    first = scene.data.qpos.copy()
    scene.restore(saved)
    scene.step(100)
    assert np.array_equal(first, scene.data.qpos) and scene.active.all()
