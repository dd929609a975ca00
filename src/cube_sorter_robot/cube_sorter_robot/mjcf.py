"""MuJoCo (MJCF) model of the CRS A465 arm (CTU's "CRS97") with a two-finger parallel gripper,
and the simulated world built from a scene. No ROS.

Frames and units: metres, radians, kilograms, seconds, newtons. ``base_link`` is the MuJoCo
world frame: the robot base, z up, the table top at z = 0 (shared/spec.md).

The arm
    The kinematic chain is generated from the standard Denavit-Hartenberg table of
    ``ctu_crs.CRS97(tty_dev=None)`` (``dh_d``, ``dh_a``, ``dh_alpha``, ``dh_offset``); link i
    of ctu_crs is ``Tz(d_i) Rz(q_i + offset_i) Tx(a_i) Rx(alpha_i)``. Body ``link_i`` has its
    frame at DH frame i-1 turned by ``Rz(offset_i + q_i)``, and joint ``joint_i`` turns about
    its z axis, so MuJoCo's ``qpos`` of ``joint_i`` is exactly ctu_crs's ``q[i-1]`` (same zero,
    same sign) and the ``flange`` site is exactly ``CRS97().fk(q)``. Joint ranges are ctu_crs's
    ``q_min``/``q_max`` (via ``limits.py``).

    Link shapes approximate the A465's castings (upper arm 0.3048 m, forearm 0.3302 m, wrist
    to flange 0.0762 m, shoulder 0.3052 m above the table); masses sum to about 31 kg (the
    A465's published arm weight), inertias are those of the shapes with the link's mass.

    Servos: each arm joint has a position actuator ``joint_i_position`` (stiffness kp,
    ctrl = reference angle [rad]) and a velocity actuator ``joint_i_velocity`` (gain kv,
    ctrl = reference rate [rad/s]); together a PD servo with velocity feed-forward,
    ``tau = kp (q_ref - q) + kv (dq_ref - dq)``. Gravity is compensated by the servo
    (MuJoCo ``gravcomp`` routed through the actuators, ``actuatorgravcomp``), as the real
    controller's integral term would; the force stays within each joint's
    ``actuatorfrcrange``. A payload (a cube) is not compensated. Drive them with
    ``RobotIndex.set_arm_command(data, q_ref, dq_ref)`` before every ``mj_step``.

    Velocity and acceleration limits are not modelled by MuJoCo; they are data in
    ``limits.py`` (CRS A465 specification: about 180 deg/s for joints 1-3, 172 deg/s for
    joints 4-6; 720 and 1430 deg/s^2), re-exported here as ``JOINT_VELOCITY_LIMITS_RAD_S``
    and ``JOINT_ACCELERATION_LIMITS_RAD_S2``. The velocity actuators' ctrl ranges are the
    velocity limits.

The gripper
    Body ``gripper`` sits on the flange with axes parallel to it. Two fingers slide along the
    flange x axis: ``gripper_finger_left`` towards +x, ``gripper_finger_right`` towards -x;
    each joint value is the distance [m] of its pad's inner face from the flange z axis, so the
    opening (the distance between the pads) is their sum, 0 .. ``GRIPPER_OPENING_MAX_M``
    (0.08 m). An equality constraint keeps the two equal (the fingers stay centred on the
    TCP); the fixed tendon ``gripper_opening`` (= left + right) carries one position actuator
    ``gripper`` whose ctrl is the commanded opening [m]; its force is limited to
    ``GRIPPER_FORCE_MAX_N``, which is the squeeze on a grasped cube. Pads have high friction
    (condim 4) and stiff soft contacts. No weld, no mocap: a cube is held by contact only.

    Site ``tcp``: between the pad centres, ``TCP_OFFSET_M`` (0.12 m) along the flange z axis,
    axes parallel to the flange (the same as ``kinematics.DEFAULT_TCP_OFFSET_M``). With the
    tool pointing down the fingers close along the TCP x axis, i.e. along the direction
    ``yaw`` of ``kinematics.grasp_pose_down``. The fingertips end ``PAD_HALF_HEIGHT_M`` below
    the TCP.

The world (``world_mjcf``)
    A table (top at z = 0), a cage (four posts and a top frame, outside the 0.8 m workspace
    sector), the scene camera ``scene_camera`` hanging from a bar of the cage's top frame,
    the boxes (static floor and four walls, and the marker tab lying on the table with its
    top face where ``scene.box_marker_pose`` says) and the cubes (free bodies with the
    marker on all six faces). Marker textures come from ``markers.py`` (``cv2.aruco``) at
    build time. Robot geoms collide with the world and the cubes, not with each other.
    ``camera_pose`` / ``camera_intrinsics`` give the camera's ground truth (OpenCV
    convention); the keyframe ``home`` is the initial state.

    Cube faces: on the top face (+z of the cube body) the marker's x axis (image right) is
    the cube body's x axis, at angle ``yaw`` in the table plane, and its y axis (image up) the
    body's y axis. On each side face the marker stands upright (its y axis along the body's
    +z), as seen from outside. On the bottom face marker x is the body's x axis.
"""

from __future__ import annotations

import math
import os
import tempfile
from dataclasses import dataclass
from functools import lru_cache
from typing import Final, Sequence
from xml.sax.saxutils import quoteattr

import numpy as np
from numpy.typing import ArrayLike

from cube_sorter_robot import limits as _limits
from cube_sorter_robot import markers
from cube_sorter_robot import scene as _scene
from cube_sorter_robot.transforms import rot_x, rot_z

# --------------------------------------------------------------------------- public names
#: Arm joint names, joint 1 (waist) .. joint 6 (tool roll), in ctu_crs order.
JOINT_NAMES: Final[tuple[str, ...]] = tuple(f"joint_{i}" for i in range(1, 7))
#: Arm link bodies; ``link_i`` is moved by ``joint_i``. ``base_link`` is fixed to the world.
LINK_BODY_NAMES: Final[tuple[str, ...]] = tuple(f"link_{i}" for i in range(1, 7))
BASE_BODY_NAME: Final[str] = "base_link"
#: Position actuators (ctrl: joint angle reference [rad]).
ARM_POSITION_ACTUATOR_NAMES: Final[tuple[str, ...]] = tuple(f"{j}_position" for j in JOINT_NAMES)
#: Velocity actuators (ctrl: joint rate reference [rad/s]).
ARM_VELOCITY_ACTUATOR_NAMES: Final[tuple[str, ...]] = tuple(f"{j}_velocity" for j in JOINT_NAMES)
#: Finger slide joints [m]; each is half the opening when the coupling holds.
FINGER_JOINT_NAMES: Final[tuple[str, str]] = ("gripper_finger_left", "gripper_finger_right")
FINGER_BODY_NAMES: Final[tuple[str, str]] = (
    "gripper_finger_left_link", "gripper_finger_right_link")
FINGER_PAD_GEOM_NAMES: Final[tuple[str, str]] = ("gripper_pad_left", "gripper_pad_right")
GRIPPER_BODY_NAME: Final[str] = "gripper"
#: Fixed tendon: opening between the pads [m] = left + right finger joint.
GRIPPER_TENDON_NAME: Final[str] = "gripper_opening"
#: Position actuator on the tendon (ctrl: commanded opening [m]).
GRIPPER_ACTUATOR_NAME: Final[str] = "gripper"
GRIPPER_COUPLING_NAME: Final[str] = "gripper_coupling"
FLANGE_SITE_NAME: Final[str] = "flange"
TCP_SITE_NAME: Final[str] = "tcp"
CAMERA_NAME: Final[str] = "scene_camera"
TABLE_GEOM_NAME: Final[str] = "table"
HOME_KEYFRAME_NAME: Final[str] = "home"

# --------------------------------------------------------------------------- limits
#: Joint velocity limits [rad/s], joints 1..6: CRS A465 specification, about 180 deg/s for
#: joints 1-3 and 172 deg/s for 4-6 (see limits.py for the citation).
JOINT_VELOCITY_LIMITS_RAD_S: Final[np.ndarray] = _limits.joint_velocity_limits_rad_s
#: Joint acceleration limits [rad/s^2], joints 1..6: 720 deg/s^2 (1-3), 1430 deg/s^2 (4-6).
JOINT_ACCELERATION_LIMITS_RAD_S2: Final[np.ndarray] = _limits.joint_acceleration_limits_rad_s2

# --------------------------------------------------------------------------- physics
# 2 ms steps with the implicitfast integrator (actuator and joint damping implicit).
# Elliptic friction cones with impratio 100 (friction constraints 100 times stiffer than the
# normal ones) and stiff pad contacts (below) keep a squeezed cube from creeping in the fingers
# while the arm moves: over calibrate_hand_eye --live's 15-pose tour at 10 % speed the cube moved
# 1.39 mm with impratio 10 and the old pads (solref 0.005, solimp 0.95 0.99), 0.86 mm with
# impratio 100 alone, 0.64 mm with the stiff pads alone, 0.57 mm with both (the hand-eye error
# 1.62 -> 0.75 mm, 0.094 -> 0.045 deg); friction 3 instead of 1.5, torsional friction 0.05 and
# noslip iterations changed nothing measurable. Newton needs its iteration budget: with 30 / 10
# (line search) iterations the solve of a 50 g cube squeezed with 30 N sometimes stopped
# unconverged when the arm braked hard, and launched the cube. It converges in 1-3
# iterations in the usual case, so the budget costs nothing then.
#: Integration step [s].
TIMESTEP_S: Final[float] = 0.002
_OPTION_XML: Final[str] = (
    f'<option timestep="{TIMESTEP_S}" integrator="implicitfast" cone="elliptic" '
    'impratio="100" solver="Newton" iterations="100" ls_iterations="50"/>'
)

#: Servo stiffness [N m/rad] and velocity gain [N m s/rad], joints 1..6.
ARM_KP_NM_PER_RAD: Final[tuple[float, ...]] = (20000.0, 20000.0, 15000.0, 1500.0, 1500.0, 1000.0)
ARM_KV_NMS_PER_RAD: Final[tuple[float, ...]] = (300.0, 400.0, 200.0, 20.0, 20.0, 10.0)
#: Actuator torque limits [N m] (servo plus gravity compensation), joints 1..6.
ARM_TORQUE_LIMITS_NM: Final[tuple[float, ...]] = (300.0, 300.0, 200.0, 40.0, 40.0, 20.0)
#: Reflected motor inertia [kg m^2] (gear ratio ~100, rotor ~3e-5 kg m^2 for 1-3).
ARM_ARMATURE_KG_M2: Final[tuple[float, ...]] = (0.3, 0.3, 0.3, 0.05, 0.05, 0.03)
#: Viscous joint friction [N m s/rad].
ARM_DAMPING_NMS_PER_RAD: Final[tuple[float, ...]] = (5.0, 5.0, 5.0, 0.5, 0.5, 0.3)

# --------------------------------------------------------------------------- gripper geometry
#: Largest opening between the pads [m] (the 40 mm cube plus 40 mm of margin): the arm's, in limits.
GRIPPER_OPENING_MAX_M: Final[float] = _limits.GRIPPER_OPENING_MAX_M
#: Squeeze limit of the gripper actuator [N].
GRIPPER_FORCE_MAX_N: Final[float] = 30.0
GRIPPER_KP_N_PER_M: Final[float] = 1500.0
GRIPPER_KV_NS_PER_M: Final[float] = 30.0
_PALM_HEIGHT_M: Final[float] = 0.06          # flange face to the finger roots
_PALM_HALF_X_M: Final[float] = 0.065
_PALM_HALF_Y_M: Final[float] = 0.025
_FINGER_HALF_THICKNESS_M: Final[float] = 0.005
_FINGER_HALF_WIDTH_M: Final[float] = 0.011   # along flange y
#: The finger pads' width along flange y [m] (the fingers' width).
PAD_WIDTH_M: Final[float] = 2.0 * _FINGER_HALF_WIDTH_M
_PAD_THICKNESS_M: Final[float] = 0.004
#: Half the pad height along flange z [m]; the fingertips are this far beyond the TCP.
PAD_HALF_HEIGHT_M: Final[float] = 0.0125
#: Flange to TCP along the flange z axis [m]: the centre between the two pads.
TCP_OFFSET_M: Final[float] = 0.12
_FINGER_LENGTH_M: Final[float] = TCP_OFFSET_M - _PALM_HEIGHT_M + PAD_HALF_HEIGHT_M  # root to tip

# --------------------------------------------------------------------------- world geometry
_TABLE_HALF_SIZE_M: Final[tuple[float, float, float]] = (1.0, 1.15, 0.02)
_TABLE_CENTRE_XY_M: Final[tuple[float, float]] = (0.25, 0.0)
#: Cage posts at x = -0.6 / 1.1 m and y = +-1.05 m (all farther than 1.2 m from the base).
_CAGE_X_M: Final[tuple[float, float]] = (-0.6, 1.1)
_CAGE_Y_M: Final[float] = 1.05
_CAGE_HEIGHT_M: Final[float] = 2.0
_CAGE_BAR_HALF_M: Final[float] = 0.02
#: Radius [m] of the workspace sector that the cage and the camera mount stay outside of.
WORKSPACE_RADIUS_M: Final[float] = 0.8

# Collision classes: robot geoms (contype 2, conaffinity 1) touch the world and the cubes
# but not each other; world and cubes (contype 1, conaffinity 3) touch everything.
_ROBOT_CONTACT = 'contype="2" conaffinity="1"'
_WORLD_CONTACT = 'contype="1" conaffinity="3"'
_VISUAL_ONLY = 'contype="0" conaffinity="0"'


# =========================================================================== helpers
def _f(value: float) -> str:
    """A float written with round-trip precision."""
    return repr(float(value))


def _v(values: ArrayLike) -> str:
    return " ".join(_f(x) for x in np.asarray(values, dtype=float).ravel())


def _quat_from_matrix(R: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z) of a rotation matrix, w >= 0, as MuJoCo computes it.

    Not ``transforms.quat_wxyz_from_matrix``: that one differs in the last bit for some
    rotations (about 6 % of random yaws), which would change the MJCF text and the keyframe
    of random scenes; this keeps the generated worlds to the bit."""
    import mujoco

    quat = np.empty(4)
    mujoco.mju_mat2Quat(quat, np.ascontiguousarray(R, dtype=float).ravel())
    quat /= np.linalg.norm(quat)
    return quat if quat[0] >= 0.0 else -quat


def _q(R: np.ndarray) -> str:
    return _v(_quat_from_matrix(R))


@dataclass(frozen=True)
class _Dh:
    """The CRS97 DH table and limits, read from ctu_crs (arrays of shape (6,))."""

    d_m: np.ndarray
    a_m: np.ndarray
    alpha_rad: np.ndarray
    offset_rad: np.ndarray
    q_min_rad: np.ndarray
    q_max_rad: np.ndarray
    q_home_rad: np.ndarray


@lru_cache(maxsize=1)
def _crs97_dh() -> _Dh:
    from ctu_crs import CRS97

    robot = CRS97(tty_dev=None)  # opens no serial line
    return _Dh(
        d_m=np.array(robot.dh_d, dtype=float),
        a_m=np.array(robot.dh_a, dtype=float),
        alpha_rad=np.array(robot.dh_alpha, dtype=float),
        offset_rad=np.array(robot.dh_offset, dtype=float),
        q_min_rad=np.array(_limits.q_min_rad, dtype=float),
        q_max_rad=np.array(_limits.q_max_rad, dtype=float),
        q_home_rad=np.array(robot.q_home, dtype=float),
    )


# =========================================================================== mass model
@dataclass(frozen=True)
class _Shape:
    """One primitive of a link, in the link body's frame.

    kind: "cylinder" or "capsule" (from ``p0`` to ``p1``, ``radius``) or "box" (centre
    ``p0``, half sizes ``half``, axes of the body frame). ``extra``: more geom attributes.
    """

    kind: str
    p0: tuple[float, float, float]
    p1: tuple[float, float, float] = (0.0, 0.0, 0.0)
    radius: float = 0.0
    half: tuple[float, float, float] = (0.0, 0.0, 0.0)
    material: str = "crs_blue"
    name: str | None = None
    extra: str = ""

    def volume(self) -> float:
        if self.kind == "box":
            return 8.0 * float(np.prod(self.half))
        length = float(np.linalg.norm(np.subtract(self.p1, self.p0)))
        return math.pi * self.radius**2 * length

    def centre(self) -> np.ndarray:
        if self.kind == "box":
            return np.array(self.p0, dtype=float)
        return 0.5 * (np.array(self.p0, dtype=float) + np.array(self.p1, dtype=float))

    def inertia_about_centre(self, mass: float) -> np.ndarray:
        """Inertia tensor [kg m^2] about the shape's centre, body axes (a capsule counts as
        the cylinder between its end points)."""
        if self.kind == "box":
            a, b, c = (2.0 * h for h in self.half)
            return np.diag((b * b + c * c, a * a + c * c, a * a + b * b)) * mass / 12.0
        axis = np.subtract(self.p1, self.p0).astype(float)
        length = float(np.linalg.norm(axis))
        axis /= length
        i_axis = 0.5 * mass * self.radius**2
        i_perp = mass * (3.0 * self.radius**2 + length**2) / 12.0
        return i_perp * (np.eye(3) - np.outer(axis, axis)) + i_axis * np.outer(axis, axis)

    def geom_xml(self, contact: str) -> str:
        name = f" name={quoteattr(self.name)}" if self.name else ""
        if self.kind == "box":
            shape = f'type="box" pos="{_v(self.p0)}" size="{_v(self.half)}"'
        else:
            shape = (
                f'type="{self.kind}" fromto="{_v(self.p0)} {_v(self.p1)}" '
                f'size="{_f(self.radius)}"'
            )
        extra = f" {self.extra}" if self.extra else ""
        return f'<geom{name} {shape} material="{self.material}" {contact}{extra}/>'


def _inertial_xml(mass_kg: float, shapes: Sequence[_Shape]) -> str:
    """``<inertial>`` of a link of ``mass_kg`` spread over ``shapes`` in proportion to volume."""
    volumes = np.array([s.volume() for s in shapes])
    masses = mass_kg * volumes / volumes.sum()
    centres = np.array([s.centre() for s in shapes])
    com = (masses[:, None] * centres).sum(axis=0) / mass_kg
    inertia = np.zeros((3, 3))
    for shape, m, c in zip(shapes, masses, centres):
        r = c - com
        inertia += shape.inertia_about_centre(m) + m * (np.dot(r, r) * np.eye(3) - np.outer(r, r))
    full = (inertia[0, 0], inertia[1, 1], inertia[2, 2],
            inertia[0, 1], inertia[0, 2], inertia[1, 2])
    return f'<inertial pos="{_v(com)}" mass="{_f(mass_kg)}" fullinertia="{_v(full)}"/>'


def _arm_links(dh: _Dh) -> list[tuple[float, list[_Shape]]]:
    """Mass [kg] and shapes of link_1 .. link_6, each in its body frame (DH frame i-1 turned
    by Rz(offset_i + q_i); joint i is the z axis through the origin)."""
    d, a = dh.d_m, dh.a_m
    # z axis of DH frame i (the next joint's axis) in body i: Rx(alpha_i) e_z.
    next_axis = [(0.0, -math.sin(al), math.cos(al)) for al in dh.alpha_rad]

    def axis_cylinder(centre, axis, radius, half_length, material="crs_blue"):
        c, u = np.asarray(centre, dtype=float), np.asarray(axis, dtype=float)
        return _Shape("cylinder", tuple(c - half_length * u), tuple(c + half_length * u),
                      radius, material=material)

    return [
        (7.0, [  # waist column, shoulder housing across the joint-2 axis
            _Shape("cylinder", (0.0, 0.0, 0.17), (0.0, 0.0, d[0] - 0.05), 0.08),
            axis_cylinder((0.0, 0.0, d[0]), next_axis[0], 0.075, 0.085),
        ]),
        (6.0, [  # upper arm along x of body 2, elbow housing
            _Shape("box", (0.5 * a[1], 0.0, 0.0), half=(0.5 * a[1], 0.05, 0.045)),
            axis_cylinder((a[1], 0.0, d[1]), next_axis[1], 0.06, 0.065),
        ]),
        (3.0, [  # elbow and the root of the forearm along the joint-4 axis
            axis_cylinder((0.0, 0.0, 0.0), (0.0, 0.0, 1.0), 0.058, 0.06, "crs_grey"),
            _Shape("cylinder", (0.0, 0.0, 0.0), tuple(0.09 * np.array(next_axis[2])), 0.05,
                   material="crs_grey"),
        ]),
        (3.5, [  # forearm
            _Shape("capsule", (0.0, 0.0, 0.09), (0.0, 0.0, d[3] - 0.05), 0.042),
        ]),
        (1.5, [  # wrist pitch housing
            axis_cylinder((0.0, 0.0, 0.0), (0.0, 0.0, 1.0), 0.04, 0.045, "crs_grey"),
        ]),
        (0.5, [  # tool roll and flange plate
            _Shape("cylinder", (0.0, 0.0, 0.03), (0.0, 0.0, d[5]), 0.032, material="crs_grey"),
        ]),
    ]


_BASE_MASS_KG: Final[float] = 8.0
_PALM_MASS_KG: Final[float] = 0.8
_FINGER_MASS_KG: Final[float] = 0.1


# =========================================================================== robot XML
@dataclass(frozen=True)
class _RobotParts:
    """The robot's MJCF fragments, to be placed into one ``<mujoco>`` document."""

    default: str
    asset: str
    worldbody: str
    tendon: str
    equality: str
    actuator: str


def _gripper_xml(pos: Sequence[float], R: np.ndarray) -> str:
    """The gripper body, placed at the flange (``pos``, ``R`` in link_6: the flange pose)."""
    palm = _Shape("box", (0.0, 0.0, 0.5 * _PALM_HEIGHT_M),
                  half=(_PALM_HALF_X_M, _PALM_HALF_Y_M, 0.5 * _PALM_HEIGHT_M),
                  material="gripper_dark", name="gripper_palm")
    fingers = []
    for side, (joint, body, pad_name) in zip(
        (+1.0, -1.0), zip(FINGER_JOINT_NAMES, FINGER_BODY_NAMES, FINGER_PAD_GEOM_NAMES)
    ):
        finger = _Shape(
            "box",
            (side * (_PAD_THICKNESS_M + _FINGER_HALF_THICKNESS_M), 0.0, 0.5 * _FINGER_LENGTH_M),
            half=(_FINGER_HALF_THICKNESS_M, _FINGER_HALF_WIDTH_M, 0.5 * _FINGER_LENGTH_M),
            material="gripper_metal",
        )
        pad = _Shape(
            "box",
            (side * 0.5 * _PAD_THICKNESS_M, 0.0, _FINGER_LENGTH_M - PAD_HALF_HEIGHT_M),
            half=(0.5 * _PAD_THICKNESS_M, _FINGER_HALF_WIDTH_M, PAD_HALF_HEIGHT_M),
            material="gripper_pad", name=pad_name, extra='class="gripper_pad"',
        )
        fingers.append(
            f'<body name="{body}" pos="0 0 {_f(_PALM_HEIGHT_M)}" gravcomp="1">'
            f"{_inertial_xml(_FINGER_MASS_KG, [finger, pad])}"
            f'<joint name="{joint}" class="gripper_finger" axis="{_f(side)} 0 0"/>'
            f"{finger.geom_xml(_ROBOT_CONTACT)}{pad.geom_xml('')}"
            "</body>"
        )
    return (
        f'<body name="{GRIPPER_BODY_NAME}" pos="{_v(pos)}" quat="{_q(R)}" gravcomp="1">'
        f"{_inertial_xml(_PALM_MASS_KG, [palm])}"
        f"{palm.geom_xml(_ROBOT_CONTACT)}"
        f'<site name="{TCP_SITE_NAME}" pos="0 0 {_f(TCP_OFFSET_M)}" size="0.004" '
        'rgba="1 0 0 1" group="4"/>'
        + "".join(fingers)
        + "</body>"
    )


def _robot_parts() -> _RobotParts:
    dh = _crs97_dh()
    links = _arm_links(dh)
    base = _Shape("cylinder", (0.0, 0.0, 0.0), (0.0, 0.0, 0.17), 0.1, material="crs_grey")

    # Build the chain from the innermost body outwards, as nested XML.
    inner = (
        f'<site name="{FLANGE_SITE_NAME}" pos="{_v((dh.a_m[5], 0.0, dh.d_m[5]))}" '
        f'quat="{_q(rot_x(dh.alpha_rad[5]))}" size="0.005" rgba="0 1 0 1" group="4"/>'
        + _gripper_xml(pos=(dh.a_m[5], 0.0, dh.d_m[5]), R=rot_x(dh.alpha_rad[5]))
    )
    for i in reversed(range(6)):
        mass, shapes = links[i]
        if i == 0:
            R_parent_body = rot_z(dh.offset_rad[0])
            pos = np.zeros(3)
        else:  # body i+1 in body i: Tz(d_i) Tx(a_i) Rx(alpha_i) Rz(offset_{i+1})
            R_parent_body = rot_x(dh.alpha_rad[i - 1]) @ rot_z(dh.offset_rad[i])
            pos = np.array((dh.a_m[i - 1], 0.0, dh.d_m[i - 1]))
        geoms = "".join(s.geom_xml(_ROBOT_CONTACT) for s in shapes)
        inner = (
            f'<body name="{LINK_BODY_NAMES[i]}" pos="{_v(pos)}" quat="{_q(R_parent_body)}" '
            'gravcomp="1">'
            f"{_inertial_xml(mass, shapes)}"
            f'<joint name="{JOINT_NAMES[i]}" class="crs_joint" axis="0 0 1" '
            f'range="{_f(dh.q_min_rad[i])} {_f(dh.q_max_rad[i])}" '
            f'damping="{_f(ARM_DAMPING_NMS_PER_RAD[i])}" armature="{_f(ARM_ARMATURE_KG_M2[i])}" '
            f'actuatorfrcrange="{_f(-ARM_TORQUE_LIMITS_NM[i])} {_f(ARM_TORQUE_LIMITS_NM[i])}"/>'
            f"{geoms}{inner}</body>"
        )
    worldbody = (
        f'<body name="{BASE_BODY_NAME}">'
        f"{_inertial_xml(_BASE_MASS_KG, [base])}"
        f"{base.geom_xml(_ROBOT_CONTACT)}{inner}</body>"
    )

    default = (
        '<default class="crs_joint"><joint type="hinge" actuatorgravcomp="true"/></default>'
        '<default class="gripper_finger"><joint type="slide" range="0 '
        f'{_f(0.5 * GRIPPER_OPENING_MAX_M)}" damping="2" armature="0.02" '
        'actuatorgravcomp="true"/></default>'
        # Finger pads: rubber-like, high friction with torsional friction, stiff contacts
        # (timeconst 2 steps, impedance 0.99..0.999: creep in the grip, see _OPTION_XML).
        '<default class="gripper_pad"><geom contype="2" conaffinity="1" condim="4" '
        'friction="1.5 0.01 0.0001" solref="0.004 1" solimp="0.99 0.999 0.0005" '
        'priority="1"/></default>'
    )
    asset = (
        '<material name="crs_blue" rgba="0.16 0.32 0.62 1" specular="0.2"/>'
        '<material name="crs_grey" rgba="0.55 0.57 0.6 1" specular="0.2"/>'
        '<material name="gripper_dark" rgba="0.15 0.15 0.15 1"/>'
        '<material name="gripper_metal" rgba="0.7 0.7 0.72 1"/>'
        '<material name="gripper_pad" rgba="0.9 0.45 0.1 1"/>'
    )
    tendon = (
        f'<fixed name="{GRIPPER_TENDON_NAME}">'
        f'<joint joint="{FINGER_JOINT_NAMES[0]}" coef="1"/>'
        f'<joint joint="{FINGER_JOINT_NAMES[1]}" coef="1"/></fixed>'
    )
    equality = (
        f'<joint name="{GRIPPER_COUPLING_NAME}" joint1="{FINGER_JOINT_NAMES[1]}" '
        f'joint2="{FINGER_JOINT_NAMES[0]}" polycoef="0 1 0 0 0" solref="0.005 1"/>'
    )
    v_max = JOINT_VELOCITY_LIMITS_RAD_S
    actuator = "".join(
        f'<position name="{ARM_POSITION_ACTUATOR_NAMES[i]}" joint="{JOINT_NAMES[i]}" '
        f'kp="{_f(ARM_KP_NM_PER_RAD[i])}" ctrlrange="{_f(dh.q_min_rad[i])} {_f(dh.q_max_rad[i])}"/>'
        for i in range(6)
    ) + "".join(
        f'<velocity name="{ARM_VELOCITY_ACTUATOR_NAMES[i]}" joint="{JOINT_NAMES[i]}" '
        f'kv="{_f(ARM_KV_NMS_PER_RAD[i])}" ctrlrange="{_f(-v_max[i])} {_f(v_max[i])}"/>'
        for i in range(6)
    ) + (
        f'<position name="{GRIPPER_ACTUATOR_NAME}" tendon="{GRIPPER_TENDON_NAME}" '
        f'kp="{_f(GRIPPER_KP_N_PER_M)}" kv="{_f(GRIPPER_KV_NS_PER_M)}" '
        f'ctrlrange="0 {_f(GRIPPER_OPENING_MAX_M)}" '
        f'forcerange="{_f(-GRIPPER_FORCE_MAX_N)} {_f(GRIPPER_FORCE_MAX_N)}"/>'
    )
    return _RobotParts(default, asset, worldbody, tendon, equality, actuator)


def _home_qpos_ctrl(dh: _Dh) -> tuple[np.ndarray, np.ndarray]:
    """Robot part of the home keyframe: arm at ctu_crs's q_home, gripper open."""
    half_open = 0.5 * GRIPPER_OPENING_MAX_M
    qpos = np.concatenate((dh.q_home_rad, (half_open, half_open)))
    ctrl = np.concatenate((dh.q_home_rad, np.zeros(6), (GRIPPER_OPENING_MAX_M,)))
    return qpos, ctrl


def _keyframe_xml(qpos: np.ndarray, ctrl: np.ndarray) -> str:
    return (f'<keyframe><key name="{HOME_KEYFRAME_NAME}" qpos="{_v(qpos)}" ctrl="{_v(ctrl)}"/>'
            "</keyframe>")


def _document(model_name: str, parts: _RobotParts, *, visual: str = "", default: str = "",
              asset: str = "", worldbody_before: str = "", worldbody_after: str = "",
              keyframe: str = "") -> str:
    sections = [
        f'<mujoco model="{model_name}">',
        '<compiler angle="radian" autolimits="true"/>',
        _OPTION_XML,
        visual,
        f"<default>{parts.default}{default}</default>",
        f"<asset>{parts.asset}{asset}</asset>",
        f"<worldbody>{worldbody_before}{parts.worldbody}{worldbody_after}</worldbody>",
        f"<tendon>{parts.tendon}</tendon>",
        f"<equality>{parts.equality}</equality>",
        f"<actuator>{parts.actuator}</actuator>",
        keyframe,
        "</mujoco>",
    ]
    return "\n".join(s for s in sections if s) + "\n"


def robot_mjcf() -> str:
    """The MJCF document of the arm and gripper alone (no table, no scene), as a string.

    ``base_link`` is the world frame. This is the single definition of the robot: the world
    (``world_mjcf``) embeds the same fragments, and ``pin_model`` parses this document.
    The keyframe ``home`` holds the arm at ctu_crs's ``q_home`` with the gripper open.
    """
    qpos, ctrl = _home_qpos_ctrl(_crs97_dh())
    keyframe = _keyframe_xml(qpos, ctrl)
    return _document("crs_a465", _robot_parts(), keyframe=keyframe)


# =========================================================================== markers
# MuJoCo cube texture faces (file attribute, rotation of the source image so that the marker
# has the orientation documented in the module docstring). Measured by rendering: on the
# +Z face ("front") image right/up are body +x/+y as given; the side faces need turning.
_CUBE_FACES: Final[tuple[tuple[str, int | None], ...]] = (
    ("fileright", 2),     # +X: cv2.ROTATE_90_COUNTERCLOCKWISE
    ("fileleft", 0),      # -X: cv2.ROTATE_90_CLOCKWISE
    ("fileup", 1),        # +Y: cv2.ROTATE_180
    ("filedown", None),   # -Y
    ("filefront", None),  # +Z (top)
    ("fileback", 1),      # -Z (bottom)
)


def _write_cube_texture(asset_dir: str, stem: str, face: np.ndarray,
                        blank_sides: bool = False) -> str:
    """Write six PNGs for a MuJoCo cube texture; return the ``<texture>`` attributes."""
    import cv2

    attrs = []
    for attr, rotation in _CUBE_FACES:
        image = face
        if blank_sides and attr != "filefront":
            image = np.full_like(face, 255)
        elif rotation is not None:
            image = cv2.rotate(face, rotation)
        path = os.path.join(asset_dir, f"{stem}_{attr[4:]}.png")
        if not cv2.imwrite(path, image):
            raise OSError(f"could not write texture {path}")
        attrs.append(f"{attr}={quoteattr(os.path.abspath(path))}")
    return " ".join(attrs)


# =========================================================================== camera
def _camera_spec(scene):
    camera = scene.camera
    position = np.asarray(camera.position_m, dtype=float).reshape(3)
    look_at = np.asarray(camera.look_at_m, dtype=float).reshape(3)
    width, height = int(camera.width_px), int(camera.height_px)
    fovy_deg = float(camera.fovy_deg)
    if not (np.all(np.isfinite(position)) and np.all(np.isfinite(look_at))):
        raise ValueError(f"camera position/look_at must be finite, got {position}, {look_at}")
    if np.linalg.norm(look_at - position) < 1e-6:
        raise ValueError("camera look_at must differ from its position")
    if width <= 0 or height <= 0:
        raise ValueError(f"camera width and height must be positive, got {width}x{height}")
    if not 0.0 < fovy_deg < 180.0:
        raise ValueError(f"camera fovy_deg must be in (0, 180), got {fovy_deg}")
    return position, look_at, width, height, fovy_deg


def camera_pose(scene) -> np.ndarray:
    """``T_base_camera_optical``, shape (4, 4): the camera's optical frame in base_link.

    Optical frame (REP 103): z forward along the line from ``scene.camera.position_m`` to
    ``look_at_m``, x to the image right, y to the image bottom; image up is base +z projected
    onto the image plane (base +x for a camera looking straight down). This is
    ``scene.camera.T_base_optical()`` (cube_sorter_robot.scene defines it; the world's camera is built from
    it). The MuJoCo camera has the same origin and looks along its own -z with y up: its
    axes are (x, -y, -z) of the optical frame.
    """
    _camera_spec(scene)
    return np.array(scene.camera.T_base_optical(), dtype=float)


def camera_intrinsics(scene) -> np.ndarray:
    """The pinhole camera matrix K, shape (3, 3), of the scene camera as MuJoCo renders it.

    fx = fy = (height / 2) / tan(fovy / 2) [px] (square pixels, no distortion), principal
    point at the image centre. In OpenCV's pixel convention (pixel centres at integer
    coordinates, which ``cv2.aruco``, ``solvePnP`` and ``calibrateCamera`` use) the centre is
    ``cx = (width - 1) / 2``, ``cy = (height - 1) / 2``; that is ``width / 2``, ``height / 2``
    measured from the outer corner of the first pixel. Measured on renders (test_model.py):
    the (width - 1) / 2 form matches to about 0.1 px, width / 2 is off by half a pixel.
    This is ``scene.camera.camera_matrix()``.
    """
    _camera_spec(scene)
    return np.array(scene.camera.camera_matrix(), dtype=float)


def _camera_xml(scene) -> str:
    """The fixed camera, its housing and the bar that holds it from the cage's top frame."""
    T = camera_pose(scene)
    position, _, width, height, fovy_deg = _camera_spec(scene)
    x_cam, y_cam = T[:3, 0], -T[:3, 1]  # MuJoCo camera: x right, y up, looking along -z
    housing_centre = position - 0.045 * T[:3, 2]  # behind the lens
    R_housing = T[:3, :3]
    parts = [
        f'<camera name="{CAMERA_NAME}" mode="fixed" pos="{_v(position)}" '
        f'xyaxes="{_v(x_cam)} {_v(y_cam)}" fovy="{_f(fovy_deg)}" resolution="{width} {height}"/>',
        f'<geom name="camera_housing" type="box" pos="{_v(housing_centre)}" '
        f'quat="{_q(R_housing)}" size="0.035 0.03 0.04" material="cage" {_VISUAL_ONLY}/>',
    ]
    top = _CAGE_HEIGHT_M
    if housing_centre[2] < top:  # a drop rod from a cross bar of the top frame
        rod_top = np.array((housing_centre[0], housing_centre[1], top))
        parts.append(
            f'<geom name="camera_rod" type="cylinder" fromto="{_v(housing_centre)} {_v(rod_top)}" '
            f'size="0.012" material="cage" {_VISUAL_ONLY}/>'
        )
        x_bar = float(np.clip(housing_centre[0], *_CAGE_X_M))
        parts.append(
            f'<geom name="camera_bar" type="box" pos="{_f(x_bar)} 0 {_f(top)}" '
            f'size="{_f(_CAGE_BAR_HALF_M)} {_f(_CAGE_Y_M)} {_f(_CAGE_BAR_HALF_M)}" '
            f'material="cage" {_VISUAL_ONLY}/>'
        )
    return "".join(parts)


# =========================================================================== world XML
def _cage_xml() -> str:
    """Four posts on the table and a rectangular top frame (static, visual and collision)."""
    h, b = _CAGE_HEIGHT_M, _CAGE_BAR_HALF_M
    x0, x1 = _CAGE_X_M
    y = _CAGE_Y_M
    geoms = []
    for i, (px, py) in enumerate(((x0, -y), (x0, y), (x1, -y), (x1, y))):
        geoms.append(f'<geom name="cage_post_{i}" type="box" pos="{_f(px)} {_f(py)} {_f(h / 2)}" '
                     f'size="{_f(b)} {_f(b)} {_f(h / 2)}" material="cage" {_WORLD_CONTACT}/>')
    xc, xh = 0.5 * (x0 + x1), 0.5 * (x1 - x0)
    for i, py in enumerate((-y, y)):
        geoms.append(f'<geom name="cage_top_x_{i}" type="box" pos="{_f(xc)} {_f(py)} {_f(h)}" '
                     f'size="{_f(xh)} {_f(b)} {_f(b)}" material="cage" {_VISUAL_ONLY}/>')
    for i, px in enumerate((x0, x1)):
        geoms.append(f'<geom name="cage_top_y_{i}" type="box" pos="{_f(px)} 0 {_f(h)}" '
                     f'size="{_f(b)} {_f(y)} {_f(b)}" material="cage" {_VISUAL_ONLY}/>')
    return "".join(geoms)


def _box_xml(scene, box, marker_material: str) -> str:
    """A static box: floor and four walls around ``scene.box_inner_size_m``, and its marker.

    The box body frame is at (box.x_m, box.y_m, 0), turned by box.yaw_rad about z; the floor
    (thickness = wall thickness) lies on the table, the walls rise to ``box_wall_height_m``
    above the table.
    """
    sx, sy = (float(v) for v in scene.box_inner_size_m)
    t, h = float(scene.box_wall_thickness_m), float(scene.box_wall_height_m)
    yaw = float(box.yaw_rad)
    R_base_box = rot_z(yaw)
    p_base_box = np.array((float(box.x_m), float(box.y_m), 0.0))
    name = f"box_{int(box.marker_id)}"
    geoms = [
        f'<geom name="{name}_floor" type="box" pos="0 0 {_f(t / 2)}" '
        f'size="{_f(sx / 2 + t)} {_f(sy / 2 + t)} {_f(t / 2)}" material="box"/>',
    ]
    for i, sign in enumerate((1.0, -1.0)):
        geoms.append(
            f'<geom name="{name}_wall_x{i}" type="box" '
            f'pos="{_f(sign * (sx + t) / 2)} 0 {_f(h / 2)}" '
            f'size="{_f(t / 2)} {_f(sy / 2 + t)} {_f(h / 2)}" material="box"/>'
        )
        geoms.append(
            f'<geom name="{name}_wall_y{i}" type="box" '
            f'pos="0 {_f(sign * (sy + t) / 2)} {_f(h / 2)}" '
            f'size="{_f(sx / 2)} {_f(t / 2)} {_f(h / 2)}" material="box"/>'
        )
    # The marker tab (cube_sorter_robot.scene, "Box marker placement"): a thin static plate lying on the
    # table whose top face is the marker plane of ``scene.box_marker_pose``.
    p_marker, R_marker = _box_marker_pose(scene, box)
    tab_half = 0.5 * float(scene.box_tab_size_m)
    tab_half_thickness = 0.5 * _box_tab_thickness(p_marker, R_marker)
    centre_base = p_marker - tab_half_thickness * R_marker[:, 2]
    centre_box = R_base_box.T @ (centre_base - p_base_box)
    R_box_marker = R_base_box.T @ R_marker
    geoms.append(
        f'<geom name="{name}_marker" type="box" pos="{_v(centre_box)}" quat="{_q(R_box_marker)}" '
        f'size="{_f(tab_half)} {_f(tab_half)} {_f(tab_half_thickness)}" '
        f'material="{marker_material}"/>'
    )
    return (f'<body name="{name}" pos="{_v(p_base_box)}" quat="{_q(R_base_box)}">'
            + "".join(geoms) + "</body>")


def _box_tab_thickness(p_marker: np.ndarray, R_marker: np.ndarray) -> float:
    """Thickness [m] of the tab: from the table up to the marker plane (the scene's
    BOX_TAB_THICKNESS_M for a marker lying flat on its tab)."""
    if abs(R_marker[2, 2] - 1.0) > 1e-9 or not p_marker[2] > 0.0:
        raise ValueError("box_marker_pose must give a marker lying face up above the table, got "
                         f"position {p_marker.tolist()} and z axis {R_marker[:, 2].tolist()}")
    return float(p_marker[2])


def _box_marker_pose(scene, box):
    position, rotation = _scene.box_marker_pose(scene, box)
    rotation = np.asarray(rotation, dtype=float).reshape(3, 3)
    return np.asarray(position, dtype=float).reshape(3), rotation


def _cube_xml(scene, cube) -> str:
    s = float(scene.cube_size_m)
    z = int(cube.layer) * s + 0.5 * s
    name = str(cube.name)
    return (
        f'<body name={quoteattr(name)} pos="{_f(cube.x_m)} {_f(cube.y_m)} {_f(z)}" '
        f'quat="{_q(rot_z(float(cube.yaw_rad)))}">'
        f"<freejoint name={quoteattr(name)}/>"
        f'<geom name={quoteattr(name)} type="box" size="{_f(s / 2)} {_f(s / 2)} {_f(s / 2)}" '
        f'mass="{_f(scene.cube_mass_kg)}" material="cube_marker_{int(cube.marker_id)}" class="cube"/>'
        "</body>"
    )


def world_mjcf(scene, asset_dir: str) -> str:
    """The MJCF document of the whole simulated world for ``scene``, as a string.

    Args:
        scene: a ``cube_sorter_robot.scene.Scene`` (all poses in base_link [m, rad]).
        asset_dir: an existing directory; the generated marker textures (PNG) are written
            there and the XML names them by absolute path, so it must outlive the
            compilation of the returned XML (not the model: MuJoCo copies the pixels).

    Bodies: the robot (see the module docstring), ``box_<marker_id>`` (static) and one free
    body per cube named ``cube.name`` (its free joint and geom have the same name). The
    camera ``scene_camera`` is fixed at ``scene.camera``. The offscreen buffer is large
    enough for the camera's resolution. The keyframe ``home`` holds the arm at ctu_crs's
    ``q_home``, the gripper open and every cube at its scene pose.

    Raises:
        ValueError: an unknown dictionary or an invalid camera specification.
        OSError: a texture could not be written.
    """
    if not os.path.isdir(asset_dir):
        raise ValueError(f"asset_dir {asset_dir!r} is not a directory")
    _, _, width, height, _ = _camera_spec(scene)
    s = float(scene.cube_size_m)

    assets = [
        '<material name="table" rgba="0.62 0.55 0.45 1" specular="0" shininess="0"/>',
        '<material name="floor" rgba="0.3 0.3 0.32 1"/>',
        '<material name="cage" rgba="0.75 0.75 0.72 1"/>',
        '<material name="box" rgba="0.8 0.65 0.35 1" specular="0" shininess="0"/>',
    ]
    for marker_id in sorted({int(c.marker_id) for c in scene.cubes}):
        face = markers.cube_face_image(scene, marker_id)
        files = _write_cube_texture(asset_dir, f"cube_marker_{marker_id}", face)
        assets.append(f'<texture name="cube_marker_{marker_id}" type="cube" {files}/>')
        assets.append(f'<material name="cube_marker_{marker_id}" texture="cube_marker_{marker_id}" '
                      'specular="0" shininess="0"/>')
    for box in scene.boxes:
        marker_id = int(box.marker_id)
        face = markers.box_marker_image(scene, marker_id)
        files = _write_cube_texture(asset_dir, f"box_marker_{marker_id}", face, blank_sides=True)
        assets.append(f'<texture name="box_marker_{marker_id}" type="cube" {files}/>')
        assets.append(f'<material name="box_marker_{marker_id}" texture="box_marker_{marker_id}" '
                      'specular="0" shininess="0"/>')

    visual = (
        "<visual>"
        f'<global offwidth="{max(width, 640)}" offheight="{max(height, 480)}"/>'
        '<quality shadowsize="0"/>'
        '<headlight ambient="0.45 0.45 0.45" diffuse="0.35 0.35 0.35" specular="0 0 0"/>'
        '<map znear="0.005" zfar="30"/>'
        "</visual>"
    )
    world_default = (
        # Cubes (and the rest of the world) touch everything; stiff, well damped contacts.
        f'<default class="cube"><geom {_WORLD_CONTACT} condim="4" friction="0.8 0.005 0.0001" '
        'solref="0.005 1" solimp="0.95 0.99 0.001"/></default>'
    )
    tx, ty = _TABLE_CENTRE_XY_M
    world_before = (
        '<light name="top" directional="true" pos="0 0 3" dir="0 0 -1" diffuse="0.45 0.45 0.45" '
        'specular="0 0 0" castshadow="false"/>'
        f'<geom name="{TABLE_GEOM_NAME}" type="box" '
        f'pos="{_f(tx)} {_f(ty)} {_f(-_TABLE_HALF_SIZE_M[2])}" '
        f'size="{_v(_TABLE_HALF_SIZE_M)}" material="table" {_WORLD_CONTACT} '
        'solref="0.005 1" solimp="0.95 0.99 0.001"/>'
        f'<geom name="floor" type="plane" pos="0 0 -0.75" size="4 4 0.1" material="floor" '
        f'{_WORLD_CONTACT}/>'
        + _cage_xml()
        + _camera_xml(scene)
    )
    world_after = "".join(_box_xml(scene, box, f"box_marker_{int(box.marker_id)}")
                          for box in scene.boxes)
    world_after += "".join(_cube_xml(scene, cube) for cube in scene.cubes)

    dh = _crs97_dh()
    robot_qpos, ctrl = _home_qpos_ctrl(dh)
    cube_qpos = []
    for cube in scene.cubes:
        z = int(cube.layer) * s + 0.5 * s
        quat = _quat_from_matrix(rot_z(float(cube.yaw_rad)))
        cube_qpos.extend((float(cube.x_m), float(cube.y_m), z, *quat))
    qpos = np.concatenate((robot_qpos, cube_qpos))
    keyframe = _keyframe_xml(qpos, ctrl)
    return _document(
        f"cube_sorter_{scene.name}", _robot_parts(), visual=visual, default=world_default,
        asset="".join(assets), worldbody_before=world_before, worldbody_after=world_after,
        keyframe=keyframe,
    )


def load_world(scene):
    """Compile the world of ``scene``; return ``(mujoco.MjModel, mujoco.MjData)``.

    The data is reset to the ``home`` keyframe (arm at q_home, gripper open, cubes at their
    scene poses) and ``mj_forward`` has been called. Textures are generated into a temporary
    directory that is removed afterwards.
    """
    import mujoco

    with tempfile.TemporaryDirectory(prefix="cube_sorter_mjcf_") as asset_dir:
        model = mujoco.MjModel.from_xml_string(world_mjcf(scene, asset_dir))
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key(HOME_KEYFRAME_NAME).id)
    mujoco.mj_forward(model, data)
    return model, data


def let_resting_bodies_sleep(model) -> None:
    """MuJoCo's sleeping for a world that steps (MujocoSim, scripts/bench_sim.py): a cube at rest
    (under sleep_tolerance, 1 mm/s) stops being simulated until an awake body (the arm, a cube it
    moves) touches it or what it lies on. The cubes' contacts were most of each step
    (scripts/bench_sim.py, 18 cubes: 153 -> 29 us a step). Not for a world that is only posed and
    rendered (a camera's): it never steps, so it gains nothing, and sleep state is not part of qpos
    (MujocoSim.restore resets the data to wake every cube)."""
    import mujoco

    model.opt.enableflags |= int(mujoco.mjtEnableBit.mjENBL_SLEEP)


def load_robot():
    """Compile ``robot_mjcf()``; return ``(mujoco.MjModel, mujoco.MjData)`` at the home key."""
    import mujoco

    model = mujoco.MjModel.from_xml_string(robot_mjcf())
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key(HOME_KEYFRAME_NAME).id)
    mujoco.mj_forward(model, data)
    return model, data


# =========================================================================== run-time access
@dataclass(frozen=True)
class RobotIndex:
    """Addresses of the robot's joints, actuators and sites in a compiled model.

    Attributes: ``arm_qpos`` / ``arm_dof`` (shape (6,) int arrays into qpos / qvel),
    ``arm_position_actuators`` / ``arm_velocity_actuators`` (shape (6,), into ctrl),
    ``gripper_actuator``, ``gripper_tendon``, ``finger_qpos`` (shape (2,)), ``flange_site``,
    ``tcp_site``.
    """

    arm_qpos: np.ndarray
    arm_dof: np.ndarray
    arm_position_actuators: np.ndarray
    arm_velocity_actuators: np.ndarray
    gripper_actuator: int
    gripper_tendon: int
    finger_qpos: np.ndarray
    flange_site: int
    tcp_site: int

    @classmethod
    def from_model(cls, model) -> RobotIndex:
        import mujoco

        def ids(kind, names):
            out = []
            for name in names:
                index = mujoco.mj_name2id(model, kind, name)
                if index < 0:
                    raise ValueError(f"model has no {kind.name} named {name!r}")
                out.append(index)
            return np.array(out, dtype=int)

        joints = ids(mujoco.mjtObj.mjOBJ_JOINT, JOINT_NAMES)
        fingers = ids(mujoco.mjtObj.mjOBJ_JOINT, FINGER_JOINT_NAMES)
        return cls(
            arm_qpos=model.jnt_qposadr[joints].copy(),
            arm_dof=model.jnt_dofadr[joints].copy(),
            arm_position_actuators=ids(mujoco.mjtObj.mjOBJ_ACTUATOR, ARM_POSITION_ACTUATOR_NAMES),
            arm_velocity_actuators=ids(mujoco.mjtObj.mjOBJ_ACTUATOR, ARM_VELOCITY_ACTUATOR_NAMES),
            gripper_actuator=int(ids(mujoco.mjtObj.mjOBJ_ACTUATOR, (GRIPPER_ACTUATOR_NAME,))[0]),
            gripper_tendon=int(ids(mujoco.mjtObj.mjOBJ_TENDON, (GRIPPER_TENDON_NAME,))[0]),
            finger_qpos=model.jnt_qposadr[fingers].copy(),
            flange_site=int(ids(mujoco.mjtObj.mjOBJ_SITE, (FLANGE_SITE_NAME,))[0]),
            tcp_site=int(ids(mujoco.mjtObj.mjOBJ_SITE, (TCP_SITE_NAME,))[0]),
        )

    def arm_q(self, data) -> np.ndarray:
        """Arm joint positions [rad], shape (6,), ctu_crs convention."""
        return data.qpos[self.arm_qpos].copy()

    def arm_dq(self, data) -> np.ndarray:
        """Arm joint rates [rad/s], shape (6,)."""
        return data.qvel[self.arm_dof].copy()

    def gripper_opening(self, data) -> float:
        """Measured distance between the pads [m]."""
        return float(data.ten_length[self.gripper_tendon])

    def set_arm_command(self, data, q_ref_rad: ArrayLike,
                        dq_ref_rad_s: ArrayLike | None = None) -> None:
        """Servo reference: joint angles [rad] and (optionally, default 0) rates [rad/s]."""
        q = _limits.as_joint_vector(q_ref_rad, "q_ref_rad")
        if dq_ref_rad_s is None:
            dq = np.zeros(6)
        else:
            dq = _limits.as_joint_vector(dq_ref_rad_s, "dq_ref_rad_s")
        data.ctrl[self.arm_position_actuators] = q
        data.ctrl[self.arm_velocity_actuators] = dq

    def set_gripper_opening(self, data, opening_m: float) -> None:
        """Commanded opening between the pads [m], clipped to 0 .. GRIPPER_OPENING_MAX_M."""
        if not math.isfinite(opening_m):
            raise ValueError(f"opening_m must be finite, got {opening_m!r}")
        data.ctrl[self.gripper_actuator] = min(max(float(opening_m), 0.0), GRIPPER_OPENING_MAX_M)

    def site_pose(self, data, site: int) -> np.ndarray:
        """Pose of a site in base_link, shape (4, 4) (after mj_kinematics/mj_forward/mj_step)."""
        T = np.eye(4)
        T[:3, :3] = data.site_xmat[site].reshape(3, 3)
        T[:3, 3] = data.site_xpos[site]
        return T

    def flange_pose(self, data) -> np.ndarray:
        """``T_base_flange``, shape (4, 4)."""
        return self.site_pose(data, self.flange_site)

    def tcp_pose(self, data) -> np.ndarray:
        """``T_base_tcp``, shape (4, 4)."""
        return self.site_pose(data, self.tcp_site)
