"""The test-time turns of ``benchmarks.completion_levers``: the completion's probability averaged
over turned and mirrored copies of the view."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from benchmarks.completion_levers import turned_probability
from dsq.completion.completer import Completer
from dsq.completion.data import DOMAIN
from dsq.completion.net import CompletionNet
from dsq.estimate.table import TablePlane
from dsq.nets.model_file import save_model


def _completer(tmp_path: Path, always_inside: bool = False) -> Completer:
    torch.manual_seed(2)
    net = CompletionNet(16, 16, 16, 1, local_k=4)
    if always_inside:
        with torch.no_grad():
            for p in net.parameters():
                p.zero_()
            net.out.bias.fill_(10.0)
    config = {"point_width": 16, "code": 16, "width": 16, "blocks": 1, "local_k": 4, "input_points": 48}
    save_model(tmp_path / "complete.pt", "completion", config, {"net": net.state_dict()}, {})
    return Completer.load(tmp_path / "complete.pt")


def _view() -> tuple[np.ndarray, np.ndarray, TablePlane]:
    rng = np.random.default_rng(4)
    points = rng.normal(size=(200, 3)) * [0.03, 0.02, 0.01] + [0.5, 0.0, 0.05]
    return points, np.array([0.0, 0.0, 0.4]), TablePlane(np.array([0.0, 0.0, 1.0]), 0.0)


def test_one_turn_is_the_stage_probability(tmp_path: Path) -> None:
    points, camera, table = _view()
    completion = _completer(tmp_path).complete(points, camera, table)
    queries = points + np.random.default_rng(5).normal(scale=0.02, size=points.shape)
    np.testing.assert_allclose(turned_probability(completion, queries, 1), completion.probability(queries),
                               rtol=0, atol=1e-6)


def test_two_turns_average_the_view_and_its_mirror(tmp_path: Path) -> None:
    """Turn 0 is the view itself, turn 1 the view mirrored in the frame's x: the mean of the two
    decodings, computed here by hand."""
    points, camera, table = _view()
    completion = _completer(tmp_path).complete(points, camera, table)
    queries = points[:50] + 0.01
    local = torch.from_numpy(completion.frame.to_frame(queries).astype(np.float32))[None]
    assert bool(np.all((local.numpy() > DOMAIN[0]) & (local.numpy() < DOMAIN[1])))
    code_table = torch.from_numpy(completion.frame.table_code)[None].float()
    flip = torch.tensor([-1.0, 1.0, 1.0])
    mirrored_table = code_table.clone()
    mirrored_table[:, 0] *= -1.0
    net = completion.net
    with torch.no_grad():
        plain = torch.sigmoid(net.decode(net.encode(completion.inputs, code_table), local, completion.inputs,
                                         code_table))[0]
        inputs = completion.inputs * flip
        mirrored = torch.sigmoid(net.decode(net.encode(inputs, mirrored_table), local * flip, inputs,
                                            mirrored_table))[0]
    np.testing.assert_allclose(turned_probability(completion, queries, 2), ((plain + mirrored) / 2).numpy(),
                               rtol=0, atol=1e-6)


def test_an_always_inside_network_stays_inside_under_every_turn(tmp_path: Path) -> None:
    points, camera, table = _view()
    completion = _completer(tmp_path, always_inside=True).complete(points, camera, table)
    queries = np.vstack([points[:20], [[50.0, 0.0, 0.0]]])  # the last lies off the network's domain
    for turns in (1, 3, 8):
        p = turned_probability(completion, queries, turns)
        assert p[-1] == 0.0
        np.testing.assert_allclose(p[:-1], 1.0, atol=1e-4)
