"""``world: replay``: what the replay devices of a rig share: the recording they play (its
path: the world's ``params.path``, or the ``replay`` ultrasound's, stored here by that
device's factory) and the atlas the recorded run registered to (``workflow.atlas: world``
takes it). A recording holds no ground truth: no lesions, no needle."""

from __future__ import annotations

from typing import Any

from autobiopsy.context import BuildContext
from autobiopsy.devices import NeedleTruth, TrueLesion, World
from autobiopsy.errors import ConfigError
from autobiopsy.hardware.recording.formats import ATLAS, RecordingError
from autobiopsy.hardware.replay import session as sessions
from autobiopsy.hardware.replay.config import ReplayConfig
from autobiopsy.model import Atlas

__all__ = ["ReplayWorld", "make_world"]


class ReplayWorld(World):
    """The recorded run's atlas; no truth."""

    def __init__(self, config: ReplayConfig, context: BuildContext) -> None:
        self.config = config
        self.context = context
        #: The recording the rig plays: ``params.path``, else the ``replay`` ultrasound's
        #: (its factory stores it here), which the other replay devices then use.
        self.recording_path: str | None = config.path

    def _session(self) -> sessions.ReplaySession:
        if self.recording_path is None:
            raise RecordingError("world: no recording to replay (set "
                                 "devices.ultrasound.params.path to a --record run folder)")
        return sessions.open_session(self.recording_path)

    def atlas(self) -> Atlas:
        """The atlas of the recording (``atlas.json``).

        Raises:
            ConfigError: the recording holds none, or it is damaged (naming the file).
        """
        session = self._session()
        try:
            path = session.folder / ATLAS
            try:
                return Atlas.model_validate_json(path.read_text(encoding="utf-8"))
            except FileNotFoundError:
                raise ConfigError([f"{path}: missing (the recorded run loaded no atlas; set "
                                   "workflow.atlas to the atlas file it used)"]) from None
            except (OSError, ValueError) as exc:
                first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
                raise ConfigError([f"{path}: not an atlas file ({first})"]) from None
        except RecordingError as exc:
            raise ConfigError([str(exc)]) from None
        finally:
            sessions.release(session)

    def lesions_truth(self) -> list[TrueLesion]:
        """None known: a recording holds no ground truth."""
        return []

    def needle_truth(self) -> NeedleTruth | None:
        """None known."""
        return None

    def close(self) -> None:
        """Nothing to release."""

    def device_params(self, kind: str, plugin: str) -> dict[str, Any]:
        """Publishes nothing."""
        return {}


def make_world(config: ReplayConfig, context: BuildContext) -> ReplayWorld:
    """Factory of ``world: replay``."""
    return ReplayWorld(config, context)
