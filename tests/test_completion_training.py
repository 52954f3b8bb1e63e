"""The completion network's training set, batches, model file and occupancy field."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from dsq.completion.completer import Completer
from dsq.completion.data import DOMAIN, MeshSource, build_set
from dsq.completion.net import CompletionNet
from dsq.completion.training import occupancy_iou, turn_batch
from dsq.config import load_params
from dsq.nets.model_file import ModelError, save_model
from dsq.render.settings import RenderSettings
from tests.conftest import ROOT


def test_turned_views_keep_the_table_relation() -> None:
    rng = np.random.default_rng(0)
    normal = torch.tensor([[0.2, -0.9, 0.3]]) / torch.tensor([[0.2, -0.9, 0.3]]).norm()
    table = torch.cat([normal, torch.tensor([[0.4, 1.0]])], dim=1).repeat(3, 1)
    queries = torch.from_numpy(rng.normal(size=(3, 50, 3))).float()
    points = torch.from_numpy(rng.normal(size=(3, 20, 3))).float()
    angle, mirror = torch.tensor([0.3, -2.0, 1.0]), torch.tensor([False, True, True])
    p2, t2, q2 = turn_batch(points, table, queries, angle, mirror)
    before = (queries * table[:, None, :3]).sum(-1) + table[:, None, 3]
    after = (q2 * t2[:, None, :3]).sum(-1) + t2[:, None, 3]
    torch.testing.assert_close(before, after, atol=1e-5, rtol=0)  # every point keeps its height
    torch.testing.assert_close(q2.norm(dim=-1), queries.norm(dim=-1))  # an orthogonal map
    torch.testing.assert_close(q2[..., 2], queries[..., 2])  # about the viewing axis
    torch.testing.assert_close(p2[0], points[0] @ torch.tensor([[np.cos(0.3), np.sin(0.3), 0], [-np.sin(0.3), np.cos(0.3), 0],
                                                                  [0, 0, 1.0]]).float(), atol=1e-6, rtol=0)


def test_occupancy_iou_closed_form() -> None:
    logits = torch.tensor([[1.0, 1.0, -1.0, -1.0, 1.0]])
    inside = torch.tensor([[1.0, 0.0, 1.0, 0.0, 1.0]])
    assert occupancy_iou(logits, inside) == pytest.approx(2 / 4)


@pytest.fixture(scope="module")
def render() -> RenderSettings:
    return RenderSettings.from_params(load_params(ROOT / "profiles" / "tiny.yaml"))


def test_training_set_is_deterministic_and_labelled(render: RenderSettings) -> None:
    sources = [MeshSource("random_urdfs", 100), MeshSource("random_urdfs", 101)]
    a = build_set(sources, views=2, points=64, queries=128, seed=3, render=render)
    b = build_set(sources, views=2, points=64, queries=128, seed=3, render=render)
    for field in ("points", "table", "queries", "inside", "mesh"):
        np.testing.assert_array_equal(getattr(a, field), getattr(b, field))
    assert a.points.shape == (4, 64, 3) and a.queries.shape == (4, 128, 3)
    np.testing.assert_array_equal(a.table[:, 4], [0.0, 1.0, 0.0, 1.0])  # free pose, then on the table
    assert 0.05 < a.inside.mean() < 0.8  # near-surface queries land on both sides
    uniform = a.queries[:, :64]
    assert np.all((uniform >= DOMAIN[0]) & (uniform <= DOMAIN[1]))


def test_model_file_round_trip_and_a_wrong_kind(tmp_path: Path) -> None:
    torch.manual_seed(0)
    net = CompletionNet(16, 16, 16, 1)
    config = {"point_width": 16, "code": 16, "width": 16, "blocks": 1, "input_points": 32}
    save_model(tmp_path / "complete.pt", "completion", config, {"net": net.state_dict()}, {})
    loaded = Completer.load(tmp_path / "complete.pt")
    x = torch.randn(1, 32, 3)
    code = torch.zeros(1, 5)
    q = torch.randn(1, 10, 3)
    torch.testing.assert_close(loaded.net(x, code, q), net(x, code, q))
    save_model(tmp_path / "other.pt", "fitting", config, {"net": net.state_dict()}, {})
    with pytest.raises(ModelError, match="not a dsq completion model"):
        Completer.load(tmp_path / "other.pt")


def test_occupancy_is_carved_and_cut_at_the_table(tmp_path: Path) -> None:
    """A network that says 'inside' everywhere leaves exactly what the view and the table allow."""
    from dsq.estimate.table import TablePlane

    net = CompletionNet(8, 8, 8, 1)
    with torch.no_grad():
        for p in net.parameters():
            p.zero_()
        net.out.bias.fill_(10.0)
    config = {"point_width": 8, "code": 8, "width": 8, "blocks": 1, "input_points": 64}
    save_model(tmp_path / "c.pt", "completion", config, {"net": net.state_dict()}, {})
    completer = Completer.load(tmp_path / "c.pt")
    u, v = np.meshgrid(np.linspace(-0.03, 0.03, 25), np.linspace(0.0, 0.06, 25))
    front = np.column_stack([np.full(u.size, 0.5), u.ravel(), v.ravel()])  # a wall facing the camera at x = 0.5
    completion = completer.complete(front, np.array([0.0, 0.0, 0.03]), TablePlane(np.array([0.0, 0.0, 1.0]), 0.0))
    queries = np.array([[0.52, 0.0, 0.03], [0.45, 0.0, 0.03], [0.52, 0.0, -0.01], [0.52, 0.2, 0.03], [3.0, 0.0, 0.03]])
    # behind the wall: inside; in front: seen empty; under the table: cut; beside: seen empty; far: off the domain
    np.testing.assert_array_equal(completion.occupancy(queries), [True, False, False, False, False])
    lo, hi = completion.bounds()
    assert lo[0] >= 0.49 and hi[2] <= 0.2 and lo[2] >= -0.01


def test_shadows_lie_on_the_table_and_are_flagged() -> None:
    from dsq.completion.net import with_shadows

    points = torch.randn(2, 7, 3)
    normal = torch.tensor([0.0, -0.6, 0.8])
    table = torch.stack([torch.cat([normal, torch.tensor([0.3, 1.0])]), torch.zeros(5)])
    x = with_shadows(points, table)
    assert x.shape == (2, 14, 4)
    torch.testing.assert_close(x[0, :7, :3], points[0])
    torch.testing.assert_close(x[0, 7:, :3] @ normal + 0.3, torch.zeros(7), atol=1e-6, rtol=0)  # on the plane
    torch.testing.assert_close((x[0, 7:, :3] - points[0]) @ torch.tensor([1.0, 0.0, 0.0]), torch.zeros(7))  # straight down
    assert x[0, :7, 3].eq(0).all() and x[0, 7:, 3].eq(1).all()
    torch.testing.assert_close(x[1, 7:, :3], points[1])  # no table: the points again, flagged 0
    assert x[1, :, 3].eq(0).all()


def test_local_features_closed_form_and_invariant_to_the_augmentation() -> None:
    from dsq.completion.net import local_features

    points = torch.tensor([[[0.0, 0.0, 0.0], [1.0, 0.0, 0.5], [0.0, 2.0, -0.5]]])
    table = torch.tensor([[0.0, -1.0, 0.0, 0.3, 1.0]])  # the plane y = 0.3, "up" along −y
    queries = torch.tensor([[[0.0, 0.0, 0.7], [1.0, 0.1, 0.2]]])
    f = local_features(points, queries, table, 2)
    assert f.shape == (1, 2, 6)
    # query 0: straight behind point 0 by 0.7, then point 1 one unit across, 0.2 behind it
    torch.testing.assert_close(f[0, 0], torch.tensor([0.0, 1.0, 0.7, 0.2, 0.7, 0.3]))
    # query 1: 0.1 across from point 1 and 0.3 in front of it; nearest 3-D distance √0.1
    torch.testing.assert_close(f[0, 1, [0, 2, 4, 5]], torch.tensor([0.1, -0.3, 0.1 ** 0.5, 0.2]))
    # without a table the height is 0
    assert float(local_features(points, queries, torch.zeros(1, 5), 2)[0, 0, -1]) == 0.0
    # turning and mirroring the view (the training's augmentation) leaves every feature alone
    rng = torch.Generator().manual_seed(3)
    cloud, q = torch.randn(2, 40, 3, generator=rng), torch.randn(2, 30, 3, generator=rng)
    codes = torch.tensor([[0.0, -1.0, 0.0, 0.4, 1.0], [0.0, 0.0, 0.0, 0.0, 0.0]])
    turned = turn_batch(cloud, codes, q, torch.tensor([0.7, -2.0]), torch.tensor([True, False]))
    torch.testing.assert_close(local_features(*turned[:1], turned[2], turned[1], 8), local_features(cloud, q, codes, 8))


def test_a_network_with_local_features_round_trips_and_reads_its_neighbours(tmp_path: Path) -> None:
    torch.manual_seed(1)
    net = CompletionNet(16, 16, 16, 1, local_k=4)
    config = {"point_width": 16, "code": 16, "width": 16, "blocks": 1, "local_k": 4, "input_points": 32}
    save_model(tmp_path / "complete.pt", "completion", config, {"net": net.state_dict()}, {})
    loaded = Completer.load(tmp_path / "complete.pt")
    assert loaded.net.local_k == 4
    x, code, q = torch.randn(1, 32, 3), torch.zeros(1, 5), torch.randn(1, 10, 3)
    torch.testing.assert_close(loaded.net(x, code, q), net(x, code, q))
    # moving one visible point changes the logits of the queries near it, through the features
    moved = x.clone()
    moved[0, 0] += 0.5
    assert not torch.allclose(net.decode(net.encode(x, code), q, moved, code), net(x, code, q))
