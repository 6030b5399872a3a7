"""Capture the RGB-D frame and stamp it with the camera pose from the arm's kinematics."""

from __future__ import annotations

from typing import Any

from autobiopsy.engine.steps.base import Step, StepContext
from autobiopsy.model import Pose


class Capture(Step):
    """One RGB-D capture; its cloud is moved into the base frame B with ``T_B^C``."""

    name = "capture"
    needs = ("arm", "camera")
    produces = ("capture",)

    def run(self, ctx: StepContext) -> dict[str, Any]:
        arm, camera = ctx.rig.one("arm"), ctx.rig.one("camera")
        raw = camera.capture()
        state = arm.state()
        T_B_C = arm.tool.camera_pose(state.flange_pose)
        cloud = raw.cloud if raw.cloud.frame == "B" else raw.cloud.transformed(
            Pose(matrix=T_B_C.matrix, parent="B", child=raw.cloud.frame))
        capture = type(raw).model_validate({**dict(raw), "cloud": cloud,
                                            "camera_pose": T_B_C})
        ctx.data["capture"] = capture
        ctx.notify("autobiopsy_capture_acquired", capture=capture, arm_state=state,
                   tool=arm.tool, run_id=ctx.run_id, run_dir=str(ctx.run_dir))
        files = ctx.recorder.capture(capture)
        ctx.report.artifacts.update({f"capture_{k}": v for k, v in files.items()})
        return {"points": len(cloud), "image": list(capture.rgb.shape[:2])}
