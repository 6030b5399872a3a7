"""Ultrasound time-offset calibration: how much older a frame's image is than its timestamp.

The probe moves back and forth over a fixed point target (a bead, or a small lesion) along its
image's lateral axis while the arm's states are recorded at every control step and frames are
taken as they come. For a candidate offset δ (a frame stamped ``t`` was taken at ``t + δ``; a
latency L is δ = −L), every frame's target pixel is lifted to the base frame with the probe
pose of the arm at ``t + δ`` (nominal tool, :func:`autobiopsy.imaging.pixels_to_probe`): with
the right δ the lifted points of the fixed target coincide, with a wrong one they spread by the
probe's speed × the error, one way when it moves left and the other when it moves right. The
cost is their mean squared distance from their centroid; it is minimised over a coarse grid of
δ (``search_s``, ``grid_step_s``), then by golden-section search in the bracket around the
best grid point (to ``tolerance_s``). Back-and-forth motion keeps the target's pixel-dependent
detection bias (a function of where it is in the image, the same both ways) out of δ.

Only frames the arm's track covers for every δ tried are used (``t ± search_s`` within the
recorded states): a frame whose image predates the first recorded state would be lifted with
that state's pose (clamped), wrong by however far the probe moved meanwhile. That is why the
procedure holds the start pose for ``search_s`` before and after the sway, recording the arm:
on seed 2's simulated rig the first frame (stamped 33 ms after the sway began, showing the probe
17 ms before it, still settling after the contact approach) was 10.8 mm off and pulled the
estimate to 18 ms for 50.

Conventions: seconds; the result is :attr:`CalibrationResult.time_offset_s` = δ (true
acquisition time − timestamp); the engine pairs a frame with the arm's pose at
``timestamp + δ``, interpolated in the arm's states it records while an offset is calibrated
(``autobiopsy.calibration.apply.record_states``; ``acquire`` in
``autobiopsy.engine.steps.scan``), on the clock recorded here as ``extra.host_clock``. The
arm's clock and the frames'
timestamps must be one clock (the simulated rig's simulated time; on the lab's rig the host's
receive times of both streams).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray
from pydantic import Field

from autobiopsy.calibration.model import CalibrationResult, Views
from autobiopsy.context import BuildContext
from autobiopsy.errors import CalibrationError
from autobiopsy.imaging import pixels_to_probe, probe_to_pixels
from autobiopsy.model import Config, Pose
from autobiopsy.pose_track import PoseTrack, PoseTrackError
from autobiopsy.stages import Calibrator

FloatArray = NDArray[np.float64]

__all__ = ["TimeOffsetCalibrator", "TimeOffsetConfig", "TimeOffsetFit", "estimate_time_offset",
           "target_pixel"]


class TimeOffsetConfig(Config):
    """Parameters of the time-offset calibration (metres, seconds, radians).

    Attributes:
        target_m: the point target's position (B), roughly: the probe is put over it and the
            image searched around it (the estimate does not use it otherwise). Default: under
            the flat middle of ``profiles/sim-calibration.yaml``'s mannequin, 40 mm deep (put
            the simulated bead there: docs/calibration.md). A bead, not a large lesion: a
            17 mm foam target's centroid moves with its own shadow and the window (37 ms
            found for 50).
        depth_m: how deep below the probe face the target is imaged (the probe's face goes to
            ``target_m`` + ``depth_m`` along +z of B, pointing down).
        yaw_rad: the probe's turn about the vertical.
        amplitude_m: half the back-and-forth travel along the image's lateral axis.
        period_s: one back-and-forth; cycles: how many. Before and after the sway the probe
            holds the start pose for ``search_s`` (arm states recorded, frames taken), so that
            every frame used has an arm pose for every offset tried.
        frame_period_s: time between frames taken (the scanner's frame rate).
        search_s: the offsets tried lie in [−search_s, +search_s].
        grid_step_s: the coarse grid's step; tolerance_s: the refinement's.
        window_px: half-size of the search window for the target around its predicted pixel.
        min_views: fewest frames with the target found.
        max_rms_mm: largest spread of the lifted target at the best offset for a result: a
            fixed point target lifted with the right offset gathers within ~0.1 mm on the
            simulated rig; more means the frames did not track it (something brighter near
            it, or a moving target) and the offset found means nothing.
    """

    target_m: tuple[float, float, float] = (0.64, 0.0, 0.15)
    depth_m: float = Field(default=0.037, gt=0.005, le=0.15)
    yaw_rad: float = 0.0
    amplitude_m: float = Field(default=0.008, gt=0.0, le=0.03)
    period_s: float = Field(default=1.0, gt=0.1, le=20.0)
    cycles: int = Field(default=2, ge=1, le=50)
    frame_period_s: float = Field(default=0.033, gt=0.001, le=1.0)
    search_s: float = Field(default=0.2, gt=0.0, le=2.0)
    grid_step_s: float = Field(default=0.01, gt=0.0, le=0.5)
    tolerance_s: float = Field(default=1e-4, gt=0.0, le=0.01)
    window_px: float = Field(default=30.0, gt=5.0, le=512.0)
    min_views: int = Field(default=20, ge=5, le=10000)
    max_rms_mm: float = Field(default=0.5, gt=0.0, le=100.0)


@dataclass(frozen=True)
class TimeOffsetFit:
    """The result of :func:`estimate_time_offset`.

    Attributes:
        offset_s: δ, true acquisition time − timestamp (negative: frames are late).
        rms_before_mm: spread (RMS distance from their centroid) of the lifted target points
            with δ = 0; rms_after_mm: with the estimated δ.
        grid_s, grid_cost_mm2: the coarse grid and its costs (mean squared spread, mm²).
        used: how many frames were used (those the track covers over ±search_s).
    """

    offset_s: float
    rms_before_mm: float
    rms_after_mm: float
    grid_s: FloatArray
    grid_cost_mm2: FloatArray
    used: int = 0


def _spread_m2(pixels: FloatArray, poses: FloatArray, spacing_mm: Sequence[float],
               origin_px: Sequence[float]) -> float:
    p_u = pixels_to_probe(pixels, spacing_mm, origin_px)
    p_b = np.einsum("nij,nj->ni", poses[:, :3, :3], p_u) + poses[:, :3, 3]
    return float(np.mean(np.sum((p_b - p_b.mean(axis=0)) ** 2, axis=1)))


def estimate_time_offset(frame_times_s: Sequence[float], pixels: FloatArray, track: PoseTrack,
                         *, spacing_mm: Sequence[float] = (0.2, 0.2),
                         origin_px: Sequence[float] = (256.0, 0.0), search_s: float = 0.2,
                         grid_step_s: float = 0.01, tolerance_s: float = 1e-4,
                         min_views: int = 5) -> TimeOffsetFit:
    """The offset δ (s) that makes the lifted target points of the frames agree best (see the
    module docstring).

    Args:
        frame_times_s: (N,) the frames' timestamps.
        pixels: (N, 2) the target's pixel (x, y) in each frame.
        track: the probe poses ``T_B^U`` from the arm (nominal tool) over the motion
            (:class:`autobiopsy.pose_track.PoseTrack`).

    Raises:
        CalibrationError: fewer than ``min_views`` frames, or fewer than that the track
            covers over ±``search_s`` (only those are used); the best grid point at the edge of
            the search (no minimum inside it: a larger delay, or clocks that do not match).
    """
    t = np.asarray(frame_times_s, dtype=float)
    px = np.asarray(pixels, dtype=float).reshape(-1, 2)
    if len(t) < max(3, min_views) or len(px) != len(t):
        raise CalibrationError(f"time-offset calibration: {len(t)} frame(s) with the target "
                               f"found; {max(3, min_views)} needed")
    # a frame whose t + δ leaves the track would be lifted with a clamped (wrong) pose for
    # some δ: keep only the frames covered for every δ tried, the same set for the whole search
    oldest, newest = track.oldest_s, track.newest_s
    if oldest is None or newest is None:
        raise CalibrationError("time-offset calibration: no arm states recorded")
    covered = (t - search_s >= oldest - 1e-9) & (t + search_s <= newest + 1e-9)
    if int(covered.sum()) < max(3, min_views):
        raise CalibrationError(
            f"time-offset calibration: {int(covered.sum())} of {len(t)} frame(s) lie at least "
            f"search_s ({1e3 * search_s:.0f} ms) inside the arm's track; "
            f"{max(3, min_views)} needed: record the arm's states longer before and after")
    t, px = t[covered], px[covered]

    def cost(delta: float) -> float:
        return _spread_m2(px, track.at_many(t + delta), spacing_mm, origin_px)

    grid = np.arange(-search_s, search_s + 0.5 * grid_step_s, grid_step_s)
    costs = np.array([cost(float(d)) for d in grid])
    k = int(np.argmin(costs))
    if k <= 1 or k >= len(grid) - 2:  # within a step of the edge: no bracketed minimum
        raise CalibrationError(
            f"time-offset calibration: the best offset lies at the edge of the search "
            f"({1e3 * float(grid[k]):+.0f} ms of ±{1e3 * search_s:.0f} ms): widen search_s, or "
            "check that the frames' timestamps and the arm's states share one clock and that "
            "the frames follow the motion")
    lo = float(grid[max(k - 1, 0)])
    hi = float(grid[min(k + 1, len(grid) - 1)])
    # golden-section search in the bracket around the best grid point
    g = (math.sqrt(5.0) - 1.0) / 2.0
    a, b = lo, hi
    c, d = b - g * (b - a), a + g * (b - a)
    fc, fd = cost(c), cost(d)
    while b - a > tolerance_s:
        if fc < fd:
            b, d, fd = d, c, fc
            c = b - g * (b - a)
            fc = cost(c)
        else:
            a, c, fc = c, d, fd
            d = a + g * (b - a)
            fd = cost(d)
    best = 0.5 * (a + b)
    return TimeOffsetFit(offset_s=best, rms_before_mm=1e3 * math.sqrt(cost(0.0)),
                         rms_after_mm=1e3 * math.sqrt(cost(best)), grid_s=grid,
                         grid_cost_mm2=costs * 1e6, used=len(t))


def target_pixel(image: NDArray[Any], near_px: FloatArray, window_px: float = 30.0,
                 min_pixels: int = 30, iterations: int = 4,
                 search_px: float | None = None) -> FloatArray | None:
    """The centroid (x, y) of the bright target nearest ``near_px``: within ``window_px``,
    the pixels brighter than midway between the window's 5th percentile and its maximum
    (after a 2 px Gaussian blur against speckle), weighted by their brightness above that
    level; the window is then re-centred on the centroid and the centroid taken again
    (``iterations`` times in all), so the result does not lean towards the first guess (the
    arm's pose, which is what is being tested). With ``search_px`` (> ``window_px``) the
    first window is centred on the brightest blurred pixel within ``search_px`` of
    ``near_px`` instead: the frames lag the arm, so the target can be farther from the pixel
    the arm's pose predicts than one window. None when fewer than ``min_pixels`` pass."""
    import cv2

    img = cv2.GaussianBlur(np.asarray(image, dtype=np.float32), (0, 0), 2.0)
    centre: FloatArray | None = np.asarray(near_px, dtype=float)
    if search_px is not None and search_px > window_px:
        centre = _brightest(img, np.asarray(near_px, dtype=float), search_px)
        if centre is None:
            return None
    for _ in range(max(1, iterations)):
        assert centre is not None
        centre = _bright_centroid(img, centre, window_px, min_pixels)
        if centre is None:
            return None
    return centre


def _disc(img: NDArray[Any], near_px: FloatArray, radius_px: float
          ) -> tuple[NDArray[Any], NDArray[np.intp], NDArray[np.intp], NDArray[np.bool_]] | None:
    """The square of ``img`` around the disc of ``radius_px`` about ``near_px`` (x, y), clipped
    to the image: (pixels, their row and column indices, which lie in the disc); None when the
    disc misses the image."""
    h, w = img.shape
    x0, y0 = (float(v) for v in near_px)
    r = math.ceil(radius_px)
    i0, i1 = max(0, int(y0) - r), min(h, int(y0) + r + 1)
    j0, j1 = max(0, int(x0) - r), min(w, int(x0) + r + 1)
    if i0 >= i1 or j0 >= j1:
        return None
    yy, xx = np.mgrid[i0:i1, j0:j1]
    return img[i0:i1, j0:j1], yy, xx, (xx - x0) ** 2 + (yy - y0) ** 2 <= radius_px**2


def _brightest(img: NDArray[Any], near_px: FloatArray, radius_px: float) -> FloatArray | None:
    """The pixel (x, y) of ``img``'s maximum within ``radius_px`` of ``near_px`` (None when
    the disc misses the image)."""
    disc = _disc(img, near_px, radius_px)
    if disc is None:
        return None
    win, yy, xx, inside = disc
    masked = np.where(inside, win, -np.inf)
    k = int(np.argmax(masked))
    if not np.isfinite(masked.flat[k]):
        return None
    return np.array([float(xx.flat[k]), float(yy.flat[k])])


def _bright_centroid(img: NDArray[Any], near_px: FloatArray, window_px: float,
                     min_pixels: int) -> FloatArray | None:
    disc = _disc(img, near_px, window_px)
    if disc is None:
        return None
    win, yy, xx, inside = disc
    vals = win[inside]
    if vals.size < min_pixels:
        return None
    lo, hi = float(np.percentile(vals, 5)), float(vals.max())
    level = 0.5 * (lo + hi)
    mask = inside & (win > level)
    if int(mask.sum()) < min_pixels:
        return None
    wgt = (win - level)[mask]
    return np.array([float((xx[mask] * wgt).sum() / wgt.sum()),
                     float((yy[mask] * wgt).sum() / wgt.sum())])


class TimeOffsetCalibrator(Calibrator):
    """``calibration: time-offset``: the probe moves back and forth over the target (see the
    module docstring); frames every ``frame_period_s``, the arm's state at every control
    step. The arm is streamed joint positions (one damped-least-squares IK step per control
    period towards the moving probe pose), so the probe moves continuously."""

    measures = "time-offset"
    config: TimeOffsetConfig

    def __init__(self, config: TimeOffsetConfig, context: BuildContext) -> None:
        super().__init__(config, context)

    def start_pose(self) -> Pose:
        """The probe pose at the centre of the motion (B): beam down, over the target."""
        cfg = self.config
        c, s = math.cos(cfg.yaw_rad), math.sin(cfg.yaw_rad)
        R = np.array([[c, s, 0.0], [s, -c, 0.0], [0.0, 0.0, -1.0]])
        face = np.asarray(cfg.target_m, dtype=float) + np.array([0.0, 0.0, cfg.depth_m])
        return Pose.from_rt(R, face, parent="B", child="U")

    def calibrate(self, rig: Any, log: logging.Logger) -> CalibrationResult:
        """Move, record, estimate (see the class docstring).

        Raises:
            CalibrationError: the probe did not reach the start pose, or fewer than
                ``min_views`` frames show the target.
        """
        from autobiopsy.kinematics import RobotModel

        cfg = self.config
        arm, ctl, us = rig.one("arm"), rig.one("controller"), rig.one("ultrasound")
        start = self.start_pose()
        motion = ctl.move_to(arm, start, contact=True)
        if motion.skipped or not motion.reached:
            raise CalibrationError(
                f"time-offset calibration: the probe did not reach the start pose "
                f"({motion.note or 'not reached'}: {1e3 * motion.position_error_m:.1f} mm "
                f"away, {motion.force_n:.1f} N)")
        ctl.release(arm)  # the motion streams joint positions: leave a built-in impedance mode
        tool = arm.tool
        model = RobotModel(arm.description)
        st = arm.state()
        q = np.asarray(st.q, dtype=float)
        dt = float(arm.control_period_s)
        t0 = float(st.time_s)
        duration = cfg.period_s * cfg.cycles
        lead = round(cfg.search_s / dt)  # steps held at T0 before and after the sway
        T0 = start.matrix
        lateral = T0[:3, 0]
        times, poses = [t0], [tool.probe_pose(st.flange_pose).matrix]
        host_times: list[float | None] = [st.host_time_s]
        frame_times: list[float] = []
        frame_host_times: list[float | None] = []
        found: list[FloatArray] = []
        reasons: list[str] = []
        next_frame = t0 + cfg.frame_period_s
        # how far (mm) the target can be from where the arm's pose predicts it: the sway's
        # top speed times the largest offset searched
        lag_mm = 1e3 * 2.0 * math.pi * cfg.amplitude_m / cfg.period_s * cfg.search_s
        try:
            steps = round(duration / dt)
            for k in range(1, steps + 2 * lead + 1):
                j = k - lead  # the sway's step; outside 1..steps the probe holds T0
                T = T0.copy()
                if 0 < j <= steps:
                    phase = 2.0 * math.pi * j * dt / cfg.period_s
                    T[:3, 3] = T0[:3, 3] + cfg.amplitude_m * math.sin(phase) * lateral
                q = model.ik_step(T, q, tool=tool.T_E_U, iterations=1)
                st = arm.servo_joint_positions(q)
                times.append(float(st.time_s))
                host_times.append(st.host_time_s)
                poses.append(tool.probe_pose(st.flange_pose).matrix)
                if st.time_s + 1e-9 >= next_frame:
                    next_frame += cfg.frame_period_s
                    frame = us.frame()
                    pose_now = poses[-1]
                    near = probe_to_pixels((np.linalg.inv(pose_now)
                                            @ np.append(cfg.target_m, 1.0))[:3],
                                           frame.spacing_mm, frame.origin_px)[0]
                    pixel = target_pixel(frame.image, near, cfg.window_px,
                                         search_px=cfg.window_px + lag_mm / min(
                                             frame.spacing_mm))
                    if pixel is None:
                        reasons.append(f"frame at {frame.timestamp:.3f} s: no target")
                        continue
                    frame_times.append(float(frame.timestamp))
                    frame_host_times.append(frame.host_time_s)
                    found.append(pixel)
                    spacing, origin = frame.spacing_mm, frame.origin_px
        finally:
            arm.stop()
        if len(found) < cfg.min_views:
            raise CalibrationError(f"time-offset calibration: {len(found)} frame(s) with the "
                                   f"target found; {cfg.min_views} needed"
                                   + (f" ({reasons[0]}, ...)" if reasons else ""))
        # One clock for both: the host's receive times when the frames and the arm states
        # both carry them (the lab: PLUS stamps frames on the scanner's clock, the KST arm
        # counts from its own start), else the devices' own (simulation: one clock).
        host = (all(h is not None for h in host_times)
                and all(h is not None for h in frame_host_times))
        if host:
            times = [float(h) for h in host_times if h is not None]
            frame_times = [float(h) for h in frame_host_times if h is not None]
        log.info("time offset: frames and arm states on the %s clock",
                 "host's (receive times)" if host else "devices' own")
        try:
            track = PoseTrack.from_arrays(np.asarray(times), np.asarray(poses))
        except PoseTrackError as exc:
            raise CalibrationError(f"time-offset calibration: the arm's states: {exc}") from exc
        fit = estimate_time_offset(frame_times, np.asarray(found), track, spacing_mm=spacing,
                                   origin_px=origin, search_s=cfg.search_s,
                                   grid_step_s=cfg.grid_step_s, tolerance_s=cfg.tolerance_s,
                                   min_views=cfg.min_views)
        log.info("time offset: %.1f ms (spread %.2f -> %.2f mm over %d of %d frames)",
                 1e3 * fit.offset_s, fit.rms_before_mm, fit.rms_after_mm, fit.used, len(found))
        if fit.rms_after_mm > cfg.max_rms_mm:
            raise CalibrationError(
                f"time-offset calibration: the target lifted at the best offset "
                f"({1e3 * fit.offset_s:+.1f} ms) still spreads {fit.rms_after_mm:.2f} mm "
                f"(max_rms_mm {cfg.max_rms_mm:g}): the frames did not track one fixed point "
                f"target near target_m")
        edge = ([f"{len(found) - fit.used} frame(s) within search_s of the track's ends"]
                if fit.used < len(found) else [])
        return CalibrationResult(
            kind="time-offset", method="time-offset", time_offset_s=fit.offset_s,
            residual_before={"rms_mm": fit.rms_before_mm},
            residual_after={"rms_mm": fit.rms_after_mm},
            views=Views(used=fit.used, rejected=len(reasons) + len(found) - fit.used,
                        reasons=(edge + reasons)[:20]),
            extra={"latency_ms": -1e3 * fit.offset_s, "host_clock": float(host)})


def make_time_offset_calibrator(config: TimeOffsetConfig,
                                context: BuildContext) -> TimeOffsetCalibrator:
    """Factory of ``calibration: time-offset``."""
    return TimeOffsetCalibrator(config, context)

