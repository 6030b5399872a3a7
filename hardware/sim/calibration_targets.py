"""Calibration targets of the simulated world: a ChArUco board lying on the table (camera
hand-eye), a bright bead in the mannequin's tissue (probe calibration) and a water bath on the
table (needle guide; :mod:`~autobiopsy.hardware.sim.water_bath`).

All are off by default (a procedure does not need them); ``profiles/sim-calibration.yaml``
sets them out, as a lab sets out its board, bead phantom and water tank before calibrating.
Positions are in the robot base frame B, metres.

The board is an OpenCV ChArUco board (``cv2.aruco.CharucoBoard``) rendered by
``generateImage`` to a PNG, textured onto a thin quad (a Wavefront OBJ with texture
coordinates) so that the simulated camera (PyBullet's TinyRenderer) sees it. Its frame T (the
board's own: origin at the first chessboard corner of OpenCV's layout, x along the columns,
y along the rows, z into the table) is :meth:`BoardConfig.T_B_T`.

The bead is, by default (``render: point``), a point reflector: a steel ball or crossed wire
in water or agar is a strong specular reflector, so its image is the scanner's point-spread
function (bright, compact, no speckle inside) at its true position, weighted by the elevation
beam at its offset from the slice (``BModeSimulator.render(points=...)``, docs/simulation.md).
``render: speckle`` paints it instead as a sphere of high echogenicity into the tissue
(:func:`with_bead`): speckle × brightness, whose detected centre wanders by ±0.6 mm (RMS)
from frame to frame — too lumpy for a calibration target, kept for comparison.
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray
from pydantic import Field

from autobiopsy import transforms as tf
from autobiopsy.hardware.sim.water_bath import WaterBathConfig
from autobiopsy.model import Config

__all__ = ["DEFAULT_BEADS", "BeadConfig", "BoardConfig", "CalibrationTargets", "Sphere",
           "add_board", "board_image", "with_bead"]

FloatArray = NDArray[np.float64]


class BoardConfig(Config):
    """A ChArUco board on the table (the printed board of ``docs/calibration.md``).

    Attributes:
        center_xy_m: board centre on the table (B x, y); by default beyond the mannequin's
            pelvis, outside the camera's view of the patient.
        yaw_rad: rotation of the board about B z.
        squares: (columns, rows) of chessboard squares.
        square_m: square side; marker_m: ArUco marker side (< square_m).
        dictionary: the ArUco dictionary (a ``cv2.aruco`` ``DICT_*`` name).
        margin_m: white margin around the squares.
        px_per_square: texture resolution.
    """

    center_xy_m: tuple[float, float] = (0.50, -0.40)
    yaw_rad: float = 0.0
    squares: tuple[int, int] = (7, 5)
    square_m: float = Field(default=0.030, gt=0.005, le=0.2)
    marker_m: float = Field(default=0.022, gt=0.003, le=0.2)
    dictionary: str = "DICT_5X5_100"
    margin_m: float = Field(default=0.010, ge=0.0, le=0.1)
    px_per_square: int = Field(default=120, ge=20, le=400)

    def size_m(self) -> tuple[float, float]:
        """Board (width along its columns, height along its rows), margins included."""
        cols, rows = self.squares
        return (cols * self.square_m + 2 * self.margin_m, rows * self.square_m + 2 * self.margin_m)

    def T_B_T(self, table_height_m: float = 0.0, lift_m: float = 0.0005) -> FloatArray:
        """The board frame T in B: origin at the top-left corner of the squares (OpenCV's
        ChArUco object points), x along the columns, y along the rows, z down into the table.
        """
        cols, rows = self.squares
        w, h = cols * self.square_m, rows * self.square_m
        R = tf.rotz(self.yaw_rad) @ np.diag([1.0, -1.0, -1.0])  # x = +x, y = -y, z = -z
        centre = np.array([*self.center_xy_m, table_height_m + lift_m])
        origin = centre - R @ np.array([w / 2, h / 2, 0.0])
        return tf.make(R, origin)


class BeadConfig(Config):
    """A bright bead in the mannequin's soft tissue (a steel or glass ball in a real phantom).

    Attributes:
        position_m: the bead's centre, B.
        radius_m: its radius.
        render: ``point``: a point reflector (the PSF at the centre, no speckle: a real bead
            or crossed wire); ``speckle``: a sphere of ``echogenicity`` painted into the
            tissue's speckle.
        amplitude: the point reflector's echo amplitude relative to the tissue's RMS
            amplitude (30: 29.5 dB above the tissue's mean; like a steel ball's, its peak
            clips at white at the default 50 dB dynamic range and -25 dB tissue level).
        echogenicity: scatterer amplitude factor (soft tissue 1) of a ``speckle`` bead.
    """

    position_m: tuple[float, float, float] = (0.68, -0.16, 0.163)
    radius_m: float = Field(default=0.0012, gt=0.0002, le=0.01)
    render: Literal["point", "speckle"] = "point"
    amplitude: float = Field(default=30.0, gt=0.0, le=1000.0)
    echogenicity: float = Field(default=100.0, gt=1.0)

    def sphere(self) -> Sphere:
        """The bead's bounding sphere, for the scanner's fine sampling; it carries the point
        reflector's ``amplitude`` (0 for a ``speckle`` bead)."""
        return Sphere(center=np.asarray(self.position_m, dtype=float), radius_m=self.radius_m,
                      amplitude=self.amplitude if self.render == "point" else 0.0)


@dataclass(frozen=True)
class Sphere:
    """A sphere in B (centre (3,), radius, metres): what the scanner samples finely; with
    ``amplitude`` > 0 also a point reflector at its centre (``PointLike``)."""

    center: FloatArray
    radius_m: float
    amplitude: float = 0.0


class CalibrationTargets(Config):
    """What the simulated world sets out for calibration (``world.params.calibration``).

    Attributes:
        board: the ChArUco board on the table, or None.
        beads: beads in the tissue (none by default); :data:`DEFAULT_BEADS` are two at
            different depths (a point target seen at one depth only leaves the probe's tilt
            about its lateral axis undetermined, see ``plugins/calibration/probe.py``).
        water_bath: a water tank on the table for the needle-guide calibration, or None
            (:class:`~autobiopsy.hardware.sim.water_bath.WaterBathConfig`).
    """

    board: BoardConfig | None = None
    beads: list[BeadConfig] = Field(default_factory=list)
    water_bath: WaterBathConfig | None = None


DEFAULT_BEADS: tuple[tuple[float, float, float], ...] = ((0.68, -0.16, 0.163),
                                                        (0.68, -0.13, 0.129))
"""Two bead positions (B, m) in the default mannequin's soft tissue, away from the liver,
about 25 and 60 mm below the skin; ``ProbeConfig``'s defaults aim at them."""


def _dictionary(name: str) -> Any:
    import cv2

    code = getattr(cv2.aruco, name, None)
    if not isinstance(code, int):
        raise ValueError(f"unknown ArUco dictionary {name!r}")
    return cv2.aruco.getPredefinedDictionary(code)


def charuco_board(squares: tuple[int, int], square_m: float, marker_m: float,
                  dictionary: str) -> Any:
    """The ``cv2.aruco.CharucoBoard`` (object points in metres)."""
    import cv2

    return cv2.aruco.CharucoBoard(tuple(squares), float(square_m), float(marker_m),
                                  _dictionary(dictionary))


def board_image(cfg: BoardConfig) -> NDArray[np.uint8]:
    """The board's picture (grey, uint8), margins included: what is printed."""
    cols, rows = cfg.squares
    px = cfg.px_per_square
    margin = round(cfg.margin_m / cfg.square_m * px)
    board = charuco_board(cfg.squares, cfg.square_m, cfg.marker_m, cfg.dictionary)
    size = (cols * px + 2 * margin, rows * px + 2 * margin)
    return np.asarray(board.generateImage(size, marginSize=margin, borderBits=1),
                      dtype=np.uint8)


def _write_files(cfg: BoardConfig, folder: Path) -> Path:
    """The board's texture (PNG) and quad (OBJ, 1 m x aspect, centred) in ``folder``; returns
    the OBJ path. Files are named by a hash of the board so parallel processes share them."""
    import cv2

    key = hashlib.sha256(cfg.model_dump_json(exclude={"center_xy_m", "yaw_rad"})
                         .encode()).hexdigest()[:16]
    folder.mkdir(parents=True, exist_ok=True)
    png, obj, mtl = (folder / f"charuco_{key}.{ext}" for ext in ("png", "obj", "mtl"))
    if not obj.exists():
        cv2.imwrite(str(png), board_image(cfg))
        w, h = cfg.size_m()
        mtl.write_text(f"newmtl board\nKa 1 1 1\nKd 1 1 1\nmap_Kd {png.name}\n")
        # Image column direction = +x, image row direction (down) = -y; z up (towards the
        # camera). Texture v = 0 is the image's bottom row.
        obj.write_text(
            f"mtllib {mtl.name}\nusemtl board\n"
            f"v {-w / 2} {-h / 2} 0\nv {w / 2} {-h / 2} 0\nv {w / 2} {h / 2} 0\n"
            f"v {-w / 2} {h / 2} 0\n"
            "vt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\nvn 0 0 1\n"
            "f 1/1/1 2/2/1 3/3/1\nf 1/1/1 3/3/1 4/4/1\n")
    return obj


def add_board(client: int, T_W_B: FloatArray, cfg: BoardConfig, table_height_m: float,
              folder: Path) -> int:
    """Put the board on the table of the PyBullet ``client``; returns its body id.

    Args:
        client: the physics client; T_W_B: the robot base in PyBullet's world frame.
        cfg: the board; table_height_m: the table top in B; folder: for the texture files.
    """
    from autobiopsy.hardware.sim.bullet import pybullet as p

    obj = _write_files(cfg, folder)
    png = obj.with_suffix(".png")
    vis = p.createVisualShape(p.GEOM_MESH, fileName=str(obj), meshScale=[1, 1, 1],
                              rgbaColor=[1, 1, 1, 1], physicsClientId=client)
    centre = np.array([*cfg.center_xy_m, table_height_m + 0.0005])
    T = np.asarray(T_W_B, dtype=float) @ tf.make(tf.rotz(cfg.yaw_rad), centre)
    body = p.createMultiBody(baseMass=0, baseVisualShapeIndex=vis,
                             basePosition=T[:3, 3].tolist(),
                             baseOrientation=tf.quaternion(T[:3, :3]).tolist(),
                             physicsClientId=client)
    tex = p.loadTexture(str(png), physicsClientId=client)
    p.changeVisualShape(body, -1, textureUniqueId=tex, rgbaColor=[1, 1, 1, 1],
                        physicsClientId=client)
    return int(body)


def with_bead(tissue_fn: Callable[[Any], Any], bead: BeadConfig) -> Callable[[Any], Any]:
    """``tissue_fn`` (points (N, 3) in B -> a tissue sample with ``echogenicity``) with the
    bead painted in: points within the bead's radius get its echogenicity (where there is
    tissue: a bead in air shows nothing). A ``point`` bead is not painted (the scanner draws
    it, ``BeadConfig.sphere().amplitude``): ``tissue_fn`` is returned as it is."""
    if bead.render == "point":
        return tissue_fn
    centre = np.asarray(bead.position_m, dtype=float)
    r2 = bead.radius_m ** 2
    echo = np.float32(bead.echogenicity)

    def sample(points_b: Any) -> Any:
        out = tissue_fn(points_b)
        P = np.asarray(points_b, dtype=float).reshape(-1, 3)
        inside = np.einsum("ij,ij->i", P - centre, P - centre) <= r2
        if inside.any():
            sel = inside & (np.asarray(out.label) != 0)
            out.echogenicity[sel] = echo
        return out

    return sample
