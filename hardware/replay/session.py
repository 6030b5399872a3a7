"""One recording opened for replay, shared by the ``replay`` devices of a run.

The recording is a sequence of events (captures and frames, each with the arm state read with
it). The session's cursor is the last event played: the ``replay`` camera moves it to capture
``i`` when it hands out capture ``i``, the ``replay`` ultrasound to frame ``k`` when it hands
out frame ``k``; the ``replay`` arm reports the arm state recorded with that event. So the
engine, reading the arm right after a frame as it does during a scan, gets exactly the state
it read in the recorded run, and stamps the same probe pose.
"""

from __future__ import annotations

import threading
from pathlib import Path

from autobiopsy.devices import ArmState
from autobiopsy.errors import DeviceTimeout
from autobiopsy.hardware.recording.formats import (
    ARM_STATES,
    MANIFEST,
    ArmStateLine,
    RecordingError,
    UltrasoundFrames,
    read_arm_states,
    read_manifest,
    read_ultrasound,
)
from autobiopsy.tool import ToolModel

__all__ = ["ReplaySession", "open_session", "recording_folder", "release"]

RECORDING_DIR = "recording"


def recording_folder(path: str | Path) -> Path:
    """The recording folder of ``path``: ``path/recording`` for a run folder, else ``path``
    itself when it holds ``recording.json``.

    Raises:
        RecordingError: neither holds a ``recording.json`` (the message names the file).
    """
    p = Path(path).expanduser()
    for folder in (p / RECORDING_DIR, p):
        if (folder / MANIFEST).is_file():
            return folder.resolve()
    if not p.exists():
        raise RecordingError(f"{p}: no such run folder")
    raise RecordingError(f"{p / RECORDING_DIR / MANIFEST}: missing (not a run recorded with "
                         "--record?)")


class ReplaySession:
    """A recording's manifest, arm states and (on demand) frames, with the event cursor."""

    def __init__(self, folder: Path) -> None:
        self.folder = folder
        self.manifest = read_manifest(folder)
        tool = self.manifest.get("tool")
        try:
            self.tool = ToolModel.model_validate(tool) if tool is not None else None
        except ValueError as exc:
            raise RecordingError(f"{folder / MANIFEST}: tool: not a tool model "
                                 f"({str(exc).splitlines()[0]})") from None
        self.states: list[ArmStateLine] = read_arm_states(folder / ARM_STATES)
        if not self.states:
            raise RecordingError(f"{folder / ARM_STATES}: no arm state recorded")
        self._by_event = {(s.event, s.index): s.state for s in self.states}
        self._frames: UltrasoundFrames | None = None
        self.current: ArmState = self.states[0].state
        self.users = 0

    @property
    def frames_loaded(self) -> bool:
        """Whether :attr:`frames` has been read."""
        return self._frames is not None

    @property
    def frames(self) -> UltrasoundFrames:
        """The recorded ultrasound frames (read on first use)."""
        if self._frames is None:
            self._frames = read_ultrasound(self.folder)
        return self._frames

    @property
    def captures(self) -> list[Path]:
        """The ``.db3`` files of the recorded captures, in order."""
        return [self.folder / str(name) for name in self.manifest.get("captures", [])]

    def state_of(self, event: str, index: int, device: str) -> ArmState:
        """The arm state recorded with ``event`` ``index``; it becomes the cursor.

        Raises:
            DeviceTimeout: the recording holds no such event.
        """
        try:
            state = self._by_event[(event, index)]
        except KeyError:
            raise DeviceTimeout(f"{self.folder / ARM_STATES}: no arm state of {event} "
                                f"{index} (the recording ends there)", device=device) from None
        self.current = state
        return state


_lock = threading.Lock()
_sessions: dict[Path, ReplaySession] = {}


def open_session(path: str | Path) -> ReplaySession:
    """The session of the recording at ``path`` (a run folder or its ``recording/``), shared
    by every device that opens the same folder until they have all released it.

    Raises:
        RecordingError: no recording there, or a damaged manifest or arm-state file.
    """
    folder = recording_folder(path)
    with _lock:
        session = _sessions.get(folder)
        if session is None:
            session = _sessions[folder] = ReplaySession(folder)
        session.users += 1
        return session


def release(session: ReplaySession) -> None:
    """One device is done with ``session``; the last one drops it."""
    with _lock:
        session.users -= 1
        if session.users <= 0:
            _sessions.pop(session.folder, None)
