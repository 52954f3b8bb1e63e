"""Scene inputs: depth frames (16-bit PNG, NPY, NPZ, organised PCD), the three intrinsics
layouts and camera poses read back as written; bad files refused with one line."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import yaml
from PIL import Image

from dsq.errors import DsqError
from dsq.render.camera import Intrinsics
from dsq.scene.calibration import CalibrationError, read_camera_pose, read_intrinsics
from dsq.scene.frame_io import FrameError, check_depth, read_depth
from dsq.seeding import rng_for

K = Intrinsics(8, 6, 500.0, 501.0, 3.5, 2.5)


def _depth(holes: bool = True) -> np.ndarray:
    """(6, 8) depths in metres, whole millimetres, with no-return pixels (0) when ``holes``."""
    depth = np.round(rng_for(0, "scene-inputs").uniform(0.4, 1.5, (6, 8)), 3)
    if holes:
        depth[0, :3] = 0.0
        depth[4, 5] = 0.0
    return depth


def _one_line(exc: pytest.ExceptionInfo) -> str:
    text = str(exc.value)
    assert "\n" not in text and isinstance(exc.value, DsqError)
    return text


def test_png16_in_millimetres_round_trip(tmp_path: Path) -> None:
    depth = _depth()
    Image.fromarray(np.round(depth * 1000).astype(np.uint16)).save(tmp_path / "d.png")
    assert Image.open(tmp_path / "d.png").mode.startswith("I;16")
    np.testing.assert_allclose(read_depth(tmp_path / "d.png"), depth, atol=1e-12)
    np.testing.assert_allclose(read_depth(tmp_path / "d.png", scale=0.0001), depth / 10, atol=1e-12)


def test_an_8_bit_png_is_refused(tmp_path: Path) -> None:
    Image.fromarray(np.zeros((6, 8), np.uint8)).save(tmp_path / "d.png")
    with pytest.raises(FrameError) as exc:
        read_depth(tmp_path / "d.png")
    assert "16-bit" in _one_line(exc)


def test_npy_and_npz_in_metres_round_trip(tmp_path: Path) -> None:
    depth = _depth()
    stored = depth.copy()
    stored[0, :3] = [np.nan, np.inf, -1.0]  # every kind of no return reads as 0
    np.save(tmp_path / "d.npy", stored.astype(np.float32))
    np.savez(tmp_path / "named.npz", depth=stored, other=np.zeros(3))
    np.savez_compressed(tmp_path / "single.npz", frame=stored)
    for name in ("d.npy", "named.npz", "single.npz"):
        np.testing.assert_allclose(read_depth(tmp_path / name), depth, atol=1e-6)
    np.savez(tmp_path / "two.npz", a=stored, b=stored)
    with pytest.raises(FrameError) as exc:
        read_depth(tmp_path / "two.npz")
    assert "'depth'" in _one_line(exc)
    np.save(tmp_path / "cloud.npy", np.zeros((10, 3, 2)))
    with pytest.raises(FrameError) as exc:
        read_depth(tmp_path / "cloud.npy")
    assert "(height, width)" in _one_line(exc)


def _write_pcd(path: Path, depth: np.ndarray, binary: bool) -> None:
    """An organised PCD of ``depth`` (H, W) back-projected with :data:`K`, NaN for no return."""
    h, w = depth.shape
    v, u = np.mgrid[0:h, 0:w]
    z = np.where(depth > 0, depth, np.nan)
    points = np.stack([(u - K.cx) / K.fx * z, (v - K.cy) / K.fy * z, z], axis=-1).reshape(-1, 3).astype(np.float32)
    header = (f"# .PCD v0.7\nVERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH {w}\n"
              f"HEIGHT {h}\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {w * h}\nDATA {'binary' if binary else 'ascii'}\n")
    if binary:
        path.write_bytes(header.encode() + points.tobytes())
    else:
        path.write_text(header + "\n".join(" ".join(f"{c:.7g}" for c in p) for p in points) + "\n")


@pytest.mark.parametrize("binary", [False, True], ids=["ascii", "binary"])
def test_organised_pcd_round_trip(tmp_path: Path, binary: bool) -> None:
    depth = _depth()
    _write_pcd(tmp_path / "d.pcd", depth, binary)
    np.testing.assert_allclose(read_depth(tmp_path / "d.pcd"), depth, atol=1e-6)


def test_an_unorganised_pcd_is_refused(tmp_path: Path) -> None:
    _write_pcd(tmp_path / "d.pcd", _depth(holes=False).reshape(1, -1), binary=False)
    with pytest.raises(FrameError) as exc:
        read_depth(tmp_path / "d.pcd")
    assert "organised" in _one_line(exc)


@pytest.mark.parametrize("name", ["missing.png", "d.tiff"])
def test_missing_or_unknown_depth_files_are_refused(tmp_path: Path, name: str) -> None:
    with pytest.raises(FrameError) as exc:
        read_depth(tmp_path / name)
    _one_line(exc)


def test_check_depth_refuses_size_emptiness_and_millimetres() -> None:
    depth = _depth()
    assert check_depth(depth, K).shape == (6, 8)
    with pytest.raises(FrameError) as exc:
        check_depth(depth.T, K)
    assert "6 × 8" in _one_line(exc) and "8 × 6" in str(exc.value)
    with pytest.raises(FrameError) as exc:
        check_depth(np.full((6, 8), np.nan), K)
    assert "no pixel" in _one_line(exc)
    with pytest.raises(FrameError) as exc:
        check_depth(depth * 1000, K)
    assert "--depth-scale 0.001" in _one_line(exc)


def _write(path: Path, data: object) -> Path:
    path.write_text(json.dumps(data) if path.suffix == ".json" else yaml.safe_dump(data))
    return path


def test_the_three_intrinsics_layouts_read_alike(tmp_path: Path) -> None:
    row_major = [K.fx, 0.0, K.cx, 0.0, K.fy, K.cy, 0.0, 0.0, 1.0]
    camera_info = {"header": {"frame_id": "depth"}, "width": K.width, "height": K.height, "distortion_model": "plumb_bob",
                   "D": [0.0] * 5, "K": row_major, "P": row_major[:3] + [0.0] + row_major[3:6] + [0.0] + [0, 0, 1, 0]}
    calibration = {"image_width": K.width, "image_height": K.height, "camera_name": "depth",
                   "camera_matrix": {"rows": 3, "cols": 3, "data": row_major}}
    open3d_json = {"width": K.width, "height": K.height,
                   "intrinsic_matrix": list(np.array(row_major).reshape(3, 3).T.ravel())}
    files = [_write(tmp_path / "info.json", camera_info), _write(tmp_path / "info.yaml", camera_info),
             _write(tmp_path / "ros2.yaml", {**{k: v for k, v in camera_info.items() if k != "K"}, "k": row_major}),
             _write(tmp_path / "calibration.yaml", calibration), _write(tmp_path / "open3d.json", open3d_json)]
    for path in files:
        assert read_intrinsics(path) == K, path.name


@pytest.mark.parametrize("data,message", [
    ({"width": 8, "height": 6}, "no camera matrix"),
    ({"K": [500, 0, 3.5, 0, 500, 2.5, 0, 0, 1], "width": 8}, "height"),
    ({"K": [500, 2, 3.5, 0, 500, 2.5, 0, 0, 1], "width": 8, "height": 6}, "pinhole"),
    ({"K": [-500, 0, 3.5, 0, 500, 2.5, 0, 0, 1], "width": 8, "height": 6}, "positive"),
    ({"K": [500, 0, 3.5], "width": 8, "height": 6}, "9"),
    ([1, 2, 3], "mapping"),
], ids=["no-matrix", "no-height", "skew", "negative-focal", "short", "list"])
def test_bad_intrinsics_get_one_line(tmp_path: Path, data: object, message: str) -> None:
    with pytest.raises(CalibrationError) as exc:
        read_intrinsics(_write(tmp_path / "k.json", data))
    assert message in _one_line(exc)


def test_camera_poses_read_from_json_yaml_and_npy(tmp_path: Path) -> None:
    angle = 0.3
    pose = np.eye(4)
    pose[:3, :3] = [[np.cos(angle), -np.sin(angle), 0], [np.sin(angle), np.cos(angle), 0], [0, 0, 1]]
    pose[:3, 3] = [0.4, -0.1, 0.6]
    np.save(tmp_path / "t.npy", pose)
    for path in (_write(tmp_path / "t.json", pose.tolist()), _write(tmp_path / "t.yaml", {"camera_pose": pose.tolist()}),
                 tmp_path / "t.npy"):
        np.testing.assert_allclose(read_camera_pose(path), pose, atol=1e-12)
    skewed = pose.copy()
    skewed[0, 0] *= 1.1
    with pytest.raises(CalibrationError) as exc:
        read_camera_pose(_write(tmp_path / "bad.json", skewed.tolist()))
    assert "rotation" in _one_line(exc)
    with pytest.raises(CalibrationError) as exc:
        read_camera_pose(_write(tmp_path / "short.json", pose[:3].tolist()))
    assert "16" in _one_line(exc)
