"""Stage interfaces: one abstract base class per processing kind of the workflow.

A stage is built by its plugin's factory as ``cls(config, context)``; ``__init__`` stores the
validated config and the :class:`~autobiopsy.context.BuildContext` and does nothing else (no
device access, no heavy work). Stages are pure with respect to devices, except controllers,
which drive the arm they are handed.

All geometry is in the robot base frame B, in metres and radians, unless a docstring says
otherwise. Each stage raises only its own error family (see :mod:`autobiopsy.errors`).
"""

from __future__ import annotations

import abc
import logging
from collections.abc import Callable
from typing import TYPE_CHECKING, ClassVar

import numpy as np
from pydantic import BaseModel

from autobiopsy.calibration.model import CalibrationResult
from autobiopsy.context import BuildContext
from autobiopsy.devices import Arm, Capability
from autobiopsy.errors import ForceLimitExceeded, TargetUnreachable
from autobiopsy.model import (
    Atlas,
    ClusterResult,
    Detection,
    Insertion,
    Keypoints,
    Lesion,
    MotionResult,
    NeedlePlan,
    Pose,
    RegistrationResult,
    RGBDCapture,
    ScanPath,
    SkinPatch,
    TargetingResult,
    TruthSummary,
    UltrasoundFrame,
)
from autobiopsy.tool import ToolModel

if TYPE_CHECKING:
    from autobiopsy.engine.rig import Rig


class Stage(abc.ABC):  # noqa: B024 - a marker base; kinds declare the methods
    """Base of every processing stage."""

    kind: ClassVar[str] = "stage"

    def __init__(self, config: BaseModel, context: BuildContext) -> None:
        self.config = config
        self.context = context


class KeypointDetector(Stage):
    """Finds the anatomical landmarks (left chest, right chest, navel) in an RGB-D capture.
    Raises :class:`~autobiopsy.errors.KeypointsNotFound`."""

    kind = "keypoints"

    @abc.abstractmethod
    def detect(self, capture: RGBDCapture) -> Keypoints:
        """Landmarks in the capture cloud's frame (B once the engine has stamped it)."""


class Registration(Stage):
    """Registers the patient's point cloud to a CT atlas and finds an organ's skin patch.
    Raises :class:`~autobiopsy.errors.RegistrationFailed`."""

    kind = "registration"

    @abc.abstractmethod
    def register(
        self, capture: RGBDCapture, keypoints: Keypoints, atlas: Atlas
    ) -> RegistrationResult:
        """Atlas-to-base transform from the capture (cloud in B) and the landmarks."""

    @abc.abstractmethod
    def skin_patch(
        self, registration: RegistrationResult, atlas: Atlas, capture: RGBDCapture, organ: str
    ) -> SkinPatch:
        """The scan region: skin points above ``organ`` with outward normals (B)."""


class ScanPlanner(Stage):
    """Plans the probe's scan path over a skin patch (paper: n sweeps × m poses, probe z along
    the inward surface normal). Raises :class:`~autobiopsy.errors.PlanningFailed`."""

    kind = "planner"

    @abc.abstractmethod
    def plan(self, patch: SkinPatch) -> ScanPath:
        """Ordered probe poses ``T_B^U``."""


WaypointCallback = Callable[[int, MotionResult], None]


class Controller(Stage):
    """Moves the probe to poses with the arm it is handed (position or impedance control).

    Must stop the arm and raise :class:`~autobiopsy.errors.ForceLimitExceeded` when the
    contact force passes ``context.safety.force_limit_n``, and must skip (``skipped=True``)
    and report poses outside ``context.safety.workspace``. Raises only
    :class:`~autobiopsy.errors.ControlError` and device errors.
    """

    kind = "controller"

    @abc.abstractmethod
    def move_to(self, arm: Arm, target: Pose, *, contact: bool = True) -> MotionResult:
        """Bring the probe to ``target`` (``T_B^U``). ``contact`` says whether the target is
        on the skin (scan, insertion) or in free space (camera pose)."""

    def follow(self, arm: Arm, path: ScanPath, on_waypoint: WaypointCallback) -> list[MotionResult]:
        """Visit every waypoint in order, calling ``on_waypoint(k, result)`` at each (the engine
        grabs an ultrasound frame there). Poses outside the safety workspace, and poses the
        arm cannot reach (``TargetUnreachable``), are skipped and reported, as the paper skips
        points outside its safety workspace; every other error ends the scan."""
        results: list[MotionResult] = []
        for k in range(len(path)):
            target = path.pose(k)
            if not self.in_workspace(target):
                result = self._skipped(arm, target, "outside the safety workspace")
            else:
                try:
                    result = self.move_to(arm, target, contact=True)
                except TargetUnreachable as exc:
                    self.context.log.warning("waypoint %d skipped: %s", k, exc)
                    result = self._skipped(arm, target, f"unreachable: {exc}")
            results.append(result)
            on_waypoint(k, result)
        return results

    @staticmethod
    def _skipped(arm: Arm, target: Pose, why: str) -> MotionResult:
        here = arm.probe_pose()
        return MotionResult(reached=False, skipped=True, note=why, final_pose=here,
                            position_error_m=float(np.linalg.norm(here.translation
                                                                  - target.translation)))

    def in_workspace(self, target: Pose) -> bool:
        """Whether ``target``'s position lies in the safety workspace (True without one)."""
        box = self.context.safety.workspace
        return True if box is None else bool(box.contains(target.translation))

    def hold(self, arm: Arm, duration_s: float) -> MotionResult:
        """Keep the probe at its current set-point for ``duration_s`` seconds of the arm's
        clock (while the needle moves: ``NeedleDriver`` moves call it through their ``wait``),
        with the force watchdog active (``ForceLimitExceeded`` above
        ``context.safety.force_limit_n``, the arm stopped first).

        Controllers hold the way they control: stiffly under position control, compliantly
        under impedance (the probe yields by about F/k under the needle's force). Default, for
        controllers that do not override it: stream the joints the arm had when the holds
        began as position set-points (``Capability.JOINT_POSITION``; kept across holds that
        follow one another on the arm's clock — a needle move is a chain of short ones); an
        arm without joint position control is left to hold itself.
        """
        state = arm.state()
        start = arm.probe_pose(state)
        t0 = state.time_s
        limit = self.context.safety.force_limit_n
        force = 0.0
        if arm.has(Capability.JOINT_POSITION):
            held: tuple[np.ndarray, float] | None = getattr(self, "_held", None)
            if held is not None and held[1] == state.time_s:
                q = held[0]  # the previous hold ended just now: the same set-point
            else:
                q = np.asarray(state.q, dtype=float)
            z = start.rotation[:, 2]
            for _ in range(max(1, round(duration_s / arm.control_period_s))):
                state = arm.servo_joint_positions(q)
                force = -float(np.asarray(state.wrench[:3]) @ z)
                if force > limit:
                    arm.stop()
                    raise ForceLimitExceeded(force, limit)
            self._held = (q, state.time_s)
        here = arm.probe_pose(state)
        return MotionResult(reached=True, final_pose=here, force_n=force,
                            in_contact=state.in_contact,
                            duration_s=max(0.0, state.time_s - t0),
                            position_error_m=float(np.linalg.norm(here.translation
                                                                  - start.translation)))

    def release(self, arm: Arm) -> None:
        """Leave any special control mode (e.g. built-in impedance); default: nothing."""


class LesionDetector(Stage):
    """Finds lesion candidates in one ultrasound frame; must keep up with 20–60 fps.
    Raises :class:`~autobiopsy.errors.DetectionFailed`."""

    kind = "detector"

    @abc.abstractmethod
    def detect(self, frame: UltrasoundFrame) -> list[Detection]:
        """Detections in pixel coordinates of ``frame``."""


class Clusterer(Stage):
    """Groups 3-D target points into lesions (scikit-learn convention: label -1 is noise).
    Raises :class:`~autobiopsy.errors.ClusteringFailed`."""

    kind = "clusterer"

    @abc.abstractmethod
    def fit_predict(self, points: np.ndarray) -> np.ndarray:
        """Labels (N,) int64 for points (N, 3) in metres; -1 marks noise."""

    @abc.abstractmethod
    def cluster(self, points: np.ndarray) -> ClusterResult:
        """Lesions (centroid, extent, count, confidence) from points (N, 3) in metres."""


class NeedlePlanner(Stage):
    """Plans the probe pose, entry point, guide angle and depth for one lesion.
    Raises :class:`~autobiopsy.errors.NeedleError` (or TargetUnreachable)."""

    kind = "needle_planner"

    @abc.abstractmethod
    def plan(self, lesion: Lesion, patch: SkinPatch, tool: ToolModel) -> NeedlePlan:
        """A plan whose ``depth_m`` respects the guide's maximum."""

    def aim(self, plan: NeedlePlan, probe_pose: Pose, tool: ToolModel) -> NeedlePlan:
        """Re-aim ``plan`` from the probe pose the arm actually reached (``T_B^U``, measured
        after the move: under impedance control the probe presses into the skin and slides
        a little). Default: the guide angle and depth from :func:`autobiopsy.needle_geometry.
        aim`; raises ``TargetUnreachable`` when they leave the guide's range."""
        from autobiopsy.needle_geometry import aim

        guide = tool.needle_guide
        a = aim(plan.target, probe_pose, guide)
        limit = min(guide.max_depth_m, self.context.safety.max_insertion_depth_m)
        if not guide.angle_min_rad <= a.angle_rad <= guide.angle_max_rad or a.depth_m > limit:
            raise TargetUnreachable(
                f"from the reached probe pose lesion {plan.lesion_label} needs "
                f"{np.rad2deg(a.angle_rad):.1f}° and {a.depth_m * 1e3:.1f} mm")
        return plan.model_copy(update={"probe_pose": probe_pose, "angle_rad": a.angle_rad,
                                       "depth_m": a.depth_m})


class Evaluator(Stage):
    """Measures the targeting error of one insertion (paper: distance from the target to the
    needle line). Raises :class:`~autobiopsy.errors.EvaluationFailed`."""

    kind = "evaluator"

    @abc.abstractmethod
    def evaluate(self, insertion: Insertion, lesion: Lesion,
                 frames: list[UltrasoundFrame]) -> TargetingResult:
        """Evaluate ``insertion`` aimed at ``lesion``; ``frames`` are US frames taken with the
        needle inserted."""

    def assess(self, lesions: list[Lesion], registration: RegistrationResult | None,
               atlas: Atlas | None) -> TruthSummary | None:
        """How the run's perception compares with the truth, for an evaluator that knows it
        (the ``assessment`` step asks after the needles): the registered liver centroid's
        error (``registration`` maps ``atlas`` into B) and the one-to-one matching of the
        estimated ``lesions`` (B, m) to the true ones. The default knows no truth: None."""
        del lesions, registration, atlas
        return None


class Calibrator(Stage):
    """Measures one calibration of the rig (``autobiopsy calibrate KIND PROFILE``): the
    hand-eye ``T_E^C``, the probe ``T_E^U``, the needle guide's angle-to-pixel relation or the
    ultrasound time offset (``measures``). It drives the rig's devices itself (the arm through
    its joint motions, the guide, the sensors) and leaves the arm stopped.

    Raises :class:`~autobiopsy.errors.CalibrationError` when too few views are usable (the
    message says how many were and how many are needed), and device errors.
    """

    kind = "calibration"
    measures: ClassVar[str] = ""
    """The :data:`~autobiopsy.calibration.model.CalibrationKind` this calibrator measures."""

    @abc.abstractmethod
    def calibrate(self, rig: Rig, log: logging.Logger) -> CalibrationResult:
        """Run the calibration on ``rig`` (built from the profile, devices connected, its
        current calibration in ``rig.calibration``) and return the result, residuals before
        (nominal values) and after (calibrated values)."""


__all__ = [
    "Calibrator",
    "Clusterer",
    "Controller",
    "Evaluator",
    "KeypointDetector",
    "LesionDetector",
    "NeedlePlanner",
    "Registration",
    "ScanPlanner",
    "Stage",
    "WaypointCallback",
]
