"""The KUKA LBR iiwa 7 R800 with the probe/camera/needle-guide tool, as URDF text.

The arm's joint frames follow the iiwa 7 R800 kinematics (link offsets 0.15 + 0.19,
0.21 + 0.19, 0.21 + 0.19 m, wrist 0.0607 / 0.081 m, media flange +0.045 m); masses 5, 4, 4,
3, 2.7, 1.7, 1.8, 0.3 kg (link 0 … link 7). Inertias are solid-cylinder estimates of each link
with a floor of 1e-3 kg·m² so the wrist is not unrealistically light (see
``docs/simulation.md``). Collision and visual shapes are primitives.

The tool is generated from a :class:`~autobiopsy.tool.ToolModel`, so ``T_E^U`` and ``T_E^C``
are defined once, there:

======================  ================================================================
link / joint            meaning
======================  ================================================================
``iiwa_link_0``         base frame B (the URDF root)
``iiwa_joint_1..7``     the 7 actuated revolute joints (:data:`ARM_JOINTS`)
``iiwa_link_ee``        flange frame E (KUKA flange convention: z along joint 7's axis)
``tool_link``           the tool body (mass ``tool.mass_kg`` at ``tool.com_e``)
``probe_tip``           probe frame U = E · ``tool.T_E_U``
``camera_optical``      camera optical frame C = E · ``tool.T_E_C``
``guide_angle``         revolute joint at the needle-guide pivot, axis = U's y
                        (angle θ from U's z towards U's x, :data:`GUIDE_JOINT`)
``needle_guide``        the guide carriage (child of ``guide_angle``)
``needle_insertion``    prismatic joint along the guide, 0 … ``max_depth_m``
                        (:data:`INSERTION_JOINT`)
``needle``              the needle; its origin is the needle tip
======================  ================================================================

``guide_angle`` and ``needle_insertion`` are extra (non-arm) joints: kinematic models for the
arm (pinocchio) should lock them, e.g. ``pin.buildReducedModel`` with their joint ids.
"""

from __future__ import annotations

import hashlib
import os
import tempfile
from pathlib import Path

import numpy as np

from autobiopsy.devices import RobotDescription
from autobiopsy.model import Pose
from autobiopsy.tool import ToolModel

__all__ = [
    "ARM_JOINTS",
    "BASE_LINK",
    "CAMERA_LINK",
    "DQ_MAX",
    "FLANGE_LINK",
    "GUIDE_JOINT",
    "GUIDE_LINK",
    "HOME_Q",
    "INSERTION_JOINT",
    "NEEDLE_LINK",
    "PROBE_LINK",
    "Q_MAX",
    "Q_MIN",
    "TAU_MAX",
    "TOOL_LINK",
    "description",
    "sim_tool",
    "urdf_text",
    "write_urdf",
]

BASE_LINK = "iiwa_link_0"
FLANGE_LINK = "iiwa_link_ee"
TOOL_LINK = "tool_link"
PROBE_LINK = "probe_tip"
CAMERA_LINK = "camera_optical"
GUIDE_LINK = "needle_guide"
NEEDLE_LINK = "needle"
GUIDE_JOINT = "guide_angle"
INSERTION_JOINT = "needle_insertion"
ARM_JOINTS = [f"iiwa_joint_{i}" for i in range(1, 8)]

_DEG = np.pi / 180.0
Q_MAX = np.array([170, 120, 170, 120, 170, 120, 175], dtype=float) * _DEG
Q_MIN = -Q_MAX
TAU_MAX = np.array([176, 176, 110, 110, 110, 40, 40], dtype=float)
DQ_MAX = np.array([98, 98, 100, 130, 140, 180, 180], dtype=float) * _DEG

# With :func:`sim_tool`: probe pointing straight down (U z = -B z, U x = +B x) at
# (0.50, 0.00, 0.40) m, about 0.2 m above the phantom's abdomen, arm in the x-z plane, elbow
# up; solved once with this URDF's kinematics (largest joint 0.73 of its limit).
HOME_Q = np.array([0.0, 0.254, 0.0, -1.370, 0.0, 1.518, 0.0])

_PI = np.pi
# (origin xyz, origin rpy) of each arm joint in its parent link (iiwa 7 R800).
_JOINT_ORIGINS: list[tuple[tuple[float, float, float], tuple[float, float, float]]] = [
    ((0.0, 0.0, 0.15), (0.0, 0.0, 0.0)),
    ((0.0, 0.0, 0.19), (_PI / 2, 0.0, _PI)),
    ((0.0, 0.21, 0.0), (_PI / 2, 0.0, _PI)),
    ((0.0, 0.0, 0.19), (_PI / 2, 0.0, 0.0)),
    ((0.0, 0.21, 0.0), (-_PI / 2, _PI, 0.0)),
    ((0.0, 0.0607, 0.19), (_PI / 2, 0.0, 0.0)),
    ((0.0, 0.081, 0.0607), (-_PI / 2, _PI, 0.0)),
]
_FLANGE_OFFSET = (0.0, 0.0, 0.045)
_MASSES = [5.0, 4.0, 4.0, 3.0, 2.7, 1.7, 1.8, 0.3]
_RADII = [0.09, 0.07, 0.07, 0.065, 0.065, 0.06, 0.055, 0.045]
_INERTIA_FLOOR = 1e-3  # kg·m²


def sim_tool() -> ToolModel:
    """The simulated rig's nominal tool: the default :class:`ToolModel` geometry mounted
    rotated by π about the flange z axis.

    On an iiwa whose flange points down over a table in front of it, the flange x axis points
    to -x of the base (joints 1, 3, 5, 7 at zero). The paper orients the probe with
    ``x_U = z_U × y_B`` (= +x_B for a probe pointing down), so a probe mounted with
    ``x_U = -x_E`` images in that orientation with joint 7 near zero instead of near its ±175°
    limit. The camera is mounted on the same bracket, so it turns with the probe.
    """
    flip = np.diag([-1.0, -1.0, 1.0, 1.0])
    base = ToolModel()
    return base.model_copy(update={
        "T_E_U": Pose(matrix=flip @ base.T_E_U.matrix, parent="E", child="U"),
        "T_E_C": Pose(matrix=flip @ base.T_E_C.matrix, parent="E", child="C"),
        "com_e": flip[:3, :3] @ base.com_e,
    })


def _fmt(values: np.ndarray | tuple[float, ...] | list[float]) -> str:
    return " ".join(f"{float(v):.9g}" for v in values)


def _rpy(R: np.ndarray) -> tuple[float, float, float]:
    """URDF roll-pitch-yaw of rotation ``R = Rz(yaw) Ry(pitch) Rx(roll)``."""
    pitch = float(np.arcsin(np.clip(-R[2, 0], -1.0, 1.0)))
    if abs(np.cos(pitch)) > 1e-9:
        roll = float(np.arctan2(R[2, 1], R[2, 2]))
        yaw = float(np.arctan2(R[1, 0], R[0, 0]))
    else:  # gimbal lock: put everything in yaw
        roll = 0.0
        yaw = float(np.arctan2(-R[0, 1], R[1, 1]))
    return roll, pitch, yaw


def _origin(xyz: np.ndarray | tuple[float, ...], rpy: tuple[float, ...] = (0.0, 0.0, 0.0)) -> str:
    return f'<origin xyz="{_fmt(xyz)}" rpy="{_fmt(rpy)}"/>'


def _axis_rpy(direction: np.ndarray) -> tuple[float, float, float]:
    """rpy that turns a primitive's z axis onto ``direction``."""
    d = direction / np.linalg.norm(direction)
    z = np.array([0.0, 0.0, 1.0])
    axis = np.cross(z, d)
    s = np.linalg.norm(axis)
    c = float(np.dot(z, d))
    if s < 1e-12:
        return (0.0, 0.0, 0.0) if c > 0 else (_PI, 0.0, 0.0)
    k = axis / s
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    R = np.eye(3) + s * K + (1 - c) * (K @ K)
    return _rpy(R)


def _inertial(mass: float, com: np.ndarray, ixx: float, iyy: float, izz: float) -> str:
    return (f"<inertial>{_origin(com)}<mass value=\"{mass:.9g}\"/>"
            f"<inertia ixx=\"{ixx:.9g}\" ixy=\"0\" ixz=\"0\" iyy=\"{iyy:.9g}\" iyz=\"0\" "
            f"izz=\"{izz:.9g}\"/></inertial>")


def _cylinder_inertia(mass: float, radius: float, length: float,
                      direction: np.ndarray) -> tuple[float, float, float]:
    """Diagonal inertia (link axes) of a solid cylinder along the dominant axis of
    ``direction``, floored at :data:`_INERTIA_FLOOR`."""
    axial = 0.5 * mass * radius**2
    transverse = mass * (3 * radius**2 + length**2) / 12.0
    i = int(np.argmax(np.abs(direction)))
    diag = [transverse, transverse, transverse]
    diag[i] = axial
    return tuple(max(v, _INERTIA_FLOOR) for v in diag)  # type: ignore[return-value]


def _shape(kind: str, xyz: np.ndarray, rpy: tuple[float, ...], geometry: str,
           color: str = "") -> str:
    material = f'<material name="{color}"/>' if color and kind == "visual" else ""
    return f"<{kind}>{_origin(xyz, rpy)}<geometry>{geometry}</geometry>{material}</{kind}>"


def _arm_links() -> list[str]:
    parts: list[str] = []
    for i in range(8):
        # link i spans from its own origin to the next joint's origin
        nxt = np.array(_JOINT_ORIGINS[i][0] if i < 7 else _FLANGE_OFFSET)
        length = float(np.linalg.norm(nxt))
        mid = 0.5 * nxt
        com = 0.5 * nxt
        ixx, iyy, izz = _cylinder_inertia(_MASSES[i], _RADII[i], length, nxt)
        geom = f'<cylinder radius="{_RADII[i]:.4g}" length="{length:.6g}"/>'
        rpy = _axis_rpy(nxt)
        color = "iiwa_grey" if i in (0, 7) else "iiwa_orange"
        joint_ball = f'<sphere radius="{_RADII[i]:.4g}"/>'
        parts.append(
            f'<link name="iiwa_link_{i}">'
            + _inertial(_MASSES[i], com, ixx, iyy, izz)
            + _shape("visual", mid, rpy, geom, color)
            + _shape("visual", np.zeros(3), (0.0, 0.0, 0.0), joint_ball, color)
            + _shape("collision", mid, rpy, geom)
            + "</link>")
    return parts


def _arm_joints() -> list[str]:
    parts: list[str] = []
    for i, (xyz, rpy) in enumerate(_JOINT_ORIGINS):
        parts.append(
            f'<joint name="{ARM_JOINTS[i]}" type="revolute">'
            f'<parent link="iiwa_link_{i}"/><child link="iiwa_link_{i + 1}"/>'
            f"{_origin(xyz, rpy)}<axis xyz=\"0 0 1\"/>"
            f'<limit lower="{Q_MIN[i]:.9g}" upper="{Q_MAX[i]:.9g}" effort="{TAU_MAX[i]:.9g}" '
            f'velocity="{DQ_MAX[i]:.9g}"/><dynamics damping="0" friction="0"/></joint>')
    parts.append(
        f'<joint name="iiwa_joint_ee" type="fixed"><parent link="iiwa_link_7"/>'
        f'<child link="{FLANGE_LINK}"/>{_origin(_FLANGE_OFFSET)}</joint>')
    parts.append(_frame_link(FLANGE_LINK))
    return parts


def _frame_link(name: str) -> str:
    # Pure frames carry a negligible mass: PyBullet gives mass-less links a default mass.
    return f'<link name="{name}">' + _inertial(1e-4, np.zeros(3), 1e-8, 1e-8, 1e-8) + "</link>"


def _fixed(name: str, parent: str, child: str, T: np.ndarray) -> str:
    return (f'<joint name="{name}" type="fixed"><parent link="{parent}"/>'
            f'<child link="{child}"/>{_origin(T[:3, 3], _rpy(T[:3, :3]))}</joint>')


def _tool(tool: ToolModel) -> list[str]:
    T_E_U = tool.T_E_U.matrix
    T_E_C = tool.T_E_C.matrix
    probe_axis = T_E_U[:3, 2]
    u_origin = T_E_U[:3, 3]
    # Tool body: a mount plate at the flange, a holder down to the probe, the probe head and
    # a camera housing, all in the flange frame E.
    m = tool.mass_kg
    size = np.array([0.10, 0.12, max(0.05, float(u_origin[2]))])
    ixx = max(m * (size[1] ** 2 + size[2] ** 2) / 12.0, _INERTIA_FLOOR)
    iyy = max(m * (size[0] ** 2 + size[2] ** 2) / 12.0, _INERTIA_FLOOR)
    izz = max(m * (size[0] ** 2 + size[1] ** 2) / 12.0, _INERTIA_FLOOR)
    holder_len = float(np.linalg.norm(u_origin)) - 0.06
    holder_mid = 0.5 * (u_origin - 0.06 * probe_axis)
    probe_mid = u_origin - 0.05 * probe_axis  # probe head: 0.1 m long ending at the face
    fw = tool.probe.footprint_m
    link = (
        f'<link name="{TOOL_LINK}">'
        + _inertial(m, tool.com_e, ixx, iyy, izz)
        + _shape("visual", np.array([0.0, 0.0, 0.01]), (0.0, 0.0, 0.0),
                 '<cylinder radius="0.045" length="0.02"/>', "tool_grey")
        + _shape("visual", holder_mid, _axis_rpy(probe_axis),
                 f'<box size="0.03 0.03 {max(holder_len, 0.01):.6g}"/>', "tool_grey")
        + _shape("visual", probe_mid, _rpy(T_E_U[:3, :3]),
                 f'<box size="{fw:.6g} 0.02 0.1"/>', "probe_blue")
        + _shape("visual", T_E_C[:3, 3] - 0.015 * T_E_C[:3, 2], _rpy(T_E_C[:3, :3]),
                 '<box size="0.09 0.025 0.025"/>', "camera_black")
        + _shape("collision", probe_mid, _rpy(T_E_U[:3, :3]), f'<box size="{fw:.6g} 0.02 0.1"/>')
        + "</link>")
    guide = tool.needle_guide
    angle_lo = min(0.0, guide.angle_min_rad)
    needle_r = 0.0006
    L = guide.needle_length_m
    parts = [
        link,
        _fixed("tool_mount", FLANGE_LINK, TOOL_LINK, np.eye(4)),
        _frame_link(PROBE_LINK),
        _fixed("probe_mount", FLANGE_LINK, PROBE_LINK, T_E_U),
        _frame_link(CAMERA_LINK),
        _fixed("camera_mount", FLANGE_LINK, CAMERA_LINK, T_E_C),
        f'<link name="{GUIDE_LINK}">'
        + _inertial(0.05, np.array([0.0, 0.0, -0.02]), 2e-5, 2e-5, 1e-5)
        + _shape("visual", np.array([0.0, 0.0, -0.02]), (0.0, 0.0, 0.0),
                 '<box size="0.012 0.012 0.04"/>', "guide_white")
        + "</link>",
        f'<joint name="{GUIDE_JOINT}" type="revolute"><parent link="{PROBE_LINK}"/>'
        f'<child link="{GUIDE_LINK}"/>{_origin(guide.pivot_u)}<axis xyz="0 1 0"/>'
        f'<limit lower="{angle_lo:.9g}" upper="{guide.angle_max_rad:.9g}" effort="5" '
        f'velocity="6"/><dynamics damping="0" friction="0"/></joint>',
        f'<link name="{NEEDLE_LINK}">'
        + _inertial(0.01, np.array([0.0, 0.0, -L / 2]), 2e-5, 2e-5, 1e-6)
        + _shape("visual", np.array([0.0, 0.0, -L / 2]), (0.0, 0.0, 0.0),
                 f'<cylinder radius="{needle_r}" length="{L:.6g}"/>', "needle_steel")
        + "</link>",
        f'<joint name="{INSERTION_JOINT}" type="prismatic"><parent link="{GUIDE_LINK}"/>'
        f'<child link="{NEEDLE_LINK}"/>{_origin((0.0, 0.0, 0.0))}<axis xyz="0 0 1"/>'
        f'<limit lower="0" upper="{guide.max_depth_m:.9g}" effort="20" velocity="0.05"/>'
        f'<dynamics damping="0" friction="0"/></joint>',
    ]
    return parts


_MATERIALS = (
    '<material name="iiwa_orange"><color rgba="1.0 0.42 0.04 1"/></material>'
    '<material name="iiwa_grey"><color rgba="0.55 0.55 0.55 1"/></material>'
    '<material name="tool_grey"><color rgba="0.7 0.7 0.72 1"/></material>'
    '<material name="probe_blue"><color rgba="0.2 0.3 0.6 1"/></material>'
    '<material name="camera_black"><color rgba="0.1 0.1 0.1 1"/></material>'
    '<material name="guide_white"><color rgba="0.95 0.95 0.95 1"/></material>'
    '<material name="needle_steel"><color rgba="0.8 0.8 0.85 1"/></material>'
)


def urdf_text(tool: ToolModel) -> str:
    """The URDF of the iiwa 7 R800 with ``tool`` on its flange (see the module docstring for
    the link and joint names)."""
    body = "\n".join([_MATERIALS, *_arm_links(), *_arm_joints(), *_tool(tool)])
    return f'<?xml version="1.0"?>\n<robot name="iiwa7_biopsy">\n{body}\n</robot>\n'


def _cache_dir() -> Path:
    env = os.environ.get("AUTOBIOPSY_CACHE")
    if env:
        return Path(env)
    return Path(tempfile.gettempdir()) / f"autobiopsy-{os.getuid() if hasattr(os, 'getuid') else 0}"


def write_urdf(tool: ToolModel | None = None, directory: str | Path | None = None) -> Path:
    """Write the URDF for ``tool`` (:func:`sim_tool` when None) and return its path.

    The file is named by a hash of its content, written atomically, and reused when it exists,
    so parallel test processes may share ``directory``. Default directory:
    ``$AUTOBIOPSY_CACHE`` or ``<tmp>/autobiopsy-<uid>``.
    """
    text = urdf_text(tool if tool is not None else sim_tool())
    folder = Path(directory) if directory is not None else _cache_dir() / "urdf"
    folder.mkdir(parents=True, exist_ok=True)
    digest = hashlib.sha256(text.encode()).hexdigest()[:16]
    path = folder / f"iiwa7_tool_{digest}.urdf"
    if not path.exists() or path.read_text() != text:
        fd, tmp = tempfile.mkstemp(dir=folder, suffix=".urdf.tmp")
        with os.fdopen(fd, "w") as fh:
            fh.write(text)
        os.replace(tmp, path)
    return path


def description(tool: ToolModel | None, urdf_path: str | Path,
                home_q: np.ndarray | None = None) -> RobotDescription:
    """The :class:`RobotDescription` of the generated URDF: 7 arm joints, iiwa 7 limits.

    ``tool`` is accepted for symmetry with :func:`write_urdf` (the URDF already carries it).
    """
    del tool
    return RobotDescription(
        urdf_path=str(urdf_path), base_link=BASE_LINK, flange_link=FLANGE_LINK,
        joint_names=list(ARM_JOINTS), q_min=Q_MIN.copy(), q_max=Q_MAX.copy(),
        dq_max=DQ_MAX.copy(), tau_max=TAU_MAX.copy(),
        home_q=(HOME_Q if home_q is None else np.asarray(home_q, dtype=float)).copy())
