"""A small recording made by driving the recorder's hooks by hand (no engine, no physics)."""

from __future__ import annotations

import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np

from autobiopsy import transforms as tf
from autobiopsy.devices import ArmState
from autobiopsy.hardware.recording.recorder import StreamRecorder
from autobiopsy.model import (
    Atlas,
    PointCloud,
    Pose,
    RGBDCapture,
    ScanPath,
    SurfaceMesh,
    UltrasoundFrame,
)
from autobiopsy.tool import ToolModel

ROOT = Path(__file__).resolve().parents[2]
TOOL = ToolModel(T_E_U=Pose(matrix=tf.make(tf.rotz(np.pi), [0.0, 0.01, 0.2]), parent="E",
                            child="U"))


def state(t: float, k: int) -> ArmState:
    """The arm at time ``t``: flange turned 0.1·k rad about z and 1 cm·k along x."""
    z = np.zeros(7)
    return ArmState(time_s=t, q=z + 0.01 * k, dq=z, tau=z + k,
                    flange_pose=Pose(matrix=tf.make(tf.rotz(0.1 * k), [0.5 + 0.01 * k, 0, 0.4]),
                                     parent="B", child="E"), in_contact=True)


def capture(rng: np.random.Generator) -> RGBDCapture:
    h, w = 48, 64
    K = np.array([[60.0, 0, w / 2], [0, 60.0, h / 2], [0, 0, 1]])
    depth = np.full((h, w), 0.5, np.float32)
    return RGBDCapture(rgb=rng.integers(0, 256, (h, w, 3), dtype=np.uint8), depth=depth,
                       intrinsics=K, cloud=PointCloud(points=np.zeros((1, 3)), frame="B"),
                       timestamp=1.0)


def atlas() -> Atlas:
    mesh = SurfaceMesh(vertices=np.eye(3), triangles=np.array([[0, 1, 2]]))
    return Atlas(skin=mesh, organs={"liver": mesh}, keypoints={"navel": np.zeros(3)})


def scan_path(n: int) -> ScanPath:
    """``n`` poses in two sweeps, probe z down."""
    poses = np.stack([tf.make(tf.rotx(np.pi), [0.6 + 0.01 * k, 0.0, 0.1]) for k in range(n)])
    return ScanPath(poses=poses, sweep=np.arange(n) % 2, index=np.arange(n) // 2)


def frame(k: int, t: float, rng: np.random.Generator) -> UltrasoundFrame:
    return UltrasoundFrame(image=rng.integers(0, 256, (32, 40), dtype=np.uint8), timestamp=t,
                           index=k, in_contact=True, spacing_mm=(0.25, 0.2),
                           origin_px=(20.0, 0.0))


def record(run_dir: Path, n_frames: int = 3, *, finish: bool = True,
           status: str = "completed") -> dict[str, object]:
    """Record one capture (arm state 0 at t = 1) and ``n_frames`` frames (frame k at
    t = 2k + 1.5, its arm state read at 2k + 2), as the engine's hooks would."""
    rng = np.random.default_rng(11)
    rec = StreamRecorder()
    rec.autobiopsy_step_started(step="home_needle", run_dir=str(run_dir))
    cap = capture(rng)
    rec.autobiopsy_capture_acquired(capture=cap, arm_state=state(1.0, 0), tool=TOOL,
                                    run_dir=str(run_dir))
    rec.autobiopsy_atlas_loaded(atlas=atlas(), run_dir=str(run_dir))
    rec.autobiopsy_path_planned(path=scan_path(n_frames), run_dir=str(run_dir))
    frames, states = [], []
    for k in range(n_frames):
        f, s = frame(k, 2 * k + 1.5, rng), state(2 * k + 2.0, k + 1)
        rec.autobiopsy_frame_acquired(frame=f, arm_state=s, tool=TOOL, run_dir=str(run_dir))
        frames.append(f)
        states.append(s)
    if finish:
        rec.autobiopsy_run_finished(report=SimpleNamespace(status=status),  # type: ignore[arg-type]
                                    run_dir=str(run_dir))
    return {"capture": cap, "frames": frames, "states": states, "recorder": rec}


_SHARED: list[tempfile.TemporaryDirectory[str]] = []


@contextmanager
def recorded_params() -> Iterator[dict[str, Any]]:
    """A small recording (made once per process, in a temporary folder removed at exit), as
    ``params`` of a ``replay`` device (for the conformance kit, which only reads it)."""
    if not _SHARED:
        _SHARED.append(tempfile.TemporaryDirectory(prefix="replay-"))
        record(Path(_SHARED[0].name), n_frames=4)
    yield {"path": _SHARED[0].name}
