"""Look at what the simulated sensors produce: PNG export and the figures of
``docs/simulation.md``.

    python -m autobiopsy.hardware.sim.inspect --out docs/img [--seed 0]

renders, in a fresh simulated world with the default error model: an RGB-D capture from the
camera pose over the torso, and B-mode frames with the probe on the skin over a foam target,
over target-free agar, lifted off the skin, tilted so half the face lifts, with the needle
inserted, and (perfect error model) the noise-free geometry of the same target.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import cv2
import numpy as np

from autobiopsy import transforms as tf
from autobiopsy.context import BuildContext
from autobiopsy.errors import ConfigError
from autobiopsy.model import RGBDCapture, UltrasoundFrame

if TYPE_CHECKING:
    from autobiopsy.hardware.sim.phantom import Phantom
    from autobiopsy.hardware.sim.world import SimWorld

__all__ = ["capture_image", "depth_colormap", "render_figures", "save_png"]


def depth_colormap(depth: np.ndarray) -> np.ndarray:
    """(H, W, 3) uint8 BGR picture of a depth map (metres): near red, far blue, missing
    black."""
    d = np.asarray(depth, dtype=np.float64)
    valid = d > 0
    out = np.zeros((*d.shape, 3), np.uint8)
    if valid.any():
        lo, hi = np.percentile(d[valid], [1, 99])
        scaled = np.clip((hi - d) / max(hi - lo, 1e-6), 0, 1) * 255
        colored = cv2.applyColorMap(scaled.astype(np.uint8), cv2.COLORMAP_JET)
        out[valid] = colored[valid]
    return out


def capture_image(capture: RGBDCapture) -> np.ndarray:
    """RGB (left) and colour-mapped depth (right) side by side, BGR for ``cv2.imwrite``."""
    return np.hstack([cv2.cvtColor(capture.rgb, cv2.COLOR_RGB2BGR),
                      depth_colormap(capture.depth)])


def save_png(item: UltrasoundFrame | RGBDCapture | np.ndarray, path: str | Path) -> Path:
    """Write a frame (grey), a capture (RGB | depth) or an image array as PNG at ``path``
    (folders are created). Returns the path."""
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    if isinstance(item, UltrasoundFrame):
        img = item.image
    elif isinstance(item, RGBDCapture):
        img = capture_image(item)
    else:
        img = np.asarray(item)
        if img.ndim == 3 and img.shape[2] == 3:
            img = cv2.cvtColor(img.astype(np.uint8), cv2.COLOR_RGB2BGR)
    if not cv2.imwrite(str(out), img):
        raise ConfigError([f"cannot write {out}"])
    return out


# --- the docs figures -----------------------------------------------------------------------
def _place(world: SimWorld, T_B_X: np.ndarray, T_E_X: np.ndarray) -> None:
    """Teleport the arm so the tool frame X (at ``T_E_X`` on the flange) is at ``T_B_X``."""
    from autobiopsy.kinematics import RobotModel

    q = RobotModel(world.description).ik(T_B_X @ tf.inverse(T_E_X),
                                         q0=world.description.home_q)
    world.reset_arm(q)


def _probe_pose(phantom: Phantom, point: np.ndarray, indent_m: float,
                roll_rad: float = 0.0) -> np.ndarray:
    """Probe on the skin above ``point`` along the inward normal, ``indent_m`` deep, rolled
    ``roll_rad`` about its elevation axis (one side of the face lifts)."""
    xy = np.asarray(point, dtype=float)[None, :2]
    n = phantom.skin_normal(xy)[0]
    top = phantom.skin_height(xy)[0]
    R = tf.look_rotation(-n) @ tf.roty(roll_rad)
    return tf.make(R, np.array([point[0], point[1], top]) - n * indent_m)


def _lesion_free_point(world: SimWorld) -> np.ndarray:
    """A point over the agar whose image plane misses every target by a margin."""
    ph = world.phantom
    cfg = ph.config
    lesions = world.lesions_truth()
    for da in np.linspace(-0.4, 0.4, 9):
        for db in np.linspace(-0.4, 0.4, 9):
            a = cfg.agar_center_m[0] + da * cfg.agar_size_m[0]
            b = cfg.agar_center_m[1] + db * cfg.agar_size_m[1]
            p = tf.apply(ph.T_B_M, [a, b, 0.0])
            T = _probe_pose(ph, p, 0.005)
            ok = all(abs(tf.apply(tf.inverse(T), les.center)[1]) > les.radius_m + 0.006
                     for les in lesions)
            if ok:
                return p
    raise ConfigError(["inspect: no target-free probe position over the agar"])


def render_figures(out_dir: str | Path, seed: int = 0) -> list[Path]:
    """Render the docs figures into ``out_dir``; returns the files written."""
    from autobiopsy.hardware.sim.camera import SimCameraConfig, SimDepthCamera
    from autobiopsy.hardware.sim.ultrasound import SimUltrasound, SimUltrasoundConfig
    from autobiopsy.hardware.sim.world import SimWorld, WorldConfig

    out = Path(out_dir)
    written: list[Path] = []
    for errors in ("default", "perfect"):
        world = SimWorld(WorldConfig(errors=errors), seed=seed)
        try:
            us = SimUltrasound(SimUltrasoundConfig(), BuildContext(seed=seed, world=world,
                                                                   slot="ultrasound"))
            us.connect()
            T_E_U = world.tool.T_E_U.matrix
            target = world.lesions_truth()[0].center
            if errors == "perfect":
                _place(world, _probe_pose(world.phantom, target, 0.005), T_E_U)
                written.append(save_png(us.frame(), out / "us_perfect_lesion.png"))
                continue
            cam = SimDepthCamera(SimCameraConfig(), BuildContext(seed=seed, world=world,
                                                                 slot="camera"))
            cam.connect()
            centre = np.mean(list(world.phantom.markers.values()), axis=0)
            T_B_C = tf.make(np.diag([1.0, -1.0, -1.0]), centre + [0.0, -0.02, 0.42])
            _place(world, T_B_C, world.tool.T_E_C.matrix)
            written.append(save_png(cam.capture(), out / "camera_capture.png"))
            shots = {
                "us_contact_lesion.png": _probe_pose(world.phantom, target, 0.006),
                "us_contact_no_lesion.png": _probe_pose(world.phantom,
                                                        _lesion_free_point(world), 0.006),
                "us_lifted.png": _probe_pose(world.phantom, target, -0.008),
                "us_partial_contact.png": _probe_pose(world.phantom, target, 0.001,
                                                      roll_rad=0.12),
            }
            for name, T in shots.items():
                _place(world, T, T_E_U)
                written.append(save_png(us.frame(), out / name))
            _place(world, shots["us_contact_lesion.png"], T_E_U)
            world.set_needle(np.deg2rad(35.0), 0.075)
            written.append(save_png(us.frame(), out / "us_needle.png"))
        finally:
            world.close()
    return written


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m autobiopsy.hardware.sim.inspect --out DIR [--seed N]``."""
    ap = argparse.ArgumentParser(description="render the simulated sensors' docs figures")
    ap.add_argument("--out", type=Path, default=Path("docs/img"), help="output folder")
    ap.add_argument("--seed", type=int, default=0, help="the world's seed")
    args = ap.parse_args(list(argv) if argv is not None else None)
    for path in render_figures(args.out, args.seed):
        print(path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
