"""Needle-guide geometry shared by needle planners and the engine (metres, radians).

The guide (``ToolModel.needle_guide``) sends the needle from its pivot along
``(sin θ, 0, cos θ)`` in the probe frame U, i.e. in the image plane. Aiming at a target from a
given probe pose is the paper's Sec. II-E: ``θ = arccos(v_ins · v_tool / |v_ins| |v_tool|)``
with ``v_ins = p_target − p_pivot`` and ``v_tool`` the probe axis, signed by the side of the
pivot the target lies on; the depth is measured from the pivot.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from autobiopsy.model import Pose
from autobiopsy.tool import NeedleGuideGeometry


@dataclass(frozen=True)
class Aim:
    """Guide angle (rad), depth from the pivot (m) and how far the target lies off the
    needle plane (m, along U's y) for one probe pose."""

    angle_rad: float
    depth_m: float
    out_of_plane_m: float


def aim(target_b: ArrayLike, probe_pose: Pose, guide: NeedleGuideGeometry) -> Aim:
    """Angle and depth that put the needle tip on ``target_b`` (B) from ``probe_pose``
    (``T_B^U``); the part of the target off the image plane cannot be reached by the guide and
    is returned as ``out_of_plane_m``."""
    t_u = probe_pose.inverse().apply(np.asarray(target_b, dtype=float))
    v = t_u - guide.pivot_u
    out_of_plane = float(v[1])
    v_plane = np.array([v[0], 0.0, v[2]])
    depth = float(np.linalg.norm(v_plane))
    if depth < 1e-9:
        return Aim(0.0, 0.0, out_of_plane)
    theta = float(np.arccos(np.clip(v_plane[2] / depth, -1.0, 1.0)))
    if v_plane[0] < 0:
        theta = -theta
    return Aim(theta, depth, out_of_plane)
