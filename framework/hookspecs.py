"""Hook specifications (pluggy). A plugin is a module or object with ``@autobiopsy.hookimpl``
functions named like these; it is found through the ``autobiopsy.plugins`` entry-point group.

Only :func:`autobiopsy_components` contributes behaviour; the others are observers that let a
viewer or a logger follow a run without touching the engine. Observers must be quick and must
not raise: an exception in an observer is logged with the plugin's name and ignored, and the
other observers of the same hook still run. As with any pluggy hook, an implementation may take
only the arguments it needs (``def autobiopsy_lesion_found(lesion): ...``).

A hook implementation whose name matches none of these (a misspelt observer) is an error when
the registry loads the plugin (pluggy's ``check_pending``).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import pluggy

if TYPE_CHECKING:
    from autobiopsy.components import ComponentSpec
    from autobiopsy.devices import ArmState
    from autobiopsy.model import (
        Atlas,
        Detection,
        Insertion,
        Lesion,
        RGBDCapture,
        ScanPath,
        StepRecord,
        TargetingResult,
        TrialReport,
        UltrasoundFrame,
    )
    from autobiopsy.tool import ToolModel

PROJECT = "autobiopsy"
hookspec = pluggy.HookspecMarker(PROJECT)
hookimpl = pluggy.HookimplMarker(PROJECT)


@hookspec
def autobiopsy_components() -> list[ComponentSpec]:  # type: ignore[empty-body]
    """Return the components this plugin provides.

    Each :class:`~autobiopsy.components.ComponentSpec` names a kind (a profile slot such as
    ``detector`` or ``arm``), a name unique within that kind, a pydantic ``Config`` model for
    its parameters and a factory ``factory(config, context) -> component``.
    """


@hookspec
def autobiopsy_step_started(step: str, run_id: str, run_dir: str) -> None:
    """A workflow step (or a per-lesion sub-step such as ``needle[0]``) is about to run;
    ``run_dir`` is the run folder."""


@hookspec
def autobiopsy_step_finished(record: StepRecord, run_id: str, run_dir: str) -> None:
    """A workflow step finished (ok, skipped, failed or interrupted); ``record`` holds its
    timing, status and summary."""


@hookspec
def autobiopsy_frame_acquired(
    frame: UltrasoundFrame, detections: list[Detection], arm_state: ArmState, tool: ToolModel,
    run_id: str, run_dir: str,
) -> None:
    """An ultrasound frame was acquired during the scan and run through the detector.

    ``frame.probe_pose`` is ``T_B^U`` (base frame, metres) at the time the frame shows (its
    timestamp plus a calibrated time offset); ``arm_state`` is the arm's state read with the
    frame (flange pose, measured contact force in newtons, arm clock), and ``tool`` the tool
    model the pose was stamped with (``T_E^U``, ``T_E^C``)."""


@hookspec
def autobiopsy_capture_acquired(
    capture: RGBDCapture, arm_state: ArmState, tool: ToolModel, run_id: str, run_dir: str,
) -> None:
    """An RGB-D capture was taken (``capture.camera_pose`` is ``T_B^C``, its cloud in B);
    ``arm_state`` is the arm's state read with it and ``tool`` the arm's nominal tool model
    (``T_E^U``, ``T_E^C``), so a recorder can keep what replaying the run needs."""


@hookspec
def autobiopsy_atlas_loaded(atlas: Atlas, run_id: str, run_dir: str) -> None:
    """The registration step loaded the atlas it registers to the capture (frame A, metres):
    the simulated patient's or a CT segmentation's."""


@hookspec
def autobiopsy_path_planned(path: ScanPath, run_id: str, run_dir: str) -> None:
    """The scan planner planned the scan path (probe poses ``T_B^U`` in B, metres, with the
    sweep and index of each), before the scan pre-flight and the scan."""


@hookspec
def autobiopsy_lesion_found(lesion: Lesion, run_id: str, run_dir: str) -> None:
    """The clusterer localised a lesion (centroid in B, metres)."""


@hookspec
def autobiopsy_insertion_finished(
    insertion: Insertion, results: list[TargetingResult], lesion: Lesion, run_id: str,
    run_dir: str,
) -> None:
    """A needle insertion finished and was evaluated (``results``: one per evaluator),
    before the needle is retracted."""


@hookspec
def autobiopsy_run_finished(report: TrialReport, run_dir: str, extra: dict[str, Any]) -> None:
    """The run ended (any status); ``report.json`` in ``run_dir`` is final.

    ``extra["data"]`` is what the steps produced, by name (``capture``, ``atlas``,
    ``registration``, ``patch``, ``path``, ``frames``, ``motions``, ``clusters``, ...; only
    those of the steps that ran), for an observer to read and not to change."""
