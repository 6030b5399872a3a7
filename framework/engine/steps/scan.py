"""Execute the scan path: at each pose one ultrasound frame, run through the detector, its
detections lifted to 3-D target points in B (paper, Sec. II-D)."""

from __future__ import annotations

from typing import Any

import numpy as np

from autobiopsy.calibration.apply import (
    record_states,
    state_track,
    time_offset_host_clock,
    time_offset_s,
)
from autobiopsy.devices import Capability
from autobiopsy.engine.steps.base import Step, StepContext
from autobiopsy.errors import CalibrationError
from autobiopsy.imaging import detections_to_points
from autobiopsy.model import ContactSummary, MotionResult, Pose, UltrasoundFrame


def acquire(ctx: StepContext, index: int) -> tuple[UltrasoundFrame, Any]:
    """One US frame stamped with the probe pose from the arm's kinematics and the
    calibrated tool (``T_B^U = T_B^E · T_E^U``), its index, and contact (the device's, else
    the arm's, else :func:`force_contact`). Returns the frame and the arm state read with it
    (after it: the arm now, whatever the frame's offset; contact, when it comes from the arm,
    is that state's).

    Without a calibrated time offset the pose is the arm's now. With one, δ (a frame stamped
    t was taken at t + δ; δ < 0 for late frames, ``rig.calibration``), the pose is the arm's
    at t + δ, interpolated in the arm's recorded states (:func:`stamp_pose`): the probe need
    not stand still, and nothing waits."""
    arm, us = ctx.rig.one("arm"), ctx.rig.one("ultrasound")
    ctl = ctx.rig.get("controller")
    delta = time_offset_s(getattr(ctx.rig, "calibration", None))
    if delta == 0.0:
        frame = us.frame()
        st = arm.state()
        probe = arm.tool.probe_pose(st.flange_pose)
    else:
        frame, st, probe = stamp_pose(ctx, delta)
    stamped = type(frame).model_validate({
        **dict(frame),
        "probe_pose": probe,
        "index": index,
        "in_contact": (frame.in_contact if frame.in_contact is not None
                       else st.in_contact if st.in_contact is not None
                       else force_contact(arm, st, ctl)),
    })
    return stamped, st


def stamp_pose(ctx: StepContext, delta_s: float) -> tuple[UltrasoundFrame, Any, Pose]:
    """A frame, the arm's state read after it, and the probe pose (B) at the frame's time +
    ``delta_s`` (s): the flange pose interpolated (linear, slerp) in the arm's state track
    (:func:`autobiopsy.calibration.apply.record_states`, on the calibration's clock: the
    frame's ``host_time_s`` and the states' when the calibration used the host clock, else
    the frame's ``timestamp`` and the states' ``time_s``), times the calibrated tool.

    When the track does not reach that time:

    - before its oldest state (the first frame after the recording began, or after the arm
      stood unrecorded): the controller holds the probe once for −δ (δ < 0) and a new frame
      is taken, which the states recorded during the hold cover (the earlier mechanism, once);
    - after its newest (δ > 0, or a frame stamped ahead of the arm): the controller holds for
      the difference and the arm's state is read again;
    - still outside (no controller, δ > 0 with an old frame, or clocks that do not meet): the
      nearest end of the track, with a warning naming how far off it is.

    Raises:
        CalibrationError: the calibration was made on the host clock but the frame or the
            arm's states carry no ``host_time_s``.
    """
    arm, us = ctx.rig.one("arm"), ctx.rig.one("ultrasound")
    ctl = ctx.rig.get("controller")
    rec = state_track(arm)
    if rec is None:  # a calibration set on the rig without apply(): record from now on
        rec = record_states(arm, host_clock=time_offset_host_clock(ctx.rig.calibration))

    def frame_time(frame: UltrasoundFrame) -> float:
        t = frame.host_time_s if rec.host_clock else frame.timestamp
        if t is None or rec.missing_host_time:
            raise CalibrationError(
                "the time offset was calibrated on the host clock (extra.host_clock), but "
                + ("the ultrasound frames" if t is None else "the arm's states")
                + " carry no host_time_s: calibrate again on this rig")
        return float(t) + delta_s

    frame = us.frame()
    st = arm.state()
    t_q = frame_time(frame)
    track = rec.track
    if not track.covers(t_q) and ctl is not None:
        oldest, newest = track.oldest_s, track.newest_s
        if delta_s < 0.0 and (oldest is None or t_q < oldest):
            ctx.log.info("the arm's recorded states do not reach back to a frame's time + "
                         "offset: the probe holds %.1f ms once and a new frame is taken",
                         -1e3 * delta_s)
            ctl.hold(arm, -delta_s)
            frame = us.frame()
            st = arm.state()
            t_q = frame_time(frame)
        elif newest is not None and t_q > newest:
            ctl.hold(arm, t_q - newest)
            st = arm.state()
    if not track.covers(t_q):
        oldest, newest = track.oldest_s, track.newest_s
        assert oldest is not None and newest is not None  # arm.state() was recorded
        nearest = oldest if t_q < oldest else newest
        ctx.log.warning("a frame's time + offset (%.4f s) lies %.1f ms outside the arm's "
                        "recorded states (%.4f to %.4f s): stamped with the nearest one",
                        t_q, 1e3 * abs(t_q - nearest), oldest, newest)
        t_q = nearest
    flange = Pose(matrix=track.at(t_q), parent="B", child="E")
    return frame, st, arm.tool.probe_pose(flange)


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
                       arm_state=arm_state, tool=arm.tool, run_id=ctx.run_id,
                       run_dir=str(ctx.run_dir))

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
