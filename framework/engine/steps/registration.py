"""Register the patient's point cloud to the CT atlas (ATIR: keypoints, then ICP)."""

from __future__ import annotations

from typing import Any

from autobiopsy.atlases import load_atlas
from autobiopsy.engine.steps.base import Step, StepContext


class Register(Step):
    """Load the profile's atlas and register it to the capture."""

    name = "registration"
    needs = ("registration",)
    consumes = ("capture", "keypoints")
    produces = ("atlas", "registration")

    def run(self, ctx: StepContext) -> dict[str, Any]:
        atlas = load_atlas(ctx.profile.workflow.atlas, ctx.profile.source, ctx.rig.world,
                           organ=ctx.profile.workflow.organ)
        ctx.notify("autobiopsy_atlas_loaded", atlas=atlas, run_id=ctx.run_id,
                   run_dir=str(ctx.run_dir))
        reg = ctx.rig.one("registration").register(ctx.data["capture"], ctx.data["keypoints"],
                                                   atlas)
        ctx.data["atlas"], ctx.data["registration"] = atlas, reg
        ctx.report.registration = reg
        return {"fitness": reg.fitness, "inlier_rmse_mm": 1e3 * reg.inlier_rmse_m,
                "iterations": reg.iterations}
