"""The emulated lab's RealSense: what the simulated camera sees from where the arm *is*.

:class:`LabCameraFrames` stands for the camera on the flange. The lab runs on a virtual clock
(:mod:`~autobiopsy.hardware.emulated_lab.lab`): the world changes only while a device is used,
and stands still while the engine does anything else — e.g. asks the camera for a capture. So,
as the emulated PLUS server does for the probe, the camera renders a state of the world once it
has stayed unchanged for ``still_s`` of wall time: the simulated camera
(:class:`~autobiopsy.hardware.sim.camera.SimDepthCamera`, at the camera's true pose on the
arm's measured joints, seeded calibration error included) rendered into a one-frameset ``.db3``
(depth as z16 counts of ``depth_scale_m``, as a D435i streams it), written beside the
published path and moved onto it (``os.replace``: a reader sees the old file or the new one,
never half of one); the lab's lock is held while PyBullet renders, not while the file is
written, and a render of an instant the world has left meanwhile is dropped. Every change
of the world (a physics step, a guide move) removes the published file at once, under the
lab's lock, before the device that changed it has its reply; so a file at the path always
shows the world as it is now.

``camera: realsense`` plays it with ``reopen: true`` (the world publishes that): each capture
starts the pipeline afresh on the file as it then is, waiting for it while it is being
rendered — the adapter's one ``rs.pipeline`` code path, unaware of the emulation.

Depth errors: each render draws them from a fresh ``world.rng("camera")`` stream, as
``camera: pybullet``'s first capture draws them (so a run with one capture sees the simulated
camera's errors; several captures in one run see the same error pattern at their poses).

Units: metres, radians; frames: the robot base B, camera optical frame C.
"""

from __future__ import annotations

import contextlib
import logging
import os
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from autobiopsy.context import BuildContext
from autobiopsy.hardware.realsense.recording import record_captures
from autobiopsy.hardware.sim.camera import SimCameraConfig, SimDepthCamera
from autobiopsy.hardware.sim.world import SimWorld
from autobiopsy.profiles.schema import CameraView
from autobiopsy.transforms import look_at

__all__ = ["LabCameraFrames", "view_flange_pose"]

log = logging.getLogger("autobiopsy.hardware.emulated_lab")


def view_flange_pose(world: SimWorld, view: CameraView) -> np.ndarray:
    """``T_B^E`` (4 × 4, m) that puts the nominal camera at ``view``'s pose."""
    T_B_C = look_at(view.position_m, view.look_at_m, view.right_m)
    return np.asarray(T_B_C @ np.linalg.inv(world.tool.T_E_C.matrix), dtype=float)


class LabCameraFrames:
    """The emulated camera's renders of the world (see the module docstring).

    Args:
        world: the simulated rig; lock: the lab's lock (held while rendering, and by every
            change of the world).
        path: the ``.db3`` published to ``camera: realsense``.
        settings: the simulated camera (intrinsics, range, lighting).
        depth_scale_m: metres per z16 count in the file.
        still_s: wall time the world must stay unchanged before it is rendered, s.
        poll_s: how often the render thread looks, s.
        clock: wall clock, s.

    Attributes:
        renders: files written so far.
    """

    def __init__(self, world: SimWorld, lock: Any, path: str | Path,
                 settings: SimCameraConfig | None = None, depth_scale_m: float = 1e-4,
                 still_s: float = 1.0, poll_s: float = 0.02,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.world = world
        self.lock = lock
        self.path = Path(path)
        self.depth_scale_m = float(depth_scale_m)
        self.still_s = float(still_s)
        self.poll_s = float(poll_s)
        self.clock = clock
        self.renders = 0
        self._camera = SimDepthCamera(settings or SimCameraConfig(),
                                      BuildContext(slot="camera", world=world))
        self._changed_at = clock()
        self._dirty = True
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def start(self) -> LabCameraFrames:
        """Start the render thread; returns self."""
        self._thread = threading.Thread(target=self._run, name="emulated-realsense",
                                        daemon=True)
        self._thread.start()
        return self

    def changed(self) -> None:
        """The world changed (call under the lab's lock): the published file goes now."""
        self._changed_at = self.clock()
        if not self._dirty:
            self._dirty = True
            with contextlib.suppress(FileNotFoundError):
                self.path.unlink()

    def render_if_still(self) -> bool:
        """Render and publish the world if it has stood still ``still_s`` and is not
        published yet; True when a file was written."""
        if not self._dirty or self.clock() - self._changed_at < self.still_s:
            return False
        with self.lock:  # the world must not move while PyBullet renders it
            if not self._dirty or self.clock() - self._changed_at < self.still_s:
                return False
            if self.world.closed:
                return False
            since = self._changed_at
            cam = self._camera
            cam.close()
            cam.connect()  # a fresh world.rng("camera"): the first capture's depth errors
            capture = cam.capture()
        # writing the file (compression, SQLite) needs no world: the devices go on meanwhile
        tmp = self.path.with_name(f".{self.path.stem}-rendering.db3")
        record_captures(tmp, [capture], depth_scale_m=self.depth_scale_m)
        with self.lock:
            if not self._dirty or self._changed_at != since:  # it moved: not this instant
                tmp.unlink(missing_ok=True)
                return False
            os.replace(tmp, self.path)
            self._dirty = False
            self.renders += 1
            return True

    def _run(self) -> None:
        while not self._stop.wait(self.poll_s):
            try:
                self.render_if_still()
            except Exception:  # the thread must go on; the capture then times out
                log.exception("emulated RealSense: rendering the simulated camera failed")
                self._stop.wait(1.0)

    def close(self) -> None:
        """Stop the render thread. Idempotent."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=10.0)
            self._thread = None
        self._camera.close()
