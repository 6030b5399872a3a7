"""Parameters of the probe motion controllers, in a module of their own: ``autobiopsy
validate`` imports these without pinocchio (metres, radians, seconds, newtons)."""

from __future__ import annotations

from pydantic import Field

from autobiopsy.context import MAX_FORCE_LIMIT_N
from autobiopsy.model import Config


class MotionConfig(Config):
    """Speeds and tolerances common to both controllers (metres, radians, seconds, newtons).

    Attributes:
        contact_speed_m_s: mean probe speed between contact targets (scanning).
        free_speed_m_s: mean probe speed in free space.
        angular_speed_rad_s: mean probe rotation speed.
        joint_speed_fraction: peak joint speed as a fraction of the velocity limits.
        min_segment_s: shortest point-to-point motion.
        approach_height_m: hover distance above a contact target, along the probe axis.
        approach_speed_m_s: speed of the final approach along the probe axis.
        approach_trigger_m: contact targets farther than this from the probe are approached
            from the hover pose; nearer ones (the next pose of a sweep) are slid to.
        settle_time_s: longest hold at a target after the motion, waiting to settle.
        position_tolerance_m: a target counts as reached within this distance.
        contact_threshold_n: axial force above which the probe counts as in contact when the
            arm does not report contact itself.
    """

    contact_speed_m_s: float = Field(default=0.010, gt=0, le=0.25)
    free_speed_m_s: float = Field(default=0.10, gt=0, le=1.0)
    angular_speed_rad_s: float = Field(default=0.5, gt=0, le=3.0)
    joint_speed_fraction: float = Field(default=0.5, gt=0, le=1.0)
    min_segment_s: float = Field(default=0.05, ge=0)
    approach_height_m: float = Field(default=0.020, ge=0, le=0.2)
    approach_speed_m_s: float = Field(default=0.010, gt=0, le=0.1)
    approach_trigger_m: float = Field(default=0.030, gt=0)
    settle_time_s: float = Field(
        default=0.3, ge=0, le=10.0,
        description="longest hold at a target waiting to settle, s; at most 10 s (a longer "
                    "wait at each of hundreds of scan poses is a typo).")
    position_tolerance_m: float = Field(default=0.001, gt=0)
    contact_threshold_n: float = Field(
        default=0.5, ge=0, le=MAX_FORCE_LIMIT_N,
        description="axial force above which the probe counts as in contact, N; at most 50 N, "
                    "the highest force limit a profile may set.")


class PositionConfig(MotionConfig):
    """Parameters of the ``position`` controller (see :class:`MotionConfig` for the shared
    speeds and tolerances).

    Attributes:
        contact_depth_m: press-in beyond a contact target along the probe axis, metres
            (≈ desired force / tissue stiffness: 5 N at 1.2 N/mm is about 4 mm).
        settle_joint_tolerance_rad: joint error below which the arm counts as settled.
    """

    contact_depth_m: float = Field(default=0.004, ge=0, le=0.03)
    settle_joint_tolerance_rad: float = Field(default=2e-4, gt=0)


class ImpedanceConfig(MotionConfig):
    """Parameters of the ``impedance`` controller (see :class:`MotionConfig` for the shared
    speeds and tolerances).

    Attributes:
        stiffness_trans_n_per_m: translational stiffness k_t, N/m (Sunrise: 0–5000).
        stiffness_rot_nm_per_rad: rotational stiffness k_r, N·m/rad (Sunrise: 0–300).
        damping_ratio: ζ (Sunrise: 0.1–1.0, default 0.7).
        stiffness_null: null-space stiffness; torque path: k_n in 1/s² (the torque is scaled by
            M(q)); native path: passed to the arm (N·m/rad).
        inertia_update_s: how often the task-space inertia Λ(q) behind the damping is
            recomputed, seconds.
        desired_force_n: contact force to hold along the probe axis, N.
        force_gain_m_per_ns: force-loop gain k_f (set-point shift rate per newton of error).
        max_offset_m: largest set-point shift beyond a contact target along the probe axis.
        force_tolerance_n: at a contact target, settled when |F − F_d| is below this.
        ik_limit_margin_rad: IK solutions keep this far inside the joint limits.
    """

    stiffness_trans_n_per_m: float = Field(default=600.0, ge=0, le=5000)
    stiffness_rot_nm_per_rad: float = Field(default=150.0, ge=0, le=300)
    damping_ratio: float = Field(default=0.7, ge=0.1, le=1.0)
    stiffness_null: float = Field(default=10.0, ge=0)
    inertia_update_s: float = Field(default=0.01, gt=0, le=1.0)
    desired_force_n: float = Field(
        default=5.0, ge=0, le=MAX_FORCE_LIMIT_N,
        description="contact force to hold along the probe axis, N; at most 50 N, the highest "
                    "force limit a profile may set (safety.force_limit_n).")
    force_gain_m_per_ns: float = Field(default=0.01, ge=0)
    max_offset_m: float = Field(default=0.03, gt=0, le=0.1)
    force_tolerance_n: float = Field(default=0.5, gt=0)
    ik_limit_margin_rad: float = Field(default=0.05, ge=0)
