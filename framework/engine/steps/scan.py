"""Execute the scan path: at each pose one ultrasound frame, run through the detector, its
detections lifted to 3-D target points in B (paper, Sec. II-D)."""

from __future__ import annotations

from typing import Any

import numpy as np

from autobiopsy.calibration.apply import time_offset_s
from autobiopsy.devices import Capability
from autobiopsy.engine.steps.base import Step, StepContext
from autobiopsy.imaging import detections_to_points
from autobiopsy.model import ContactSummary, MotionResult, UltrasoundFrame


def acquire(ctx: StepContext, index: int) -> tuple[UltrasoundFrame, Any]:
    """One US frame stamped with the probe pose from the arm's kinematics and the nominal
    tool (``T_B^U = T_B^E · T_E^U``), its index, and contact (the device's, else the arm's,
    else :func:`force_contact`). Returns the frame and the arm state read with it.

    With a calibrated time offset δ < 0 (frames show the probe −δ before their timestamp,
    ``rig.calibration``), the controller first holds the probe for −δ, so the frame paired
    with the arm's state now was taken at that state (the probe stands still at a scan pose;
    a frame taken on arrival would show it still arriving)."""
    arm, us = ctx.rig.one("arm"), ctx.rig.one("ultrasound")
    lag = -time_offset_s(getattr(ctx.rig, "calibration", None))
    ctl = ctx.rig.get("controller")
    if lag > 0 and ctl is not None:
        ctl.hold(arm, lag)
    frame = us.frame()
    st = arm.state()
    stamped = type(frame).model_validate({
        **dict(frame),
        "probe_pose": arm.tool.probe_pose(st.flange_pose),
        "index": index,
        "in_contact": (frame.in_contact if frame.in_contact is not None
                       else st.in_contact if st.in_contact is not None
                       else force_contact(arm, st, ctl)),
    })
    return stamped, st


def force_contact(arm: Any, state: Any, controller: Any) -> bool | None:
    """Skin contact inferred from the measured force when neither the probe nor the arm
    reports it (PLUS and the KST server do not): the force along the probe axis (the wrench's
    force, B, projected on U's z axis from the state's flange pose and the nominal tool;
    pushing into the skin > 0, N) above the controller's ``contact_threshold_n`` — the rule
    its force watchdog uses for the motions. None when the arm senses no force or the
    controller sets no threshold."""
    threshold = getattr(getattr(controller, "config", None), "contact_threshold_n", None)
    if threshold is None or not arm.has(Capability.FORCE_SENSING):
        return None
    z_b = (np.asarray(state.flange_pose.matrix, dtype=float)[:3, :3]
           @ np.asarray(arm.tool.T_E_U.matrix, dtype=float)[:3, 2])
    return bool(-float(np.asarray(state.wrench, dtype=float)[:3] @ z_b) > float(threshold))


class Scan(Step):
    """The controller follows the path; a frame and its detections at every pose reached.

    Target points are appended to ``target_points.npy`` as they are found, so a scan that
    fails keeps the 3-D points measured before the failure.
    """

    name = "scan"
    needs = ("arm", "controller", "ultrasound")
    consumes = ("path",)
    produces = ("frames", "detections", "target_points", "frame_sweeps")

    def run(self, ctx: StepContext) -> dict[str, Any]:
        arm, ctl = ctx.rig.one("arm"), ctx.rig.one("controller")
        detector = ctx.rig.get("detector")
        path = ctx.data["path"]
        save = ctx.profile.workflow.save_frames
        frames: list[UltrasoundFrame] = ctx.data.setdefault("frames", [])
        detections: list[Any] = ctx.data.setdefault("detections", [])
        points: list[np.ndarray] = ctx.data.setdefault("target_points", [])
        motions: list[MotionResult] = ctx.data.setdefault("motions", [])
        sweeps: list[int] = ctx.data.setdefault("frame_sweeps", [])
        sink = ctx.recorder.points_sink("target_points.npy")
        ctx.report.artifacts["target_points"] = "target_points.npy"
        report = ctx.report
        skipped = 0
        first_motion = len(motions)

        def at_waypoint(k: int, result: MotionResult) -> None:
            nonlocal skipped
            motions.append(result)
            if result.skipped:
                skipped += 1
                return
            frame, arm_state = acquire(ctx, len(frames))
            dets = detector.detect(frame) if detector is not None else []
            frames.append(frame)
            detections.append(dets)
            sweeps.append(int(path.sweep[k]))
            report.frames += 1
            report.frames_in_contact += int(bool(frame.in_contact))
            report.detections += len(dets)
            if dets:
                pts = detections_to_points(frame, dets)
                points.append(pts)
                sink.append(pts)
            ctx.recorder.frame(frame, dets, save == "all" or (save == "detections" and bool(dets)))
            ctx.notify("autobiopsy_frame_acquired", frame=frame, detections=dets,
                       arm_state=arm_state, run_id=ctx.run_id, run_dir=str(ctx.run_dir))

        ctl.follow(arm, path, at_waypoint)
        report.contact = contact_summary([m for m in motions[first_motion:] if not m.skipped],
                                         frames)
        ctx.save()
        return {"frames": report.frames, "in_contact": report.frames_in_contact,
                "skipped_poses": skipped, "detections": report.detections,
                "force_mean_n": report.contact.force_mean_n,
                "force_sd_n": report.contact.force_sd_n}


def contact_summary(motions: list[MotionResult],
                    frames: list[UltrasoundFrame]) -> ContactSummary:
    """Force and contact over the scan's motions (weighted by each motion's duration; the SD
    pools the spread within motions and between them) and the share of frames taken without
    contact."""
    lost = sum(1 for f in frames if not f.in_contact)
    frames_out = lost / len(frames) if frames else 0.0
    if not motions:
        return ContactSummary(frames_out_of_contact=frames_out)
    w = np.array([max(m.duration_s, 0.0) for m in motions])
    if w.sum() <= 0:
        w = np.ones(len(motions))
    w = w / w.sum()
    mean = np.array([m.force_mean_n for m in motions])
    sd = np.array([m.force_sd_n for m in motions])
    f_mean = float(w @ mean)
    second = float(w @ (sd**2 + mean**2))
    return ContactSummary(
        force_mean_n=f_mean,
        force_sd_n=float(np.sqrt(max(second - f_mean**2, 0.0))),
        force_max_n=max(m.force_max_n for m in motions),
        frames_out_of_contact=frames_out,
        path_out_of_contact=float(w @ np.array([m.out_of_contact_fraction for m in motions])),
        scan_time_s=float(sum(m.duration_s for m in motions)))
