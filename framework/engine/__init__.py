"""The workflow engine and the run folder."""

from autobiopsy.engine.recorder import RunRecorder, default_run_dir
from autobiopsy.engine.rig import Rig, build_rig
from autobiopsy.engine.workflow import STEPS, Engine, run

__all__ = ["STEPS", "Engine", "Rig", "RunRecorder", "build_rig", "default_run_dir", "run"]
