"""The ``--record`` observer: keeps a run's raw device streams in ``RUN/recording/``.

:class:`StreamRecorder` implements the observer hooks (``autobiopsy.hookspecs``): each
ultrasound frame and the arm state read with it are appended and flushed at once, each RGB-D
capture is written as its own ``.db3``; ``autobiopsy_run_finished`` (called for every run,
also one that failed or was interrupted) assembles ``ultrasound.seq.nrrd`` and marks the
manifest complete. A run killed outright keeps the flushed part files, which replay reads.
Formats: :mod:`autobiopsy.hardware.recording.formats` and ``docs/recording.md``.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path
from typing import Any

import numpy as np

from autobiopsy import hookimpl
from autobiopsy.devices import ArmState
from autobiopsy.hardware.recording.formats import (
    ARM_STATES,
    ATLAS,
    FORMAT,
    MANIFEST,
    SCAN_PATH,
    SEQ_NRRD,
    JsonLinesWriter,
    UltrasoundSequenceWriter,
    arm_state_to_json,
    camera_file,
    interpolate_pose,
)
from autobiopsy.model import Atlas, RGBDCapture, ScanPath, TrialReport, UltrasoundFrame
from autobiopsy.tool import ToolModel

__all__ = ["RECORDING_DIR", "StreamRecorder", "open_recorder"]

log = logging.getLogger("autobiopsy.hardware.recording")

#: The recording's folder inside the run folder.
RECORDING_DIR = "recording"
#: Arm states searched first for the two around a frame's time (they arrive in time order).
RECENT_STATES = 8


def _clock(frame_t: float, frame_host: float | None,
           states: list[ArmState]) -> tuple[float, list[float]]:
    """The frame's time and the states' times on one clock: the host's when the frame and
    every state carry a host time, else the device clocks."""
    if frame_host is not None and all(s.host_time_s is not None for s in states):
        return frame_host, [float(s.host_time_s) for s in states]  # type: ignore[arg-type]
    return frame_t, [float(s.time_s) for s in states]


class StreamRecorder:
    """Observer plugin writing one recording per run into ``<run_dir>/recording``.

    The hooks only append to open files (no thread): the cost per frame is writing the
    frame's pixels and two short JSON lines.
    """

    def __init__(self) -> None:
        self.folder: Path | None = None
        self._arm: JsonLinesWriter | None = None
        self._us: UltrasoundSequenceWriter | None = None
        self._states: list[ArmState] = []
        self._tool: ToolModel | None = None
        self._captures: list[str] = []
        self._frames = 0
        self._atlas: str | None = None
        self._scan_path: str | None = None

    # --- files ----------------------------------------------------------------------------
    def _open(self, run_dir: str) -> Path:
        folder = Path(run_dir) / RECORDING_DIR
        if self.folder == folder:
            return folder
        self._finish(None)
        folder.mkdir(parents=True, exist_ok=True)
        self.folder = folder
        self._arm = JsonLinesWriter(folder / ARM_STATES)
        self._us = UltrasoundSequenceWriter(folder)
        self._states, self._tool, self._captures, self._frames = [], None, [], 0
        self._atlas, self._scan_path = None, None
        self._write_manifest(complete=False, status=None)
        return folder

    def _write_manifest(self, *, complete: bool, status: str | None) -> None:
        assert self.folder is not None
        doc: dict[str, Any] = {
            "format": FORMAT, "complete": complete, "run_status": status,
            "tool": None if self._tool is None else self._tool.model_dump(mode="json"),
            "arm_states": ARM_STATES, "captures": list(self._captures), "atlas": self._atlas,
            "scan_path": self._scan_path,
            "ultrasound": "ultrasound.seq.nrrd", "frames": self._frames,
        }
        tmp = self.folder / (MANIFEST + ".part")
        tmp.write_text(json.dumps(doc, indent=1, allow_nan=False) + "\n", encoding="utf-8")
        tmp.replace(self.folder / MANIFEST)

    def _finish(self, status: str | None) -> None:
        if self.folder is None:
            return
        try:
            if self._arm is not None:
                self._arm.close()
            if self._us is not None:
                try:
                    self._us.close()
                except (OSError, ValueError) as exc:  # the parts stay; replay reads them
                    log.warning("%s not written (%s); the frames stay in its parts",
                                self.folder / SEQ_NRRD, exc)
            self._write_manifest(complete=True, status=status)
        finally:
            self.folder, self._arm, self._us = None, None, None

    # --- hooks ----------------------------------------------------------------------------
    @hookimpl
    def autobiopsy_step_started(self, step: str, run_dir: str) -> None:
        """The first step of a run opens its recording."""
        self._open(run_dir)

    @hookimpl
    def autobiopsy_capture_acquired(self, capture: RGBDCapture, arm_state: ArmState,
                                    tool: ToolModel, run_dir: str) -> None:
        """Write the capture as ``camera_NNN.db3`` and the arm state read with it."""
        folder = self._open(run_dir)
        index = len(self._captures)
        self._remember(tool)
        assert self._arm is not None
        self._arm.write(arm_state_to_json(arm_state, event="capture", index=index))
        self._states.append(arm_state)
        name = camera_file(index)
        try:
            from autobiopsy.hardware.realsense.recording import record_captures

            record_captures(folder / name, [capture])
        except ImportError as exc:  # pyrealsense2 is in autobiopsy[hardware]
            log.warning("capture %d not recorded: %s", index, exc)
            return
        self._captures.append(name)
        self._write_manifest(complete=False, status=None)

    @hookimpl
    def autobiopsy_atlas_loaded(self, atlas: Atlas, run_dir: str) -> None:
        """Keep the atlas the registration used as ``atlas.json`` (an atlas JSON file)."""
        folder = self._open(run_dir)
        tmp = folder / (ATLAS + ".part")
        tmp.write_text(atlas.model_dump_json(), encoding="utf-8")
        tmp.replace(folder / ATLAS)
        self._atlas = ATLAS
        self._write_manifest(complete=False, status=None)

    @hookimpl
    def autobiopsy_path_planned(self, path: ScanPath, run_dir: str) -> None:
        """Keep the planned scan path as ``scan_path.json`` (a ``ScanPath`` record)."""
        folder = self._open(run_dir)
        tmp = folder / (SCAN_PATH + ".part")
        tmp.write_text(path.model_dump_json(), encoding="utf-8")
        tmp.replace(folder / SCAN_PATH)
        self._scan_path = SCAN_PATH
        self._write_manifest(complete=False, status=None)

    @hookimpl
    def autobiopsy_frame_acquired(self, frame: UltrasoundFrame, arm_state: ArmState,
                                  tool: ToolModel, run_dir: str) -> None:
        """Append the frame, with ``T_B^U`` interpolated at its timestamp, and the arm state
        read with it."""
        self._open(run_dir)
        self._remember(tool)
        assert self._arm is not None and self._us is not None
        self._arm.write(arm_state_to_json(arm_state, event="frame", index=self._frames))
        self._states.append(arm_state)
        self._us.append(frame, self._probe_mm(frame))
        self._frames += 1
        if self._frames == 1:
            self._write_manifest(complete=False, status=None)

    @hookimpl
    def autobiopsy_run_finished(self, report: TrialReport, run_dir: str) -> None:
        """Write ``ultrasound.seq.nrrd`` and mark the recording complete."""
        if self.folder is None or self.folder != Path(run_dir) / RECORDING_DIR:
            return
        self._finish(report.status)

    # --- poses ----------------------------------------------------------------------------
    def _remember(self, tool: ToolModel) -> None:
        if self._tool is None:
            self._tool = tool
            self._write_manifest(complete=False, status=None)

    @staticmethod
    def _flange_at(frame: UltrasoundFrame, states: list[ArmState]) -> tuple[np.ndarray, bool]:
        t, times = _clock(frame.timestamp, frame.host_time_s, states)
        order = np.argsort(times, kind="stable")
        return interpolate_pose([times[i] for i in order],
                                [states[i].flange_pose.matrix for i in order], t)

    def _probe_mm(self, frame: UltrasoundFrame) -> np.ndarray | None:
        """``T_B^U`` (mm) at the frame's timestamp from the arm states so far (linear + SLERP
        between the two around it) and the run's tool; None when the frame's time is outside
        them."""
        T_B_E, inside = self._flange_at(frame, self._states[-RECENT_STATES:])
        if not inside and len(self._states) > RECENT_STATES:  # an older frame time
            T_B_E, inside = self._flange_at(frame, self._states)
        if not inside:
            return None
        if self._tool is None:
            return None
        T = T_B_E @ np.asarray(self._tool.T_E_U.matrix)
        T[:3, 3] *= 1e3
        return T


def open_recorder() -> StreamRecorder:
    """The ``autobiopsy.recorders`` entry point ``streams``: a recorder for ``--record``."""
    return StreamRecorder()
