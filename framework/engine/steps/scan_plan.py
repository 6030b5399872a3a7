"""Plan the scan path over the skin patch (n sweeps × m poses)."""

from __future__ import annotations

from typing import Any

from autobiopsy.engine.steps.base import Step, StepContext


class PlanScan(Step):
    """The scan planner on the ROI."""

    name = "scan_plan"
    needs = ("planner",)
    consumes = ("patch",)
    produces = ("path",)

    def run(self, ctx: StepContext) -> dict[str, Any]:
        path = ctx.rig.one("planner").plan(ctx.data["patch"])
        ctx.data["path"] = path
        ctx.notify("autobiopsy_path_planned", path=path, run_id=ctx.run_id,
                   run_dir=str(ctx.run_dir))
        return {"poses": len(path), "sweeps": len(set(path.sweep.tolist()))}
