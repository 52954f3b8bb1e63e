"""The training loop's resume, the batching, and the two-network fitting variant."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from dsq.shape.primitive import DSQ
from dsq.shape.surface import sample_surface
from dsq.train.datasets import FitData, balanced_weights, epoch_batches
from dsq.train.fitting import members, predict, train_member
from dsq.train.loop import LoopConfig, run_epochs
from dsq.train.settings import TrainFitSettings


def _regression(seed: int = 0) -> tuple[torch.nn.Module, torch.optim.Optimizer, torch.Tensor, torch.Tensor]:
    torch.manual_seed(seed)
    model = torch.nn.Sequential(torch.nn.Linear(3, 8), torch.nn.Dropout(0.2), torch.nn.Linear(8, 1))
    x = torch.randn(64, 3)
    return model, torch.optim.SGD(model.parameters(), lr=0.05), x, x.sum(-1, keepdim=True)


def _run(checkpoint: Path | None, epochs: int, fail_at: int | None = None) -> dict:
    model, optimiser, x, y = _regression()

    def batches(epoch: int) -> list[np.ndarray]:
        if fail_at is not None and epoch == fail_at:
            raise KeyboardInterrupt  # the run is killed while this epoch starts
        return epoch_batches(64, 16, np.random.default_rng(epoch))

    def step(idx: np.ndarray) -> float:
        loss = torch.nn.functional.mse_loss(model(x[idx]), y[idx])
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
        return float(loss.detach())

    def validate() -> dict[str, float]:
        return {"val_loss": float(torch.nn.functional.mse_loss(model(x), y))}

    config = LoopConfig(epochs, "val_loss", False, checkpoint, identity={"test": 1}, progress=False)
    result = run_epochs(model, optimiser, None, batches, step, validate, config)
    return {"state": result.best_state, "history": result.history}


def test_resumed_run_equals_uninterrupted_run(tmp_path: Path) -> None:
    reference = _run(None, 5)
    checkpoint = tmp_path / "ck.pt"
    with pytest.raises(KeyboardInterrupt):
        _run(checkpoint, 5, fail_at=3)
    resumed = _run(checkpoint, 5)
    assert [r["val_loss"] for r in resumed["history"]] == [r["val_loss"] for r in reference["history"]]
    for k, v in reference["state"].items():
        assert torch.equal(v, resumed["state"][k])
    assert reference["history"][-1]["val_loss"] < reference["history"][0]["val_loss"]


def test_checkpoint_of_other_settings_is_not_resumed(tmp_path: Path) -> None:
    checkpoint = tmp_path / "ck.pt"
    _run(checkpoint, 2)
    model, optimiser, _, _ = _regression()
    config = LoopConfig(3, "val_loss", False, checkpoint, identity={"test": 2}, progress=False)
    calls = []
    run_epochs(model, optimiser, None, lambda e: calls.append(e) or [], lambda b: 0.0, lambda: {"val_loss": 1.0}, config)
    assert calls == [0, 1, 2]  # started from scratch


def test_epoch_batches() -> None:
    rng = np.random.default_rng(0)
    batches = epoch_batches(10, 4, rng)
    assert sorted(np.concatenate(batches).tolist()) == list(range(10)) and [len(b) for b in batches] == [4, 4, 2]
    assert [len(b) for b in epoch_batches(9, 4, rng)] == [4, 4]  # a lone last sample is dropped
    labels = np.array(["a"] * 90 + ["b"] * 10)
    drawn = np.concatenate(epoch_batches(100, 50, rng, balanced_weights(labels), count=4000))
    assert abs((drawn >= 90).mean() - 0.5) < 0.05  # the rare label is drawn half the time
    assert len(np.concatenate(epoch_batches(100, 10, rng, count=30))) == 30


def _fit_data(families: list[tuple[str, DSQ]], per: int = 4) -> FitData:
    rng = np.random.default_rng(1)
    points, surface, params, pose, labels = [], [], [], [], []
    for label, dsq in families:
        for _ in range(per):
            s, n = sample_surface(dsq, 300, rng)
            visible = s[n @ np.array([0.0, -1.0, 0.3]) > 0][:64]
            points.append(np.resize(visible, (64, 3)))
            surface.append(s[:128])
            params.append(dsq.params)
            pose.append(dsq.pose)
            labels.append(label)
    f32 = lambda a: torch.tensor(np.stack(a), dtype=torch.float32)  # noqa: E731
    return FitData(f32(points), f32(surface), f32(params), f32(pose), np.array(labels), np.array(["o"] * len(labels)),
                   np.tile(np.eye(4), (len(labels), 1, 1)))


def test_two_network_variant_trains_both_members_and_picks_by_score() -> None:
    cfg = {"widths": [8, 8], "k": 6, "embedding": 16, "head": [16], "epochs": 1, "samples_per_epoch": 0,
           "batch_size": 4, "lr": 1e-3, "weight_decay": 0.0, "z_weight": 0.1, "relative_loss": True,
           "balance": True, "networks": "two", "augment_scale": 0.1, "val_iou_resolution": 8, "device": "cpu"}
    settings = TrainFitSettings.from_params({"seed": 0, "shard": {"fit_points": 64, "upsample_noise": 0.0},
                                             "train_fit": cfg})
    assert set(members(settings.networks)) == {"straight", "bent"} and members("one").keys() == {"all"}
    data = _fit_data([
        ("cylinder", DSQ.from_named(label="cylinder", a1=0.02, a2=0.02, a3=0.05, e1=0.1, e2=1)),
        ("truncated_torus", DSQ.from_named(label="truncated_torus", a1=0.01, a2=0.01, a3=0.06, e1=0.1, e2=1, b=20)),
    ])
    nets = {}
    for name, spec in members(settings.networks).items():
        nets[name], curve = train_member(name, spec, settings, data, data, torch.device("cpu"), None, False)
        assert curve and curve[0]["member"] == name
    assert not nets["straight"].bending and nets["bent"].bending
    params, pose, chosen = predict(nets, data.points, 4, torch.device("cpu"))
    assert params.shape == (len(data), 8) and set(chosen) <= {"straight", "bent"}
    assert (params[np.flatnonzero(chosen == "straight"), 6] == 0).all()


def test_data_fingerprint_tells_data_apart() -> None:
    from dsq.train.datasets import fingerprint

    a = torch.zeros(4, 3)
    b = a.clone()
    b[2, 1] = 1e-6
    assert fingerprint(a) == fingerprint(a.clone()) and fingerprint(a) != fingerprint(b)
    assert fingerprint(a) != fingerprint(a.reshape(3, 4))
