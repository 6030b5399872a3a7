"""Per lesion: plan the needle, move the probe there, re-aim from the reached pose, insert,
evaluate, retract (paper, Sec. II-E). Each lesion is a recorded sub-step ``needle[<label>]``."""

from __future__ import annotations

import functools
from typing import Any

import numpy as np

from autobiopsy.calibration.apply import guide_offset_rad
from autobiopsy.devices import NeedleWait, takes_wait
from autobiopsy.engine.steps.base import Step, StepContext, StepSkipped
from autobiopsy.engine.steps.preflight import check_probe_pose
from autobiopsy.engine.steps.scan import acquire
from autobiopsy.errors import EvaluationFailed, NeedleError, TargetUnreachable
from autobiopsy.imaging import pixels_to_base
from autobiopsy.model import Insertion, Lesion


class Needles(Step):
    """The needle for each lesion, largest first, at most ``workflow.max_lesions``.

    A lesion is skipped (reported as not targeted, with the reason) when fewer than
    ``workflow.min_support_frames`` scan frames detected it, when the planner finds no safe
    plan, when the plan is deeper than ``safety.max_insertion_depth_m``, when its probe pose
    lies outside the safety workspace, when the move there would touch the table or the body
    (``safety.preflight``), when the move there is skipped or does not reach it,
    when the guide cannot reach the lesion from the pose reached, or when the frame taken at
    the reached pose does not show the lesion where the plan expects it
    (``workflow.confirm_before_insert``; the frame is saved as ``frames/unconfirmed_<label>
    .png``). The needle never goes in from a pose that was not planned, reached and confirmed.

    An evaluator that cannot evaluate an insertion (``EvaluationFailed``) is recorded in the
    sub-step's summary and the run goes on with the next lesion.
    """

    name = "needles"
    needs = ("needle_planner", "needle_driver", "arm", "controller")
    consumes = ("lesions", "patch")
    produces = ("insertions",)

    def run(self, ctx: StepContext) -> dict[str, Any]:
        ctx.data["insertions"] = []
        lesions = sorted(ctx.data["lesions"], key=lambda les: -les.point_count)
        targeted: list[int] = []
        skipped: list[int] = []
        for lesion in lesions[: ctx.profile.workflow.max_lesions]:
            done = ctx.substep(f"needle[{lesion.label}]",
                               functools.partial(self.one, ctx, lesion))
            (targeted if done is not None else skipped).append(lesion.label)
        errors = [r.error_m for r in ctx.report.results if r.error_m is not None]
        return {"lesions_targeted": len(targeted), "not_targeted": skipped,
                "mean_error_mm": 1e3 * float(np.mean(errors)) if errors else None}

    def one(self, ctx: StepContext, lesion: Lesion) -> dict[str, Any]:
        """Target one lesion; raises :class:`StepSkipped` before the needle moves when the
        lesion cannot be targeted safely."""
        rig, safety, flow = ctx.rig, ctx.profile.safety, ctx.profile.workflow
        arm, ctl, needle = rig.one("arm"), rig.one("controller"), rig.one("needle_driver")
        planner = rig.one("needle_planner")
        if lesion.support_frames < flow.min_support_frames:
            raise StepSkipped(f"seen in {lesion.support_frames} scan frame(s), fewer than "
                              f"workflow.min_support_frames = {flow.min_support_frames}")
        try:
            plan = planner.plan(lesion, ctx.data["patch"], arm.tool)
        except (NeedleError, TargetUnreachable) as exc:
            raise StepSkipped(f"no safe plan: {exc}", exc) from exc
        if plan.depth_m > safety.max_insertion_depth_m:
            raise StepSkipped(f"planned depth {plan.depth_m * 1e3:.1f} mm exceeds the "
                              f"{safety.max_insertion_depth_m * 1e3:.1f} mm limit",
                              NeedleError("too deep"))
        ctx.report.plans.append(plan)
        if not ctl.in_workspace(plan.probe_pose):
            raise StepSkipped("the planned probe pose is outside the safety workspace",
                              TargetUnreachable("outside the safety workspace"))
        check_probe_pose(ctx, plan.probe_pose, f"probe pose of lesion {lesion.label}")
        t_start = ctx.device_time() or 0.0
        try:
            motion = ctl.move_to(arm, plan.probe_pose, contact=True)
        except TargetUnreachable as exc:
            raise StepSkipped(f"the planned probe pose is unreachable: {exc}", exc) from exc
        ctx.data.setdefault("motions", []).append(motion)
        if motion.skipped or not motion.reached:
            why = motion.note or f"{motion.position_error_m * 1e3:.1f} mm away"
            raise StepSkipped(f"the probe did not reach the planned pose ({why})",
                              TargetUnreachable("planned pose not reached"))
        try:
            plan = planner.aim(plan, arm.probe_pose(), arm.tool)
        except (NeedleError, TargetUnreachable) as exc:
            raise StepSkipped(f"no safe aim from the reached pose: {exc}", exc) from exc
        confirmed_mm = self.confirm(ctx, lesion, plan.target)
        # the controller keeps holding the probe while the needle moves (takes_wait): one
        # wait per needle move, from the controller's holder when it has one (its set-up is
        # kept across the move's hundreds of waits), else a hold per wait
        holder = getattr(ctl, "holder", None)
        waits = takes_wait(needle.insert)

        def hold() -> dict[str, NeedleWait]:
            if not waits:
                return {}
            return {"wait": holder(arm) if holder is not None else lambda dt: ctl.hold(arm, dt)}

        # the guide's calibrated offset (true − commanded): command the angle that gives the plan's
        command = plan.angle_rad - guide_offset_rad(getattr(rig, "calibration", None))
        guide = arm.tool.needle_guide
        if not guide.angle_min_rad - 1e-9 <= command <= guide.angle_max_rad + 1e-9:
            raise StepSkipped(f"the guide angle {np.rad2deg(command):.1f}° (planned "
                              f"{np.rad2deg(plan.angle_rad):.1f}° less the calibrated offset) is "
                              "outside the guide's range", TargetUnreachable("guide range"))
        needle.set_angle(command, **hold())
        ctx.data["needle_inserted"] = True
        st = needle.insert(plan.depth_m, **hold())
        t_end = ctx.device_time() or t_start
        frames = [acquire(ctx, len(ctx.data.get("frames", [])) + i)[0]
                  for i in range(flow.needle_frames)]
        insertion = Insertion(plan=plan, achieved_angle_rad=st.angle_rad,
                              achieved_depth_m=st.depth_m, probe_pose=arm.probe_pose(),
                              duration_s=max(0.0, t_end - t_start))
        ctx.report.insertions.append(insertion)
        ctx.data["insertions"].append(insertion)
        ctx.save()
        summary: dict[str, Any] = {"depth_mm": 1e3 * st.depth_m,
                                   "angle_deg": float(np.rad2deg(st.angle_rad)),
                                   "time_s": insertion.duration_s}
        if confirmed_mm is not None:
            summary["confirmed_offset_mm"] = confirmed_mm
        results = []
        for name, evaluator in rig.named("evaluator"):
            try:
                result = evaluator.evaluate(insertion, lesion, frames)
            except EvaluationFailed as exc:
                ctx.log.warning("evaluator %s on lesion %d: %s", name, lesion.label, exc)
                summary[f"evaluation_failed[{name}]"] = str(exc)
                continue
            result = type(result).model_validate({**dict(result), "evaluator": name})
            ctx.report.results.append(result)
            results.append(result)
            summary["error_mm" if len(results) == 1 else f"error_mm[{name}]"] = (
                None if result.error_m is None else 1e3 * result.error_m)
        ctx.notify("autobiopsy_insertion_finished", insertion=insertion, results=results,
                   lesion=lesion, run_id=ctx.run_id, run_dir=str(ctx.run_dir))
        needle.retract(**hold())
        ctx.data["needle_inserted"] = False
        return summary

    def confirm(self, ctx: StepContext, lesion: Lesion, target: np.ndarray) -> float | None:
        """Image at the reached pose and check the detector sees the lesion within
        ``workflow.confirm_tolerance_mm`` of the plan's ``target`` (B); returns the offset
        (mm) of the nearest detection, or None when confirmation is off or there is no
        detector. Raises :class:`StepSkipped` (the frame saved) when it does not."""
        flow = ctx.profile.workflow
        detector = ctx.rig.get("detector")
        if not flow.confirm_before_insert or detector is None:
            return None
        frame, _ = acquire(ctx, len(ctx.data.get("frames", [])))
        dets = detector.detect(frame)
        offsets = ([float(np.linalg.norm(c - target)) * 1e3
                    for c in pixels_to_base(frame, np.array([d.center_px for d in dets]))]
                   if dets else [])
        nearest = min(offsets, default=None)
        if nearest is not None and nearest <= flow.confirm_tolerance_mm:
            return nearest
        name = f"frames/unconfirmed_{lesion.label}.png"
        ctx.recorder.save_png(name, frame.image)
        seen = "no detection" if nearest is None else f"the nearest detection {nearest:.1f} mm"
        raise StepSkipped(f"unconfirmed: at the reached pose the detector shows {seen} from the "
                          f"plan's target (tolerance {flow.confirm_tolerance_mm:.1f} mm); "
                          f"frame saved as {name}")
