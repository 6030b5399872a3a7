"""Fault-injecting fake components for engine tests: a kinematic arm and quick stand-ins for
every stage. Each fake takes ``fail: true`` (raise its kind's error) and records calls in a
shared journal so tests can check the engine's order and safe actions."""

from __future__ import annotations

import time
from typing import Any, ClassVar

import numpy as np
from pydantic import BaseModel, ConfigDict

from autobiopsy import hookimpl
from autobiopsy import transforms as tf
from autobiopsy.components import ComponentSpec
from autobiopsy.devices import (
    Arm,
    ArmState,
    Capability,
    DepthCamera,
    NeedleDriver,
    NeedleState,
    NeedleTruth,
    RobotDescription,
    TrueLesion,
    UltrasoundSource,
    World,
)
from autobiopsy.errors import (
    ClusteringFailed,
    DetectionFailed,
    DeviceTimeout,
    EvaluationFailed,
    ForceLimitExceeded,
    KeypointsNotFound,
    NeedleError,
    PlanningFailed,
    RegistrationFailed,
)
from autobiopsy.model import (
    Atlas,
    ClusterResult,
    Detection,
    Insertion,
    Keypoints,
    Lesion,
    MotionResult,
    NeedlePlan,
    PointCloud,
    Pose,
    RegistrationResult,
    RGBDCapture,
    ScanPath,
    SkinPatch,
    SurfaceMesh,
    TargetingResult,
    UltrasoundFrame,
)
from autobiopsy.stages import (
    Clusterer,
    Controller,
    Evaluator,
    KeypointDetector,
    LesionDetector,
    NeedlePlanner,
    Registration,
    ScanPlanner,
)
from autobiopsy.testing import samples
from autobiopsy.tool import ToolModel

JOURNAL: list[str] = []


class FakeConfig(BaseModel):
    """``fail``: raise the kind's error; ``fail_after``: raise on the N-th call (1-based);
    ``interrupt``: raise KeyboardInterrupt instead; ``sleep_s``: wall time each call takes
    (``retract_sleep_s`` for the needle's retraction); ``reached``: what the controller
    reports for contact moves; ``probe_offset_m``: the needle planner's probe position
    relative to the lesion; ``blind_after``: the detector finds nothing after that many
    calls."""

    model_config = ConfigDict(extra="forbid")

    fail: bool = False
    fail_after: int | None = None
    interrupt: bool = False
    sleep_s: float = 0.0
    retract_sleep_s: float = 0.0
    reached: bool = True
    blind_after: int | None = None
    probe_offset_m: tuple[float, float, float] = (0.0, 0.0, 0.05)


class _Faulty:
    error: ClassVar[type[Exception]] = RuntimeError
    config: FakeConfig

    def _call(self, what: str) -> None:
        JOURNAL.append(what)
        if self.config.sleep_s:
            time.sleep(self.config.sleep_s)
        self._calls = getattr(self, "_calls", 0) + 1
        cfg = self.config
        due = cfg.fail or (cfg.fail_after is not None and self._calls >= cfg.fail_after)
        if due and cfg.interrupt:
            raise KeyboardInterrupt
        if due:
            raise self._make_error(what)

    def _make_error(self, what: str) -> Exception:
        return self.error(f"injected fault in {what}")


class FakeWorld(World):
    def __init__(self, config: FakeConfig, context: Any) -> None:
        self.closed = False
        self.needle: NeedleTruth | None = None

    def close(self) -> None:
        JOURNAL.append("world.close")
        self.closed = True

    def lesions_truth(self) -> list[TrueLesion]:
        return [TrueLesion(label=0, center=np.array([0.55, 0.0, 0.15]), radius_m=0.008)]

    def needle_truth(self) -> NeedleTruth | None:
        return self.needle

    def atlas(self) -> Atlas:
        verts = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], dtype=float) * 0.1
        mesh = SurfaceMesh(vertices=verts, triangles=np.array([[0, 1, 2]]))
        return Atlas(skin=mesh, organs={"liver": mesh}, keypoints={"navel": np.zeros(3)})


class FakeArm(_Faulty, Arm):
    """Kinematic arm: a move teleports the flange; each move takes 0.5 s of arm time."""

    capabilities = frozenset({Capability.JOINT_POSITION, Capability.CONTACT_SENSING})
    error = DeviceTimeout

    def __init__(self, config: FakeConfig, context: Any) -> None:
        super().__init__(config, context)
        self.flange = np.eye(4)
        self.time_s = 0.0
        self.stopped = False
        self._tool = ToolModel()

    def _make_error(self, what: str) -> Exception:
        return DeviceTimeout("no answer in 0.5 s", device="arm")

    def _connect(self) -> None:
        JOURNAL.append("arm.connect")

    def _close(self) -> None:
        JOURNAL.append("arm.close")

    @property
    def description(self) -> RobotDescription:
        z = np.zeros(7)
        return RobotDescription(urdf_path="", base_link="b", flange_link="e",
                                joint_names=[f"j{i}" for i in range(7)], q_min=z - 3,
                                q_max=z + 3, dq_max=z + 1, tau_max=z + 100, home_q=z)

    @property
    def tool(self) -> ToolModel:
        return self._tool

    @property
    def control_period_s(self) -> float:
        return 1e-3

    def state(self) -> ArmState:
        self._require_connected()
        z = np.zeros(7)
        return ArmState(time_s=self.time_s, q=z, dq=z, tau=z,
                        flange_pose=Pose(matrix=self.flange, parent="B", child="E"),
                        in_contact=True)

    def teleport(self, probe_pose: Pose) -> None:
        self._call("arm.move")
        self.flange = self._tool.flange_for_probe(probe_pose).matrix
        self.time_s += 0.5

    def stop(self) -> None:
        JOURNAL.append("arm.stop")
        self.stopped = True


class FakeController(_Faulty, Controller):
    error = ForceLimitExceeded

    def _make_error(self, what: str) -> Exception:
        return ForceLimitExceeded(14.0, self.context.safety.force_limit_n)

    def move_to(self, arm: Arm, target: Pose, *, contact: bool = True) -> MotionResult:
        self._call("controller.move_to")
        assert isinstance(arm, FakeArm)
        arm.teleport(target)
        return MotionResult(reached=self.config.reached or not contact,
                            final_pose=arm.probe_pose(), position_error_m=0.0,
                            force_n=5.0 if contact else 0.0, in_contact=contact,
                            duration_s=0.5, force_mean_n=5.0 if contact else 0.0)


class FakeCamera(_Faulty, DepthCamera):
    error = DeviceTimeout

    def _connect(self) -> None:
        JOURNAL.append("camera.connect")

    def _close(self) -> None:
        JOURNAL.append("camera.close")

    def capture(self) -> RGBDCapture:
        self._require_connected()
        self._call("camera.capture")
        pts = np.array([[0.0, 0.0, 0.5], [0.01, 0.0, 0.5], [0.0, 0.01, 0.5]])
        return RGBDCapture(rgb=np.zeros((4, 4, 3), np.uint8),
                           depth=np.full((4, 4), 0.5, np.float32), intrinsics=np.eye(3),
                           cloud=PointCloud(points=pts, frame="C"))


class FakeUltrasound(_Faulty, UltrasoundSource):
    error = DeviceTimeout

    def _connect(self) -> None:
        JOURNAL.append("ultrasound.connect")

    def _close(self) -> None:
        JOURNAL.append("ultrasound.close")

    def frame(self) -> UltrasoundFrame:
        self._require_connected()
        self._call("ultrasound.frame")
        return samples.ultrasound_frame(with_lesion=True).model_copy(update={"probe_pose": None})


class FakeNeedle(_Faulty, NeedleDriver):
    error = NeedleError

    def __init__(self, config: FakeConfig, context: Any) -> None:
        super().__init__(config, context)
        self.angle = 0.0
        self.depth = 0.0

    def _connect(self) -> None:
        JOURNAL.append("needle.connect")

    def _close(self) -> None:
        JOURNAL.append("needle.close")

    def state(self) -> NeedleState:
        return NeedleState(angle_rad=self.angle, depth_m=self.depth, homed=True)

    def home(self) -> NeedleState:
        self._call("needle.home")
        self.angle = self.depth = 0.0
        return self.state()

    def set_angle(self, angle_rad: float) -> NeedleState:
        self._call("needle.set_angle")
        self.angle = angle_rad
        return self.state()

    def insert(self, depth_m: float) -> NeedleState:
        self._call("needle.insert")
        self.depth = depth_m
        return self.state()

    def retract(self) -> NeedleState:
        JOURNAL.append("needle.retract")
        if self.config.retract_sleep_s:
            time.sleep(self.config.retract_sleep_s)
        JOURNAL.append("needle.retracted")
        self.depth = 0.0
        return self.state()

    def stop(self) -> None:
        JOURNAL.append("needle.stop")


class FakeKeypoints(_Faulty, KeypointDetector):
    error = KeypointsNotFound

    def detect(self, capture: RGBDCapture) -> Keypoints:
        self._call("keypoints.detect")
        return Keypoints(positions={"navel": capture.cloud.points[0]})


class FakeRegistration(_Faulty, Registration):
    error = RegistrationFailed

    def register(self, capture: RGBDCapture, keypoints: Keypoints,
                 atlas: Atlas) -> RegistrationResult:
        self._call("registration.register")
        return RegistrationResult(transform=Pose.identity(child="A"), fitness=1.0,
                                  inlier_rmse_m=0.0, iterations=1)

    def skin_patch(self, registration: RegistrationResult, atlas: Atlas, capture: RGBDCapture,
                   organ: str) -> SkinPatch:
        self._call("registration.skin_patch")
        return samples.skin_patch(organ)


class FakePlanner(_Faulty, ScanPlanner):
    error = PlanningFailed

    def plan(self, patch: SkinPatch) -> ScanPath:
        self._call("planner.plan")
        poses = [tf.make(tf.rotx(np.pi), [0.5 + 0.01 * k, 0.0, 0.2]) for k in range(3)]
        return ScanPath(poses=np.array(poses), sweep=np.zeros(3, np.int64),
                        index=np.arange(3, dtype=np.int64))


class FakeDetector(_Faulty, LesionDetector):
    error = DetectionFailed

    def detect(self, frame: UltrasoundFrame) -> list[Detection]:
        self._call("detector.detect")
        blind = self.config.blind_after
        if min(frame.image.shape) < 300 or (blind is not None and self._calls > blind):
            return []
        px = np.array([[256, 250], [257, 250], [256, 251]], dtype=np.int32)
        return [Detection(center_px=np.array([256.0, 250.0]), radius_px=30.0, score=0.9,
                          pixels=px, frame_index=frame.index)]


class FakeClusterer(_Faulty, Clusterer):
    error = ClusteringFailed

    def fit_predict(self, points: np.ndarray) -> np.ndarray:
        return np.zeros(len(points), dtype=np.int64)

    def cluster(self, points: np.ndarray) -> ClusterResult:
        self._call("clusterer.cluster")
        if len(points) == 0:
            raise ClusteringFailed("no points")
        c = points.mean(axis=0)
        les = Lesion(label=0, centroid=c, extent=np.ptp(points, axis=0),
                     point_count=len(points), confidence=1.0)
        return ClusterResult(lesions=[les], input_count=len(points))


class FakeNeedlePlanner(_Faulty, NeedlePlanner):
    error = NeedleError

    def plan(self, lesion: Lesion, patch: SkinPatch, tool: ToolModel) -> NeedlePlan:
        self._call("needle_planner.plan")
        offset = np.asarray(self.config.probe_offset_m)
        probe = Pose.from_rt(tf.rotx(np.pi), lesion.centroid + offset, child="U")
        return NeedlePlan(lesion_label=lesion.label, probe_pose=probe, target=lesion.centroid,
                          insertion_point=lesion.centroid + np.array([0, 0, 0.05]), angle_rad=0.6,
                          depth_m=0.06)


class FakeEvaluator(_Faulty, Evaluator):
    error = EvaluationFailed

    def evaluate(self, insertion: Insertion, lesion: Lesion,
                 frames: list[UltrasoundFrame]) -> TargetingResult:
        self._call("evaluator.evaluate")
        return TargetingResult(lesion_label=lesion.label, error_m=0.002, tip_error_m=0.003,
                               needle_axis=np.array([0, 0, -1.0]), needle_point=lesion.centroid,
                               target_true=lesion.centroid, hit=True, method="fake")


FACTORIES: dict[str, Any] = {
    "world": FakeWorld, "arm": FakeArm, "camera": FakeCamera, "ultrasound": FakeUltrasound,
    "needle_driver": FakeNeedle, "keypoints": FakeKeypoints, "registration": FakeRegistration,
    "planner": FakePlanner, "controller": FakeController, "detector": FakeDetector,
    "clusterer": FakeClusterer, "needle_planner": FakeNeedlePlanner, "evaluator": FakeEvaluator,
}


@hookimpl
def autobiopsy_components() -> list[ComponentSpec]:
    return [ComponentSpec(kind=k, name="fake", config=FakeConfig, factory=f,
                          summary=f"fault-injecting fake {k}") for k, f in FACTORIES.items()]


def full_profile_data(**overrides: dict[str, Any]) -> dict[str, Any]:
    """A profile dict using the fakes in every slot; ``overrides`` maps slot kind to params."""
    def slot(kind: str) -> dict[str, Any]:
        return {"plugin": "fake", "params": dict(overrides.get(kind, {}))}

    return {
        "name": "fake",
        "seed": 1,
        "world": slot("world"),
        "devices": {k: slot(k) for k in ("arm", "camera", "ultrasound", "needle_driver")},
        "stages": {k: slot(k) for k in ("keypoints", "registration", "planner", "controller",
                                        "detector", "clusterer", "needle_planner", "evaluator")},
        "workflow": {"volume_voxel_mm": 0},
    }


class Seen:
    """An observer that records what the engine handed the observers: the frames as stamped,
    the lesions found and the steps started, in order."""

    def __init__(self) -> None:
        self.frames: list[Any] = []
        self.lesions: list[Any] = []
        self.steps: list[str] = []

    @hookimpl
    def autobiopsy_frame_acquired(self, frame: Any) -> None:
        self.frames.append(frame)

    @hookimpl
    def autobiopsy_lesion_found(self, lesion: Any) -> None:
        self.lesions.append(lesion)

    @hookimpl
    def autobiopsy_step_started(self, step: str) -> None:
        self.steps.append(step)
