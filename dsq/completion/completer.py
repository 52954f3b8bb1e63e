"""Completing one partial cloud with the trained network: an occupancy field.

:meth:`Completer.complete` encodes a cloud once; the :class:`ShapeCompletion` it returns
answers "is this point inside the object?" for any points of the cloud's frame: inside the
network's domain (:data:`dsq.completion.data.DOMAIN`), predicted occupied (probability
> 0.5), not seen empty by the view (:class:`dsq.completion.carving.FreeSpace`), and above the
table where it is known.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from dsq.completion.carving import FreeSpace
from dsq.completion.data import DOMAIN
from dsq.completion.frame import ViewFrame, view_frame
from dsq.completion.net import CompletionNet, build_completion_net
from dsq.estimate.table import TablePlane
from dsq.seeding import rng_for

__all__ = ["Completer", "ShapeCompletion"]

#: Queries per forward pass (bounds the decoder's memory: width × this many floats a layer).
CHUNK = 65_536


@dataclass
class ShapeCompletion:
    """The completion of one cloud (module docstring): ``frame`` the view frame, ``code`` (1, C)
    the network's shape code, ``inputs`` (1, n, 3) the network's input points (view frame),
    ``free`` the view's free space, ``table`` the support plane or None."""

    net: CompletionNet
    frame: ViewFrame
    code: torch.Tensor
    inputs: torch.Tensor
    free: FreeSpace
    table: TablePlane | None = None

    def probability(self, points: np.ndarray) -> np.ndarray:
        """The network's occupancy probability (m,) of ``points`` (m, 3) (cloud frame); 0
        outside its domain."""
        local = self.frame.to_frame(points)
        inside = np.all((local > DOMAIN[0]) & (local < DOMAIN[1]), axis=1)
        out = np.zeros(len(local))
        queries = torch.from_numpy(local[inside].astype(np.float32))
        table_code = torch.from_numpy(self.frame.table_code)[None]
        with torch.no_grad():
            out[inside] = np.concatenate(
                [torch.sigmoid(self.net.decode(self.code, queries[None, i:i + CHUNK], self.inputs, table_code))[0].numpy()
                 for i in range(0, len(queries), CHUNK)] or [np.zeros(0)])
        return out

    def occupancy(self, points: np.ndarray) -> np.ndarray:
        """(m,) bool: ``points`` (m, 3) inside the completed object (module docstring)."""
        points = np.asarray(points, np.float64)
        keep = self.probability(points) > 0.5
        keep &= ~self.free.seen_empty(points)
        if self.table is not None:
            keep &= self.table.height(points) >= 0.0
        return keep

    def bounds(self, resolution: int = 24) -> tuple[np.ndarray, np.ndarray]:
        """Axis-aligned bounds (lo (3,), hi (3,)) of the occupied cells of a ``resolution``³
        grid over the domain, padded by one cell (cloud frame); the observed points' box when
        none is occupied."""
        axes = [np.linspace(DOMAIN[0][i], DOMAIN[1][i], resolution) for i in range(3)]
        grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
        world = self.frame.from_frame(grid)
        occupied = world[self.occupancy(world)]
        if len(occupied) == 0:
            corners = self.frame.from_frame(np.array([[-1.0, -1.0, -1.0], [1.0, 1.0, 1.0]]))
            return corners.min(axis=0), corners.max(axis=0)
        pad = self.frame.scale * float(np.max((DOMAIN[1] - DOMAIN[0]) / (resolution - 1)))
        return occupied.min(axis=0) - pad, occupied.max(axis=0) + pad


@dataclass
class Completer:
    """The trained completion network and the input size it was trained on."""

    net: CompletionNet
    input_points: int

    @classmethod
    def load(cls, path: Path) -> "Completer":
        """Read a completion model file (:mod:`dsq.nets.model_file`: no unpickling; one-line
        :class:`~dsq.nets.model_file.ModelError` for a bad file)."""
        from dsq.nets.model_file import build_checked, load_payload

        payload = load_payload(Path(path), "completion")
        config = payload["config"]
        net = build_checked(lambda: build_completion_net(config), payload["states"]["net"], Path(path))
        net.eval()
        return cls(net, int(config["input_points"]))

    def complete(self, points: np.ndarray, viewpoint: np.ndarray, table: TablePlane | None = None,
                 seed: int = 0) -> ShapeCompletion:
        """The completion of ``points`` (n, 3) seen from ``viewpoint`` (3,), resting on
        ``table`` (same frame) where it is known; the input subsample is drawn from
        ``rng_for(seed, "completion-input")``."""
        points = np.asarray(points, np.float64)
        frame = view_frame(points, viewpoint, table)
        rng = rng_for(seed, "completion-input")
        pick = rng.choice(len(points), self.input_points, replace=len(points) < self.input_points)
        local = torch.from_numpy(frame.to_frame(points[pick]).astype(np.float32))[None]
        with torch.no_grad():
            code = self.net.encode(local, torch.from_numpy(frame.table_code)[None])
        return ShapeCompletion(self.net, frame, code, local, FreeSpace(points, viewpoint, frame.rotation), table)
