"""INGS needle planner (paper, Sec. II-E): probe pose, guide angle, entry point and depth for
one lesion.

1. **Probe position.** The point ``o`` of the smoothed skin patch closest to the lesion
   centroid ``c`` (:meth:`SkinSurface.closest`): the inward normal there passes (nearly)
   through ``c``, so the lesion sits under the probe, in the middle of the image.
2. **Probe orientation.** ``z_U`` is the inward normal. The rotation about it comes from the
   paper's scan equation ``x = z × y_ref``, ``y = z × x`` (``yaw: reference``; ``y_ref`` is
   ``reference_y``, the base y axis by default, so the needle plane is the scan's image plane),
   or points ``x_U`` at the lesion's offset from the axis (``yaw: lesion``, when that offset
   exceeds ``min_offset_m``). ``flip`` turns the probe 180° about its axis (guide on the other
   side).
3. **In-plane.** The probe is slid along its elevation axis ``y_U`` (tangent to the skin) by
   the lesion's elevation offset and put back on the skin along ``z_U``, so the lesion centroid
   lies exactly in the image plane, which also contains the guide pivot and the needle.
4. **Angle.** With ``v_insertion = p_target − p_pivot`` and the tool vector
   ``v_tool = z_U`` (the probe axis: the paper's ``p_target − p_tool`` for a target on the
   axis), ``θ = arccos(v_insertion · v_tool / (|v_insertion| |v_tool|))``, signed positive when
   the target lies on the +x side of the pivot (the guide's convention: direction
   ``(sin θ, 0, cos θ)`` in U). θ must lie in ``[angle_min_rad, angle_max_rad]``.
5. **Depth.** ``depth_m = |p_target − p_pivot|``: measured **from the guide pivot**, which is
   what ``NeedleDriver.insert(depth_m)`` takes (the tip ends ``depth_m`` beyond the pivot along
   the guide, i.e. at the target). It must not exceed the guide's ``max_depth_m`` nor the
   profile's ``safety.max_insertion_depth_m``.
6. **Entry point.** Where the needle line crosses the smoothed skin (the probe's tangent
   plane where the patch has no points near the line).

Geometry out of range raises :class:`~autobiopsy.errors.TargetUnreachable`; an unusable lesion
or patch raises :class:`~autobiopsy.errors.NeedleError`. Metres, radians, base frame B.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from autobiopsy import transforms as tf
from autobiopsy.context import BuildContext
from autobiopsy.errors import NeedleError, TargetUnreachable
from autobiopsy.model import Lesion, NeedlePlan, Pose, SkinPatch
from autobiopsy.plugins.needle.config import IngsConfig
from autobiopsy.plugins.planning.surface import SkinSurface
from autobiopsy.stages import NeedlePlanner
from autobiopsy.tool import ProbeGeometry, ToolModel

FloatArray = NDArray[np.float64]

__all__ = ["IngsConfig", "IngsPlanner", "in_image", "skin_entry"]


def in_image(point_u: FloatArray, probe: ProbeGeometry) -> bool:
    """Whether ``point_u`` (3,) in U lies in the convex probe's imaged sector: within half the
    field of view of the axis, seen from the centre of curvature ``(0, 0, −radius)``, and no
    deeper than ``depth_m`` below the face (the image plane's elevation is ignored)."""
    x, z = float(point_u[0]), float(point_u[2]) + probe.radius_m
    r = float(np.hypot(x, z))
    if z <= 0:
        return False
    return bool(abs(np.arctan2(x, z)) <= probe.field_of_view_rad / 2
                and probe.radius_m <= r <= probe.radius_m + probe.depth_m)


def skin_entry(surface: SkinSurface, pivot: FloatArray, direction: FloatArray,
               probe_pose: Pose, t_max: float, iterations: int = 4) -> FloatArray:
    """Where the line ``pivot + t·direction`` (t in [0, t_max]) crosses the smoothed skin,
    starting from the probe face's tangent plane (z_U = 0), which is kept where the patch has
    no points within two smoothing radii of the line."""
    z = probe_pose.rotation[:, 2]
    o = probe_pose.translation
    denom = float(z @ direction)
    t = float(z @ (o - pivot)) / denom if abs(denom) > 1e-9 else 0.0
    for _ in range(iterations):
        q = pivot + np.clip(t, 0.0, t_max) * direction
        if surface.distance_to_patch(q) > 2.0 * surface.radius_m:
            break
        c, n = surface.tangent_plane_at(q)
        denom = float(n @ direction)
        if abs(denom) < 1e-9:
            break
        t = float(n @ (c - pivot)) / denom
    out: FloatArray = pivot + float(np.clip(t, 0.0, t_max)) * direction
    return out


class IngsPlanner(NeedlePlanner):
    """The ``ings`` needle planner; see the module docstring."""

    config: IngsConfig

    def __init__(self, config: IngsConfig, context: BuildContext) -> None:
        super().__init__(config, context)

    def _orientation(self, z: FloatArray, offset: FloatArray) -> FloatArray:
        cfg = self.config
        side = offset - z * float(offset @ z)
        if cfg.yaw == "lesion" and np.linalg.norm(side) > cfg.min_offset_m:
            x = side / np.linalg.norm(side)
            R = np.column_stack([x, np.cross(z, x), z])
        else:
            try:
                R = tf.look_rotation(z, cfg.reference_y)
            except ValueError:
                raise NeedleError("the probe axis is parallel to reference_y") from None
        if cfg.flip:
            R = R @ tf.rotz(np.pi)
        return R

    def plan(self, lesion: Lesion, patch: SkinPatch, tool: ToolModel) -> NeedlePlan:
        """A plan whose needle line passes through ``lesion.centroid``.

        The paper's pose (steps 1–3 of the module docstring) is tried first. When it needs a
        guide angle outside the guide's range, an insertion deeper than its travel, or puts
        the target outside the image, other probe poses are tried before giving up
        (``alternatives``): the probe turned about its axis by the ``yaw_steps_deg`` (and
        flipped), and moved along the skin by up to ``max_shift_m`` in ``shift_step_m``
        steps, within the patch and the safety workspace. The first that works is kept, in
        order of the smallest change; the reasons of the rejected ones go into the error.
        """
        cfg = self.config
        c = np.asarray(lesion.centroid, dtype=np.float64)
        try:
            surface = SkinSurface(patch, radius_m=cfg.smoothing_radius_m)
        except ValueError as exc:
            raise NeedleError(f"skin patch: {exc}") from None

        o, n = surface.closest(c)
        if float(n @ (c - o)) >= 0.0:
            raise NeedleError(f"lesion {lesion.label} is not under the skin patch "
                              "(it lies on the outer side of the skin)")
        if surface.distance_to_patch(o) > cfg.max_patch_distance_m:
            raise NeedleError(f"lesion {lesion.label} is not under the skin patch (nearest "
                              f"skin point {1e3 * surface.distance_to_patch(o):.0f} mm from it)")
        try:
            return self._plan_from(lesion, c, o, -n, 0.0, False, surface, tool)
        except TargetUnreachable as first:
            if not cfg.alternatives:
                raise
            reasons = [str(first)]
        x_axis = self._orientation(-n, c - o)[:, 0]
        for shift, yaw, flip in self._alternatives():
            start = o + shift * x_axis
            if shift:
                c0, n0 = surface.tangent_plane_at(start)
                start = start + float(n0 @ (c0 - start)) * n0
                if surface.distance_to_patch(start) > cfg.max_patch_distance_m:
                    continue
                z = -n0
            else:
                z = -n
            try:
                plan = self._plan_from(lesion, c, start, z, yaw, flip, surface, tool)
            except (TargetUnreachable, NeedleError) as exc:
                reasons.append(str(exc))
                continue
            self.context.log.info("ings: lesion %d planned from another probe pose (shifted "
                                  "%.0f mm, turned %.0f°%s)", lesion.label, 1e3 * shift,
                                  np.rad2deg(yaw), ", flipped" if flip else "")
            return plan
        raise TargetUnreachable(f"{reasons[0]}; no other probe pose works either "
                                f"({len(reasons) - 1} tried)")

    def _alternatives(self) -> list[tuple[float, float, bool]]:
        """(shift along x_U in m, extra turn about z_U in rad, flip) candidates, the smallest
        change first."""
        cfg = self.config
        n = round(cfg.max_shift_m / cfg.shift_step_m)
        shifts = [0.0] + [sgn * k * cfg.shift_step_m for k in range(1, n + 1) for sgn in (1, -1)]
        yaws = [0.0] + [sgn * np.deg2rad(d) for d in cfg.yaw_steps_deg for sgn in (1, -1)]
        out = [(dx, yaw, flip) for dx in shifts for yaw in yaws for flip in (False, True)]
        out.sort(key=lambda t: (abs(t[0]), abs(t[1]), t[2]))
        return out[1:]  # the first is the paper's pose, tried already

    def _plan_from(self, lesion: Lesion, c: FloatArray, o: FloatArray, z: FloatArray,
                   yaw: float, flip: bool, surface: SkinSurface, tool: ToolModel) -> NeedlePlan:
        """The plan with the probe on the skin at ``o`` (B) looking along ``z``, turned by
        ``yaw`` about its axis (and 180° more when ``flip``); steps 3–6 of the module
        docstring. Raises ``TargetUnreachable`` when the geometry is out of range."""
        cfg = self.config
        guide = tool.needle_guide
        R = self._orientation(z, c - o)
        if yaw or flip:
            R = R @ tf.rotz(yaw + (np.pi if flip else 0.0))[:3, :3]
        # Slide along the elevation axis so the target's y_U equals the pivot's (the needle
        # plane), then back onto the skin along the probe axis.
        y = R[:, 1]
        o = o + (float(y @ (c - o)) - float(guide.pivot_u[1])) * y
        c0, n0 = surface.tangent_plane_at(o)
        if abs(float(n0 @ z)) > 1e-6:
            o = o + (float(n0 @ (c0 - o)) / float(n0 @ z)) * z
        probe_pose = Pose.from_rt(R, o, parent="B", child="U")
        box = self.context.safety.workspace
        if box is not None and not box.contains(o):
            raise TargetUnreachable(f"lesion {lesion.label}: the probe pose at "
                                    f"{np.round(1e3 * o, 1).tolist()} mm is outside the "
                                    "safety workspace")

        pivot = probe_pose.apply(guide.pivot_u)
        target_u = R.T @ (c - o)
        v_ins = c - pivot
        depth = float(np.linalg.norm(v_ins))
        if depth < 1e-6:
            raise TargetUnreachable(f"lesion {lesion.label} is at the guide pivot")
        theta = float(np.arccos(np.clip(float(v_ins @ z) / depth, -1.0, 1.0)))
        if target_u[0] < guide.pivot_u[0]:
            theta = -theta
        if not guide.angle_min_rad <= theta <= guide.angle_max_rad:
            raise TargetUnreachable(
                f"lesion {lesion.label} needs a guide angle of {np.rad2deg(theta):.1f}°, "
                f"outside [{np.rad2deg(guide.angle_min_rad):.1f}°, "
                f"{np.rad2deg(guide.angle_max_rad):.1f}°]")
        limit = min(guide.max_depth_m, self.context.safety.max_insertion_depth_m)
        if depth > limit:
            raise TargetUnreachable(f"lesion {lesion.label} is {1e3 * depth:.1f} mm from the "
                                    f"guide pivot; the limit is {1e3 * limit:.1f} mm")
        if cfg.require_in_image and not in_image(target_u, tool.probe):
            raise TargetUnreachable(f"lesion {lesion.label} lies outside the probe's image "
                                    f"(at {np.round(1e3 * target_u, 1).tolist()} mm in U)")
        direction = R @ guide.direction_u(theta)
        entry = skin_entry(surface, pivot, direction, probe_pose, depth)
        self.context.log.info(
            "ings: lesion %d: angle %.1f°, depth %.1f mm from the pivot, entry %.1f mm from it",
            lesion.label, np.rad2deg(theta), 1e3 * depth, 1e3 * np.linalg.norm(entry - pivot))
        return NeedlePlan(lesion_label=lesion.label, probe_pose=probe_pose, target=c,
                          insertion_point=entry, angle_rad=theta, depth_m=depth)
