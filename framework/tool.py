"""The flange tool: ultrasound probe, RGB-D camera and 2-DOF needle guide on one mount.

The tool model is the single place where ``T_E^U`` (flange to probe) and ``T_E^C`` (flange to
camera) are defined; the engine, planners and devices all read them from here. Metres and
radians.

Probe frame U: origin at the centre of the probe face (where it touches skin), z along the
beam into the tissue, x along the image columns (lateral), y normal to the image plane
(elevation). Camera frame C: the optical frame (z forward, x right, y down in the image).
"""

from __future__ import annotations

import numpy as np
from pydantic import Field

from autobiopsy.arrays import Vec3
from autobiopsy.model import Pose, Record


class ProbeGeometry(Record):
    """Convex probe geometry (C5-2-like defaults).

    Attributes:
        radius_m: radius of curvature of the transducer face.
        field_of_view_rad: full sector angle.
        depth_m: imaging depth below the face.
        elevation_thickness_m: slice thickness (full width) normal to the image plane.
        footprint_m: width of the face in contact with skin.
    """

    radius_m: float = Field(default=0.060, gt=0)
    field_of_view_rad: float = Field(default=np.deg2rad(60.0), gt=0, lt=np.pi)
    depth_m: float = Field(default=0.1024, gt=0)
    elevation_thickness_m: float = Field(default=0.004, ge=0)
    footprint_m: float = Field(default=0.060, gt=0)


class NeedleGuideGeometry(Record):
    """The needle guide, in the probe frame U.

    The needle lies in the image plane (x-z of U). It leaves the pivot along
    ``(sin θ, 0, cos θ)`` where θ is the guide angle measured from the probe axis z towards +x.

    Attributes:
        pivot_u: guide pivot (needle exit) in U, metres.
        angle_min_rad, angle_max_rad: guide angle range.
        max_depth_m: longest insertion the guide allows (paper: 100 mm).
        needle_length_m: needle length beyond the guide at full insertion.
    """

    pivot_u: Vec3 = Field(default_factory=lambda: np.array([-0.045, 0.0, -0.010]))
    angle_min_rad: float = float(np.deg2rad(10.0))
    angle_max_rad: float = float(np.deg2rad(60.0))
    max_depth_m: float = Field(default=0.100, gt=0)
    needle_length_m: float = Field(default=0.150, gt=0)

    def direction_u(self, angle_rad: float) -> np.ndarray:
        """Unit needle direction in U for guide angle ``angle_rad``."""
        return np.array([np.sin(angle_rad), 0.0, np.cos(angle_rad)])


def _default_T_E_U() -> Pose:
    # Probe face 0.18 m beyond the flange along the flange z axis, same orientation.
    return Pose.from_rt(np.eye(3), [0.0, 0.0, 0.180], parent="E", child="U")


def _default_T_E_C() -> Pose:
    # Camera 0.09 m off-axis, looking along flange z, 0.06 m beyond the flange.
    return Pose.from_rt(np.eye(3), [0.0, 0.090, 0.060], parent="E", child="C")


class ToolModel(Record):
    """The whole tool as mounted on the flange (nominal CAD values).

    Attributes:
        T_E_U: flange-to-probe transform (paper's ``T^U_E``).
        T_E_C: flange-to-camera transform (paper's ``T^C_E``).
        probe: probe geometry; needle_guide: guide geometry.
        mass_kg: tool mass; com_e: its centre of mass in E, metres.
    """

    T_E_U: Pose = Field(default_factory=_default_T_E_U)
    T_E_C: Pose = Field(default_factory=_default_T_E_C)
    probe: ProbeGeometry = Field(default_factory=ProbeGeometry)
    needle_guide: NeedleGuideGeometry = Field(default_factory=NeedleGuideGeometry)
    mass_kg: float = Field(default=1.6, ge=0)
    com_e: Vec3 = Field(default_factory=lambda: np.array([0.0, 0.02, 0.09]))

    def probe_pose(self, flange_pose: Pose) -> Pose:
        """``T_B^U = T_B^E · T_E^U``."""
        return flange_pose @ self.T_E_U

    def flange_for_probe(self, probe_pose: Pose) -> Pose:
        """Flange pose ``T_B^E`` that puts the probe at ``probe_pose`` (``T_B^U``)."""
        return probe_pose @ self.T_E_U.inverse()

    def camera_pose(self, flange_pose: Pose) -> Pose:
        """``T_B^C = T_B^E · T_E^C``."""
        return flange_pose @ self.T_E_C
