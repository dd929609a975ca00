"""Kinematics of the CRS A465 arm (CTU's "CRS97"): FK, analytic IK, TCP, Jacobian. No ROS.

Frames (see shared/spec.md): ``base_link`` is the robot base, z up, table top at z = 0.
``flange`` is the frame ``ctu_crs.CRS97().fk(q)`` returns; at q = 0 the arm points straight
up and the flange axes are parallel to base_link's. ``tcp`` is a tool frame fixed to the
flange (``Tool``), by default 0.12 m along the flange z axis. Metres and radians throughout.
Transforms are named ``T_a_b``: the pose of frame b in frame a, a 4x4 homogeneous matrix,
so that ``p_a = T_a_b @ p_b``.

The kinematic parameters are read from ``ctu_crs.CRS97(tty_dev=None)`` when a
``CrsKinematics`` is built (standard Denavit-Hartenberg, link i: Tz(d_i) Rz(q_i + offset_i)
Tx(a_i) Rx(alpha_i)), so the model, the MuJoCo builder and the real arm share one source.

Inverse kinematics is closed form. The A465 is a 6R arm whose last three axes meet in one
point (a spherical wrist): joints 1-3 place that wrist centre (waist: front or back; elbow:
up or down), joints 4-6 set the orientation (wrist flip), giving up to 8 solutions; every one
is then repeated for each 2*pi shift of a joint that stays within that joint's limits (joints
4 and 6 span more than 2*pi). Unlike ``ctu_crs.CRS97.ik`` the result is limit-checked and in a
deterministic order. Singular cases are resolved by taking the free joint from the seed:
- wrist singularity (q5 = 0, axes 4 and 6 aligned): q4 = seed q4, q6 takes the rest;
- shoulder singularity (wrist centre on the joint 1 axis): q1 = seed q1 (and seed q1 + pi);
- stretched elbow (q3 = 0): the two elbow solutions coincide and are returned once.
Poses a hair beyond the workspace boundary (rounding) are solved; anything further gives [].
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike

from cube_sorter_robot import limits as _limits
from cube_sorter_robot.limits import JOINT_COUNT, as_joint_vector
from cube_sorter_robot.transforms import invert_T, rot_y, rot_z, wrap_angle

#: Default distance [m] from the flange to the tool centre point along the flange z axis.
#: A placeholder for the gripper model's real value (fingertip centre).
DEFAULT_TCP_OFFSET_M = 0.12

#: Slack [rad] with which an IK solution may exceed a joint limit (it is then clipped).
IK_LIMIT_TOL_RAD = 1e-9
#: IK solutions closer than this in every joint [rad] are one solution (the one nearer the
#: seed is kept). Near the stretched elbow (q3 = 0) rounding splits one solution into two
#: about 1e-8 rad apart; this merges them.
IK_DUPLICATE_TOL_RAD = 1e-7
#: 1 - |cos(beta)| below this (|beta| or |pi - beta| < 1.4e-7 rad, beta = q3 for the CRS97)
#: is treated as the stretched/folded elbow: the two elbow solutions become one.
ELBOW_STRETCH_TOL = 1e-14
#: |sin q5| below this is treated as the wrist singularity.
WRIST_SINGULARITY_TOL = 1e-9
#: Wrist-centre distance [m] from the joint 1 axis below which joint 1 is undetermined.
SHOULDER_SINGULARITY_TOL_M = 1e-9
#: Tolerance on orthonormality of an input rotation matrix (max abs error of R^T R - I).
ROTATION_TOL = 1e-6

_TWO_PI = 2.0 * math.pi


def _read_only(values: ArrayLike) -> np.ndarray:
    array = np.array(values, dtype=float)
    array.setflags(write=False)
    return array


def _as_pose(T: ArrayLike, name: str) -> np.ndarray:
    """Validate a 4x4 homogeneous rigid transform; return a float copy or raise ValueError."""
    try:
        pose = np.array(T, dtype=float)
    except (TypeError, ValueError) as error:
        raise ValueError(f"{name} must be a 4x4 homogeneous transform, got {T!r}") from error
    if pose.shape != (4, 4):
        raise ValueError(f"{name} must have shape (4, 4), got shape {pose.shape}")
    if not np.all(np.isfinite(pose)):
        raise ValueError(f"{name} must be finite (no NaN or inf), got\n{pose}")
    if np.max(np.abs(pose[3] - (0.0, 0.0, 0.0, 1.0))) > ROTATION_TOL:
        raise ValueError(f"{name} must have last row [0, 0, 0, 1], got {pose[3].tolist()}")
    rotation = pose[:3, :3]
    orthonormality_error = np.max(np.abs(rotation.T @ rotation - np.eye(3)))
    if orthonormality_error > ROTATION_TOL or np.linalg.det(rotation) < 0.0:
        raise ValueError(
            f"{name}[:3, :3] must be a rotation matrix (orthonormal, det +1); "
            f"max |R^T R - I| = {orthonormality_error:.3g}"
        )
    return pose


def _dh_transform(d_m: float, theta_rad: float, a_m: float, alpha_rad: float) -> np.ndarray:
    """T = Tz(d) Rz(theta) Tx(a) Rx(alpha), the standard DH link transform."""
    ct, st = math.cos(theta_rad), math.sin(theta_rad)
    ca, sa = math.cos(alpha_rad), math.sin(alpha_rad)
    return np.array(
        (
            (ct, -st * ca, st * sa, a_m * ct),
            (st, ct * ca, -ct * sa, a_m * st),
            (0.0, sa, ca, d_m),
            (0.0, 0.0, 0.0, 1.0),
        )
    )


def _unit_sign(value: float, what: str) -> float:
    """+1 or -1 for a value that must be +-1 (a sine or cosine of a multiple of pi/2)."""
    if abs(abs(value) - 1.0) > 1e-9:
        raise ValueError(f"{what} must be +-1 for the closed-form IK, got {value!r}")
    return 1.0 if value > 0.0 else -1.0


def _require_zero(value: float, what: str) -> None:
    if abs(value) > 1e-12:
        raise ValueError(f"{what} must be 0 for the closed-form IK, got {value!r}")


@dataclass(frozen=True, eq=False)
class DhParameters:
    """Standard DH parameters of a 6R arm; link i: Tz(d_i) Rz(q_i + offset_i) Tx(a_i) Rx(alpha_i).

    Attributes (read-only arrays, shape (6,)): ``d_m`` [m], ``a_m`` [m], ``alpha_rad`` [rad],
    ``offset_rad`` [rad] (added to the joint position to give the DH angle theta).
    """

    d_m: np.ndarray
    a_m: np.ndarray
    alpha_rad: np.ndarray
    offset_rad: np.ndarray

    def __post_init__(self) -> None:
        for name in ("d_m", "a_m", "alpha_rad", "offset_rad"):
            object.__setattr__(self, name, _read_only(as_joint_vector(getattr(self, name), name)))

    @classmethod
    def from_ctu_crs(cls) -> DhParameters:
        """The DH parameters of ``ctu_crs.CRS97(tty_dev=None)`` (no serial line is opened)."""
        from ctu_crs import CRS97

        robot = CRS97(tty_dev=None)
        return cls(
            d_m=robot.dh_d, a_m=robot.dh_a, alpha_rad=robot.dh_alpha, offset_rad=robot.dh_offset
        )


@dataclass(frozen=True, eq=False)
class Tool:
    """A tool rigidly fixed to the flange.

    Attributes:
        T_flange_tcp: read-only array, shape (4, 4), the tool centre point in the flange frame.
    """

    T_flange_tcp: np.ndarray = field(
        default_factory=lambda: Tool.from_offset(DEFAULT_TCP_OFFSET_M).T_flange_tcp
    )

    def __post_init__(self) -> None:
        pose = _read_only(_as_pose(self.T_flange_tcp, "T_flange_tcp"))
        object.__setattr__(self, "T_flange_tcp", pose)
        object.__setattr__(self, "_T_tcp_flange", _read_only(invert_T(pose)))

    @classmethod
    def from_offset(cls, tcp_offset_m: float) -> Tool:
        """A tool whose TCP is ``tcp_offset_m`` [m] along the flange z axis, axes parallel."""
        if not math.isfinite(tcp_offset_m):
            raise ValueError(f"tcp_offset_m must be finite, got {tcp_offset_m!r}")
        T_flange_tcp = np.eye(4)
        T_flange_tcp[2, 3] = tcp_offset_m
        return cls(T_flange_tcp)

    @property
    def T_tcp_flange(self) -> np.ndarray:
        """The flange in the TCP frame, shape (4, 4): the inverse of ``T_flange_tcp``."""
        return self._T_tcp_flange  # type: ignore[attr-defined]


def grasp_pose_down(x_m: float, y_m: float, z_m: float, yaw_rad: float) -> np.ndarray:
    """A TCP pose in base_link with the tool pointing straight down.

    The TCP origin is at (x_m, y_m, z_m) [m]; its z axis is -z of base_link; its x axis is
    horizontal at angle ``yaw_rad`` [rad] from base x, measured about base z (the finger
    yaw); y = z cross x. Which TCP axis the fingers close along is the gripper model's
    convention. Returns ``T_base_tcp``, shape (4, 4).

    Raises:
        ValueError: a non-finite argument.
    """
    values = (x_m, y_m, z_m, yaw_rad)
    try:
        finite = all(math.isfinite(float(v)) for v in values)
    except (TypeError, ValueError):
        finite = False
    if not finite:
        raise ValueError(f"grasp_pose_down needs finite x_m, y_m, z_m, yaw_rad, got {values}")
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    T_base_tcp = np.eye(4)
    T_base_tcp[:3, 0] = (c, s, 0.0)
    T_base_tcp[:3, 1] = (s, -c, 0.0)
    T_base_tcp[:3, 2] = (0.0, 0.0, -1.0)
    T_base_tcp[:3, 3] = (x_m, y_m, z_m)
    return T_base_tcp


class CrsKinematics:
    """Forward and inverse kinematics of the CRS A465 / CRS97, with a tool.

    Joint vectors ``q`` are array-like, shape (6,), [rad], in ctu_crs's joint order and zero.
    Every method raises ``ValueError`` on malformed input (wrong shape, NaN, a matrix that
    is not a rigid transform) and never on an unreachable pose.

    Args:
        tool: the tool on the flange; default ``Tool()``, 0.12 m along flange z.
        dh: DH parameters; default read from ctu_crs's CRS97.
        q_min_rad, q_max_rad: joint limits [rad], shape (6,); default ctu_crs's CRS97 limits.
        q_default_seed_rad: configuration [rad] IK sorts by when no seed is given; default
            ctu_crs's ``q_home`` (0, 0, -45, 0, -45, 0 deg).
    """

    def __init__(
        self,
        tool: Tool | None = None,
        dh: DhParameters | None = None,
        q_min_rad: ArrayLike | None = None,
        q_max_rad: ArrayLike | None = None,
        q_default_seed_rad: ArrayLike | None = None,
    ) -> None:
        self._tool = Tool() if tool is None else tool
        if not isinstance(self._tool, Tool):
            raise ValueError(f"tool must be a Tool, got {type(tool).__name__}")
        self._dh = DhParameters.from_ctu_crs() if dh is None else dh
        lower = _limits.q_min_rad if q_min_rad is None else q_min_rad
        upper = _limits.q_max_rad if q_max_rad is None else q_max_rad
        self._q_min = _read_only(as_joint_vector(lower, "q_min_rad"))
        self._q_max = _read_only(as_joint_vector(upper, "q_max_rad"))
        if np.any(self._q_min > self._q_max):
            raise ValueError(
                f"q_min_rad must not exceed q_max_rad: {self._q_min.tolist()} > "
                f"{self._q_max.tolist()}"
            )
        if q_default_seed_rad is None:
            q_default_seed_rad = np.deg2rad((0.0, 0.0, -45.0, 0.0, -45.0, 0.0))
        self._q_default_seed = _read_only(
            as_joint_vector(q_default_seed_rad, "q_default_seed_rad")
        )
        self._check_structure()
        #: cos and sin of the DH alphas, shape (6,) (the constant entries of the link transforms)
        self._cos_alpha = _read_only([math.cos(alpha) for alpha in self._dh.alpha_rad])
        self._sin_alpha = _read_only([math.sin(alpha) for alpha in self._dh.alpha_rad])

    # ----------------------------------------------------------------- parameters
    def _check_structure(self) -> None:
        """Check that the DH table has the layout the closed-form IK is derived for."""
        d, a, alpha = self._dh.d_m, self._dh.a_m, self._dh.alpha_rad
        for index in (0, 2, 3, 4, 5):
            _require_zero(a[index], f"dh a[{index}]")
        for index in (1, 2, 4):
            _require_zero(d[index], f"dh d[{index}]")
        _require_zero(math.cos(alpha[0]), "cos(dh alpha[0])")
        _require_zero(math.sin(alpha[1]), "sin(dh alpha[1])")
        _require_zero(math.cos(alpha[2]), "cos(dh alpha[2])")
        _require_zero(math.cos(alpha[3]), "cos(dh alpha[3])")
        _require_zero(math.sin(alpha[3] + alpha[4]), "sin(dh alpha[3] + dh alpha[4])")
        _require_zero(math.sin(alpha[5]), "sin(dh alpha[5])")
        _unit_sign(math.cos(alpha[1]), "cos(dh alpha[1])")
        if math.cos(alpha[1]) < 0.0 or math.cos(alpha[3] + alpha[4]) < 0.0 or math.cos(
            alpha[5]
        ) < 0.0:
            raise ValueError("dh alpha[1], alpha[3] + alpha[4] and alpha[5] must be 0 mod 2*pi")
        if a[1] <= 0.0 or d[3] <= 0.0:
            raise ValueError(f"dh a[1] and d[3] must be positive, got {a[1]!r}, {d[3]!r}")
        # Signs that enter the closed form (each +-1):
        # y1 = sin(alpha1) * z0: the arm plane's "up" axis.
        self._sign_up = _unit_sign(math.sin(alpha[0]), "sin(dh alpha[0])")
        # wrist centre in frame 2 = d4 * sign_forearm * (-sin th3, cos th3, 0).
        self._sign_forearm = _unit_sign(-math.sin(alpha[2]), "sin(dh alpha[2])")
        # R_3_6 = Rz(th4) Ry(sign_wrist * th5) Rz(th6).
        self._sign_wrist = _unit_sign(-math.sin(alpha[3]), "sin(dh alpha[3])")

    @property
    def dh(self) -> DhParameters:
        """The DH parameters in use."""
        return self._dh

    @property
    def dh_d_m(self) -> np.ndarray:
        """DH d [m], shape (6,) (ctu_crs ``dh_d``)."""
        return self._dh.d_m

    @property
    def dh_a_m(self) -> np.ndarray:
        """DH a [m], shape (6,) (ctu_crs ``dh_a``)."""
        return self._dh.a_m

    @property
    def dh_alpha_rad(self) -> np.ndarray:
        """DH alpha [rad], shape (6,) (ctu_crs ``dh_alpha``)."""
        return self._dh.alpha_rad

    @property
    def dh_offset_rad(self) -> np.ndarray:
        """DH theta offset [rad], shape (6,): theta_i = q_i + offset_i (ctu_crs ``dh_offset``)."""
        return self._dh.offset_rad

    @property
    def q_min(self) -> np.ndarray:
        """Lower joint limits [rad], shape (6,)."""
        return self._q_min

    @property
    def q_max(self) -> np.ndarray:
        """Upper joint limits [rad], shape (6,)."""
        return self._q_max

    @property
    def q_default_seed(self) -> np.ndarray:
        """The seed [rad] IK sorts by when none is given."""
        return self._q_default_seed

    @property
    def joint_velocity_limits_rad_s(self) -> np.ndarray:
        """Velocity limits [rad/s], shape (6,) (see ``limits``)."""
        return _limits.joint_velocity_limits_rad_s

    @property
    def joint_acceleration_limits_rad_s2(self) -> np.ndarray:
        """Acceleration limits [rad/s^2], shape (6,) (see ``limits``)."""
        return _limits.joint_acceleration_limits_rad_s2

    @property
    def tool(self) -> Tool:
        """The tool on the flange."""
        return self._tool

    def within_limits(self, q: ArrayLike, tol_rad: float = 0.0) -> bool:
        """Whether ``q`` [rad] lies within this arm's limits, widened by ``tol_rad`` [rad]."""
        return _limits.within_limits(q, tol_rad, self._q_min, self._q_max)

    # ----------------------------------------------------------------- forward kinematics
    def _link_transforms(self, q: np.ndarray) -> list[np.ndarray]:
        dh = self._dh
        return [
            _dh_transform(dh.d_m[i], q[i] + dh.offset_rad[i], dh.a_m[i], dh.alpha_rad[i])
            for i in range(JOINT_COUNT)
        ]

    def fk(self, q: ArrayLike) -> np.ndarray:
        """``T_base_flange``, shape (4, 4): the flange in base_link for joints ``q`` [rad].

        Equal to ``ctu_crs.CRS97().fk(q)``.
        """
        q_rad = as_joint_vector(q, "q")
        T = np.eye(4)
        for link in self._link_transforms(q_rad):
            T = T @ link
        return T

    def fk_all(self, q: ArrayLike) -> np.ndarray:
        """Every DH frame in base_link, shape (7, 4, 4).

        Index 0 is base_link itself (identity); index i (1..6) is the frame fixed to link i,
        after joint i; index 6 is the flange. Joint i rotates about the z axis of frame i-1,
        which passes through frame i-1's origin.
        """
        return self.fk_all_batch(as_joint_vector(q, "q")[None])[0]

    def fk_all_batch(self, qs: ArrayLike) -> np.ndarray:
        """``fk_all`` of many configurations at once (vectorised; the same numbers).

        Args:
            qs: array-like, shape (S, 6), one joint vector [rad] per row; S may be 0.

        Returns:
            Every DH frame of every row in base_link, shape (S, 7, 4, 4): ``[s, i]`` is
            ``fk_all(qs[s])[i]`` (index 0 base_link, 6 the flange).

        Raises:
            ValueError: not numeric, not of shape (S, 6), NaN or infinite entries.
        """
        try:
            q_rad = np.array(qs, dtype=float)
        except (TypeError, ValueError) as error:
            raise ValueError(f"qs must be rows of 6 joint positions [rad], got {qs!r}") from error
        if q_rad.ndim != 2 or q_rad.shape[1] != JOINT_COUNT:
            raise ValueError(f"qs must have shape (S, {JOINT_COUNT}), got shape {q_rad.shape}")
        if not np.all(np.isfinite(q_rad)):
            raise ValueError("qs must be finite (no NaN or inf)")
        dh = self._dh
        count = q_rad.shape[0]
        # The link transforms of _dh_transform, every row and joint at once: (S, 6, 4, 4).
        theta = q_rad + dh.offset_rad
        ct, st = np.cos(theta), np.sin(theta)
        ca, sa = self._cos_alpha, self._sin_alpha
        links = np.zeros((count, JOINT_COUNT, 4, 4))
        links[..., 0, 0], links[..., 0, 1], links[..., 0, 2] = ct, -st * ca, st * sa
        links[..., 1, 0], links[..., 1, 1], links[..., 1, 2] = st, ct * ca, -ct * sa
        links[..., 0, 3], links[..., 1, 3] = dh.a_m * ct, dh.a_m * st
        links[..., 2, 1], links[..., 2, 2], links[..., 2, 3] = sa, ca, dh.d_m
        links[..., 3, 3] = 1.0
        frames = np.empty((count, JOINT_COUNT + 1, 4, 4))
        frames[:, 0] = np.eye(4)
        for i in range(JOINT_COUNT):
            frames[:, i + 1] = frames[:, i] @ links[:, i]
        return frames

    def fk_tcp(self, q: ArrayLike) -> np.ndarray:
        """``T_base_tcp``, shape (4, 4): the tool centre point in base_link for ``q`` [rad]."""
        return self.fk(q) @ self._tool.T_flange_tcp

    # ----------------------------------------------------------------- Jacobian
    def jacobian(self, q: ArrayLike, at: Literal["flange", "tcp"] = "flange") -> np.ndarray:
        """Geometric Jacobian, shape (6, 6), in base_link axes.

        Rows 0-2 map joint rates [rad/s] to the linear velocity [m/s] of the origin of the
        flange (``at="flange"``) or of the TCP (``at="tcp"``); rows 3-5 to the angular
        velocity [rad/s] of the flange (the same for the TCP). Column i belongs to joint i+1.
        """
        if at not in ("flange", "tcp"):
            raise ValueError(f"at must be 'flange' or 'tcp', got {at!r}")
        frames = self.fk_all(q)
        T_end = frames[-1] if at == "flange" else frames[-1] @ self._tool.T_flange_tcp
        # Joint i+1 turns about the z axis of frame i, through frame i's origin.
        axes = frames[:JOINT_COUNT, :3, 2]
        lever_arms_m = T_end[:3, 3] - frames[:JOINT_COUNT, :3, 3]
        J = np.empty((6, JOINT_COUNT))
        J[:3] = np.cross(axes, lever_arms_m).T
        J[3:] = axes.T
        return J

    # ----------------------------------------------------------------- inverse kinematics
    def ik(
        self,
        T_base_flange: ArrayLike,
        seed_q: ArrayLike | None = None,
        joint_weights: ArrayLike | None = None,
    ) -> list[np.ndarray]:
        """Every joint configuration within limits that puts the flange at ``T_base_flange``.

        Args:
            T_base_flange: array-like, shape (4, 4), the flange pose in base_link [m].
            seed_q: array-like, shape (6,) [rad], the configuration to sort by (e.g. the
                current one); default ``q_default_seed``. It also fixes the free joint at
                a singularity (see the module docstring).
            joint_weights: array-like, shape (6,), non-negative; default all ones.

        Returns:
            A list of arrays of shape (6,) [rad], each within ``q_min``/``q_max``, without
            duplicates (closer than ``IK_DUPLICATE_TOL_RAD`` in every joint), sorted by the
            weighted Euclidean joint distance sqrt(sum_i w_i (q_i - seed_i)^2) to the seed,
            ties broken by comparing the joint vectors lexicographically. Shifts of a joint
            by 2*pi that stay within its limits are separate solutions. An unreachable pose
            gives an empty list.

        Raises:
            ValueError: a malformed pose, seed or weight vector (wrong shape, NaN, not rigid).
        """
        T = _as_pose(T_base_flange, "T_base_flange")
        seed = self._q_default_seed if seed_q is None else as_joint_vector(seed_q, "seed_q")
        if joint_weights is None:
            weights = np.ones(JOINT_COUNT)
        else:
            weights = as_joint_vector(joint_weights, "joint_weights")
            if np.any(weights < 0.0):
                raise ValueError(f"joint_weights must be >= 0, got {weights.tolist()}")

        candidates: list[np.ndarray] = []
        for q_base in self._ik_branches(T, seed):
            candidates.extend(self._limit_shifts(q_base))

        def sort_key(q: np.ndarray) -> tuple[float, ...]:
            distance = float(np.sqrt(np.sum(weights * (q - seed) ** 2)))
            return (distance, *q.tolist())

        # Sorted first, so that of two near-identical solutions the one nearer the seed stays.
        candidates.sort(key=sort_key)
        unique: list[np.ndarray] = []
        for q in candidates:
            if not any(np.max(np.abs(q - kept)) < IK_DUPLICATE_TOL_RAD for kept in unique):
                unique.append(q)
        return unique

    def ik_tcp(
        self,
        T_base_tcp: ArrayLike,
        seed_q: ArrayLike | None = None,
        joint_weights: ArrayLike | None = None,
    ) -> list[np.ndarray]:
        """Like ``ik``, for a TCP pose ``T_base_tcp`` (shape (4, 4), base_link) of the tool."""
        T = _as_pose(T_base_tcp, "T_base_tcp")
        return self.ik(T @ self._tool.T_tcp_flange, seed_q, joint_weights)

    def ik_tcp_branches(self, T_base_tcp: ArrayLike, seed_q: ArrayLike | None = None) -> np.ndarray:
        """The closed-form IK branches of a TCP pose, shape (B, 6) [rad], B <= 8, each joint
        wrapped to [-pi, pi), joint limits NOT applied (``nearest_solution`` applies them).
        ``seed_q`` fixes the free joint at a singularity, as in ``ik``."""
        T = _as_pose(T_base_tcp, "T_base_tcp") @ self._tool.T_tcp_flange
        seed = self._q_default_seed if seed_q is None else as_joint_vector(seed_q, "seed_q")
        branches = self._ik_branches(T, seed)
        return np.array(branches, dtype=float).reshape(-1, JOINT_COUNT)

    def nearest_solution(self, branches: np.ndarray, q_ref: ArrayLike) -> np.ndarray | None:
        """Of every solution ``ik`` would list for these ``branches`` (each branch shifted by
        2*pi per joint within limits), the one nearest ``q_ref`` (Euclidean; ties to the
        lexicographically smaller), or None when no branch fits the limits. The same choice
        as the nearest entry of ``ik(...)``, without listing them all: per joint the best
        shift is the unconstrained nearest one clipped into the shifts that fit the limits."""
        q_ref = np.asarray(q_ref, dtype=float)
        if branches.shape[0] == 0:
            return None
        lower = self._q_min - IK_LIMIT_TOL_RAD
        upper = self._q_max + IK_LIMIT_TOL_RAD
        k_low = np.ceil((lower - branches) / _TWO_PI)
        k_high = np.floor((upper - branches) / _TWO_PI)
        fits = np.all(k_low <= k_high, axis=1)
        if not np.any(fits):
            return None
        k = np.clip(np.rint((q_ref - branches) / _TWO_PI), k_low, k_high)
        candidates = np.clip(branches + _TWO_PI * k, self._q_min, self._q_max)[fits]
        distances = np.sum((candidates - q_ref) ** 2, axis=1)
        nearest = np.flatnonzero(distances == distances.min())
        if nearest.size > 1:
            return min((candidates[i] for i in nearest), key=tuple)
        return candidates[int(nearest[0])]

    def ik_tcp_branches_batch(self, T_base_tcp: ArrayLike) -> np.ndarray:
        """``ik_tcp_branches`` of many TCP poses at once (vectorised; the same numbers to
        rounding), shape (N, 8, 6) [rad]: ``[n, b]`` is branch ``b`` of pose ``n`` in
        ``_ik_branches``' order (waist front/back, elbow, wrist flip), NaN where pose ``n`` has
        fewer branches (out of reach: all NaN). Poses at a shoulder or wrist singularity are
        solved one by one (``ik_tcp_branches`` with the default seed; their branches first,
        the rest NaN). Joint limits are NOT applied.

        Raises:
            ValueError: not of shape (N, 4, 4), not finite, or not rigid transforms.
        """
        try:
            T = np.array(T_base_tcp, dtype=float)
        except (TypeError, ValueError) as error:
            raise ValueError(f"T_base_tcp must be 4x4 transforms, got {T_base_tcp!r}") from error
        if T.ndim != 3 or T.shape[1:] != (4, 4):
            raise ValueError(f"T_base_tcp must have shape (N, 4, 4), got shape {T.shape}")
        if not np.all(np.isfinite(T)):
            raise ValueError("T_base_tcp must be finite (no NaN or inf)")
        count = T.shape[0]
        out = np.full((count, 8, JOINT_COUNT), np.nan)
        if count == 0:
            return out
        rotation_in = T[:, :3, :3]
        error = np.max(np.abs(np.einsum("nki,nkj->nij", rotation_in, rotation_in) - np.eye(3)),
                       axis=(1, 2))
        if (np.any(error > ROTATION_TOL) or np.any(np.linalg.det(rotation_in) < 0.0)
                or np.any(np.abs(T[:, 3] - (0.0, 0.0, 0.0, 1.0)) > ROTATION_TOL)):
            raise ValueError("T_base_tcp must be rigid transforms (rotation orthonormal with det "
                             "+1, last row [0, 0, 0, 1])")
        poses = T
        T = T @ self._tool.T_tcp_flange
        dh = self._dh
        d1, a2, d4, d6 = dh.d_m[0], dh.a_m[1], dh.d_m[3], dh.d_m[5]
        offset = dh.offset_rad
        R = T[:, :3, :3]
        wrist = T[:, :3, 3] - d6 * R[:, :, 2]
        horizontal = np.hypot(wrist[:, 0], wrist[:, 1])
        v = self._sign_up * (wrist[:, 2] - d1)
        theta1_front = np.arctan2(wrist[:, 1], wrist[:, 0])
        cos_beta = (horizontal**2 + v**2 - a2**2 - d4**2) / (2.0 * a2 * d4)
        reach = np.abs(cos_beta) <= 1.0 + 1e-10
        cos_beta = np.where(np.abs(cos_beta) > 1.0 - ELBOW_STRETCH_TOL,
                            np.copysign(1.0, cos_beta), cos_beta)
        beta_magnitude = np.arccos(np.clip(cos_beta, -1.0, 1.0))
        # the four arm branches, in _ik_branches' order: (front, +beta), (front, -beta), (back, ...)
        theta1 = np.stack([theta1_front, theta1_front,
                           theta1_front + math.pi, theta1_front + math.pi], axis=1)
        u = np.stack([horizontal, horizontal, -horizontal, -horizontal], axis=1)
        beta = np.stack([beta_magnitude, -beta_magnitude, beta_magnitude, -beta_magnitude], axis=1)
        theta2 = np.arctan2(v[:, None], u) - np.arctan2(d4 * np.sin(beta), a2 + d4 * np.cos(beta))
        theta3 = beta - self._sign_forearm * math.pi / 2.0
        q_arm = np.stack([theta1 - offset[0], theta2 - offset[1], theta3 - offset[2]], axis=2)
        # R_base_3 of the DH links 1-3: Rz(theta) Rx(alpha) each
        R_base_3 = None
        for i in range(3):
            th = q_arm[:, :, i] + offset[i]
            ct, st = np.cos(th), np.sin(th)
            ca, sa = self._cos_alpha[i], self._sin_alpha[i]
            link = np.zeros(th.shape + (3, 3))
            link[..., 0, 0], link[..., 0, 1], link[..., 0, 2] = ct, -st * ca, st * sa
            link[..., 1, 0], link[..., 1, 1], link[..., 1, 2] = st, ct * ca, -ct * sa
            link[..., 2, 1], link[..., 2, 2] = sa, ca
            R_base_3 = link if R_base_3 is None else R_base_3 @ link
        R_3_6 = np.swapaxes(R_base_3, -1, -2) @ R[:, None]                     # (N, 4, 3, 3)
        sin_b_magnitude = np.hypot(R_3_6[..., 0, 2], R_3_6[..., 1, 2])         # (N, 4)
        solutions = np.empty((count, 4, 2, JOINT_COUNT))
        for w, sign in enumerate((1.0, -1.0)):
            b = np.arctan2(sign * sin_b_magnitude, R_3_6[..., 2, 2])
            theta4 = np.arctan2(sign * R_3_6[..., 1, 2], sign * R_3_6[..., 0, 2])
            c4, s4, cb, sb = np.cos(theta4), np.sin(theta4), np.cos(b), np.sin(b)
            rest_00 = c4 * cb * R_3_6[..., 0, 0] + s4 * cb * R_3_6[..., 1, 0] - sb * R_3_6[..., 2, 0]
            rest_10 = -s4 * R_3_6[..., 0, 0] + c4 * R_3_6[..., 1, 0]
            theta6 = np.arctan2(rest_10, rest_00)
            solutions[:, :, w, :3] = q_arm
            solutions[:, :, w, 3] = theta4 - offset[3]
            solutions[:, :, w, 4] = self._sign_wrist * b - offset[4]
            solutions[:, :, w, 5] = theta6 - offset[5]
        solutions = (solutions + math.pi) % _TWO_PI - math.pi
        out[reach] = solutions.reshape(count, 8, JOINT_COUNT)[reach]
        singular = reach & ((horizontal < SHOULDER_SINGULARITY_TOL_M)
                            | np.any(sin_b_magnitude < WRIST_SINGULARITY_TOL, axis=1))
        for n in np.flatnonzero(singular):
            out[n] = np.nan
            branches = self.ik_tcp_branches(poses[n])
            out[n, : branches.shape[0]] = branches
        return out

    def reachable_tcp(self, T_base_tcp: ArrayLike) -> bool:
        """Whether ``ik_tcp(T_base_tcp)`` has a solution (a branch fits the joint limits),
        without listing the solutions."""
        return self.nearest_solution(self.ik_tcp_branches(T_base_tcp), self._q_default_seed) \
            is not None

    def shift_bounds(self, branches: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """For branches (M, B, 6) [rad] (NaN rows: missing): the least and the largest number
        of 2*pi shifts per joint that stay within the limits (+- IK_LIMIT_TOL_RAD), both
        (M, B, 6), and whether every joint has one, (M, B) (False for missing branches):
        what ``nearest_solutions`` needs of the branches alone, to compute once per path."""
        with np.errstate(invalid="ignore"):
            k_low = np.ceil((self._q_min - IK_LIMIT_TOL_RAD - branches) / _TWO_PI)
            k_high = np.floor((self._q_max + IK_LIMIT_TOL_RAD - branches) / _TWO_PI)
            fits = np.all(k_low <= k_high, axis=2)
        return k_low, k_high, fits

    def nearest_solutions(self, branches: np.ndarray, q_ref: np.ndarray, bounds=None
                          ) -> tuple[np.ndarray, np.ndarray]:
        """``nearest_solution`` row by row, vectorised: ``branches`` (M, B, 6) [rad] with NaN
        rows for missing branches (as ``ik_tcp_branches_batch`` gives), ``q_ref`` (M, 6);
        ``bounds``: ``shift_bounds(branches)`` when already known.

        Returns ``(q, index)``: the nearest solution of each row, shape (M, 6) (NaN where no
        branch fits the limits), and the branch it comes from, shape (M,) (-1 there). Rows
        where two different solutions are equally near are decided as ``nearest_solution``
        does (lexicographically smaller), one by one."""
        q_ref = np.asarray(q_ref, dtype=float)
        k_low, k_high, fits = self.shift_bounds(branches) if bounds is None else bounds
        with np.errstate(invalid="ignore"):
            k = np.minimum(np.maximum(np.rint((q_ref[:, None, :] - branches) / _TWO_PI), k_low),
                           k_high)
            candidates = np.minimum(np.maximum(branches + _TWO_PI * k, self._q_min), self._q_max)
            offsets = candidates - q_ref[:, None, :]
            distances = np.where(fits, np.sum(offsets * offsets, axis=2), np.inf)
        index = np.argmin(distances, axis=1)
        rows = np.arange(branches.shape[0])
        best = distances[rows, index]
        q = candidates[rows, index]
        found = np.isfinite(best)
        q[~found] = np.nan
        index = np.where(found, index, -1)
        ties = np.flatnonzero(found & (np.count_nonzero(distances == best[:, None], axis=1) > 1))
        for m in ties:
            equal = np.flatnonzero(distances[m] == best[m])
            pick = min(equal, key=lambda b: tuple(candidates[m, b]))
            q[m], index[m] = candidates[m, pick], pick
        return q, index

    def ik_down(
        self,
        x_m: float,
        y_m: float,
        z_m: float,
        yaw_rad: float,
        seed_q: ArrayLike | None = None,
    ) -> list[np.ndarray]:
        """``ik_tcp`` of ``grasp_pose_down(x_m, y_m, z_m, yaw_rad)``: TCP there, tool down."""
        return self.ik_tcp(grasp_pose_down(x_m, y_m, z_m, yaw_rad), seed_q)

    def reachable_down(self, x_m: float, y_m: float, z_m: float, yaw_rad: float) -> bool:
        """Whether the TCP can be at (x_m, y_m, z_m) [m, base_link] pointing straight down
        with finger yaw ``yaw_rad`` [rad] (see ``grasp_pose_down``) within joint limits.
        Collisions are not checked."""
        return len(self.ik_down(x_m, y_m, z_m, yaw_rad)) > 0

    def _ik_branches(self, T: np.ndarray, seed: np.ndarray) -> list[np.ndarray]:
        """The up-to-8 closed-form solutions, each joint wrapped to [-pi, pi), no limits."""
        dh = self._dh
        d1, a2, d4, d6 = dh.d_m[0], dh.a_m[1], dh.d_m[3], dh.d_m[5]
        offset = dh.offset_rad
        rotation = T[:3, :3]
        # The wrist centre: flange origin minus d6 along the flange z axis (a6 = 0, alpha6 = 0).
        wrist = T[:3, 3] - d6 * rotation[:, 2]
        horizontal_m = math.hypot(wrist[0], wrist[1])
        # In the arm plane: u along x1 (horizontal, towards azimuth theta1), v along y1.
        v = self._sign_up * (wrist[2] - d1)
        if horizontal_m < SHOULDER_SINGULARITY_TOL_M:
            theta1_front = seed[0] + offset[0]
        else:
            theta1_front = math.atan2(wrist[1], wrist[0])
        # Elbow: |(u, v)| = |a2 e(th2) + d4 e(th2 + beta)|, beta = th3 + sign_forearm * pi/2.
        cos_beta = (horizontal_m**2 + v**2 - a2**2 - d4**2) / (2.0 * a2 * d4)
        if abs(cos_beta) > 1.0 + 1e-10:
            return []
        if abs(cos_beta) > 1.0 - ELBOW_STRETCH_TOL:
            # Stretched (or folded) elbow: beta is ill-conditioned there (rounding alone gives
            # |beta| ~ 1e-8), so take it exactly; the position changes by < 1e-15 m.
            cos_beta = math.copysign(1.0, cos_beta)
        beta_magnitude = math.acos(cos_beta)

        solutions: list[np.ndarray] = []
        for theta1, u in ((theta1_front, horizontal_m), (theta1_front + math.pi, -horizontal_m)):
            for beta in (beta_magnitude, -beta_magnitude):
                theta2 = math.atan2(v, u) - math.atan2(
                    d4 * math.sin(beta), a2 + d4 * math.cos(beta)
                )
                theta3 = beta - self._sign_forearm * math.pi / 2.0
                q_arm = (theta1 - offset[0], theta2 - offset[1], theta3 - offset[2])
                T_base_3 = np.eye(4)
                for i, q_i in enumerate(q_arm):
                    T_base_3 = T_base_3 @ _dh_transform(
                        dh.d_m[i], q_i + offset[i], dh.a_m[i], dh.alpha_rad[i]
                    )
                for q_wrist in self._wrist_solutions(T_base_3[:3, :3].T @ rotation, seed):
                    q = np.array((*q_arm, *q_wrist))
                    solutions.append(np.array([wrap_angle(angle) for angle in q]))
        return solutions

    def _wrist_solutions(
        self, R_3_6: np.ndarray, seed: np.ndarray
    ) -> list[tuple[float, float, float]]:
        """Joints 4-6 for R_3_6 = Rz(th4) Ry(sign_wrist * th5) Rz(th6): two, or one if singular."""
        offset = self._dh.offset_rad
        sin_b_magnitude = math.hypot(R_3_6[0, 2], R_3_6[1, 2])
        if sin_b_magnitude < WRIST_SINGULARITY_TOL:
            # Axes 4 and 6 aligned: only theta4 + theta6 (or theta4 - theta6) is determined.
            cases = [(0.0 if R_3_6[2, 2] > 0.0 else math.pi, seed[3] + offset[3])]
        else:
            cases = []
            for sign in (1.0, -1.0):
                b = math.atan2(sign * sin_b_magnitude, R_3_6[2, 2])
                theta4 = math.atan2(sign * R_3_6[1, 2], sign * R_3_6[0, 2])
                cases.append((b, theta4))
        result = []
        for b, theta4 in cases:
            # theta6 from what is left, so that the product is exact even near the singularity.
            rest = (rot_z(theta4) @ rot_y(b)).T @ R_3_6
            theta6 = math.atan2(rest[1, 0], rest[0, 0])
            theta5 = self._sign_wrist * b
            result.append((theta4 - offset[3], theta5 - offset[4], theta6 - offset[5]))
        return result

    def _limit_shifts(self, q_base: np.ndarray) -> list[np.ndarray]:
        """Every q_base + 2*pi*k (per joint) within limits (+- IK_LIMIT_TOL_RAD), clipped."""
        per_joint: list[list[float]] = []
        for i, angle in enumerate(q_base):
            lower = self._q_min[i] - IK_LIMIT_TOL_RAD
            upper = self._q_max[i] + IK_LIMIT_TOL_RAD
            k_low = math.ceil((lower - angle) / _TWO_PI)
            k_high = math.floor((upper - angle) / _TWO_PI)
            values = [
                min(self._q_max[i], max(self._q_min[i], angle + _TWO_PI * k))
                for k in range(k_low, k_high + 1)
            ]
            if not values:
                return []
            per_joint.append(values)
        return [np.array(combination) for combination in itertools.product(*per_joint)]
