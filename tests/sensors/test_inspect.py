"""PNG export and the docs figures of the simulated sensors."""

from __future__ import annotations

import cv2
import numpy as np

from autobiopsy.hardware.sim.inspect import capture_image, main, save_png
from autobiopsy.model import PointCloud, RGBDCapture, UltrasoundFrame


def test_save_png_round_trips_frames_captures_and_arrays(tmp_path):
    img = (np.arange(64 * 64) % 251).astype(np.uint8).reshape(64, 64)
    save_png(UltrasoundFrame(image=img), tmp_path / "a" / "frame.png")
    assert np.array_equal(cv2.imread(str(tmp_path / "a" / "frame.png"), cv2.IMREAD_UNCHANGED),
                          img)
    rgb = np.zeros((4, 6, 3), np.uint8)
    rgb[..., 0] = 200  # red
    depth = np.full((4, 6), 0.5, np.float32)
    depth[0, 0] = 0.0
    cap = RGBDCapture(rgb=rgb, depth=depth, intrinsics=np.eye(3),
                      cloud=PointCloud(points=np.zeros((0, 3)), frame="C"))
    save_png(cap, tmp_path / "cap.png")
    back = cv2.imread(str(tmp_path / "cap.png"))
    assert back.shape == (4, 12, 3)
    assert tuple(back[1, 1]) == (0, 0, 200)  # BGR on disk: red stays red
    assert tuple(back[0, 6]) == (0, 0, 0)  # missing depth is black
    assert np.array_equal(capture_image(cap), back)


def test_docs_figures_script(tmp_path, capsys):
    assert main(["--out", str(tmp_path), "--seed", "0"]) == 0
    names = {p.name for p in tmp_path.glob("*.png")}
    assert names == {"camera_capture.png", "us_contact_lesion.png", "us_contact_no_lesion.png",
                     "us_lifted.png", "us_partial_contact.png", "us_needle.png",
                     "us_perfect_lesion.png"}
    assert str(tmp_path / "us_lifted.png") in capsys.readouterr().out
    contact = cv2.imread(str(tmp_path / "us_contact_lesion.png"), 0)
    lifted = cv2.imread(str(tmp_path / "us_lifted.png"), 0)
    assert contact.shape == lifted.shape == (512, 512)
    assert contact.mean() > 2 * lifted.mean()
    assert cv2.imread(str(tmp_path / "camera_capture.png")).shape == (480, 1280, 3)
