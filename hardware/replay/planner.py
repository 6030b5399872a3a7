"""``planner: replay``: the scan path the recorded run planned, so the replayed scan visits the
recorded waypoints (and assigns each frame its recorded sweep) whatever the replayed
registration gives: the capture comes back through the ``.db3`` quantised to z16 depth and
the SDK's point cloud, so a re-planned path may have another number of poses than the
recording has frames."""

from __future__ import annotations

from pathlib import Path

from autobiopsy.context import BuildContext
from autobiopsy.errors import PlanningFailed
from autobiopsy.hardware.recording.formats import SCAN_PATH, RecordingError
from autobiopsy.hardware.replay import session as sessions
from autobiopsy.hardware.replay.config import ReplayConfig
from autobiopsy.hardware.replay.world import ReplayWorld
from autobiopsy.model import ScanPath, SkinPatch
from autobiopsy.stages import ScanPlanner

__all__ = ["ReplayPlanner", "make_planner"]


class ReplayPlanner(ScanPlanner):
    """Returns the recording's ``scan_path.json``; the patch is not used."""

    def _path(self) -> str:
        own = self.config.path  # type: ignore[attr-defined]
        if own is None and isinstance(self.context.world, ReplayWorld):
            own = self.context.world.recording_path
        if own is None:
            raise PlanningFailed("planner replay: no recording (set "
                                 "devices.ultrasound.params.path, with world: replay)")
        return str(own)

    def plan(self, patch: SkinPatch) -> ScanPath:
        """The recorded scan path (probe poses ``T_B^U``, metres, sweep and index of each).

        Raises:
            PlanningFailed: no recording, or its ``scan_path.json`` is missing or damaged
                (the message names the file).
        """
        del patch
        try:
            session = sessions.open_session(self._path())
        except RecordingError as exc:
            raise PlanningFailed(str(exc)) from None
        path = Path(session.folder) / SCAN_PATH
        try:
            return ScanPath.model_validate_json(path.read_text(encoding="utf-8"))
        except FileNotFoundError:
            raise PlanningFailed(f"{path}: missing (the recorded run planned no scan)") from None
        except (OSError, ValueError) as exc:
            first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            raise PlanningFailed(f"{path}: not a scan path ({first})") from None
        finally:
            sessions.release(session)


def make_planner(config: ReplayConfig, context: BuildContext) -> ReplayPlanner:
    """Factory of ``planner: replay``."""
    return ReplayPlanner(config, context)
