"""Tests of cube_sorter_robot.kinematics and .limits against ctu_crs (no ROS needed)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from ctu_crs import CRS97

from cube_sorter_robot import limits
from cube_sorter_robot.kinematics import (
    CrsKinematics,
    DhParameters,
    Tool,
    grasp_pose_down,
)

N_RANDOM = 1000
POSE_TOL = 1e-6


@pytest.fixture(scope="module")
def crs97() -> CRS97:
    return CRS97(tty_dev=None)


@pytest.fixture(scope="module")
def kin() -> CrsKinematics:
    return CrsKinematics()


def random_configurations(kin: CrsKinematics, count: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return rng.uniform(kin.q_min, kin.q_max, size=(count, 6))


def rotation_angle_rad(R_a: np.ndarray, R_b: np.ndarray) -> float:
    """Angle of the rotation R_a^T R_b [rad]."""
    cos_angle = (np.trace(R_a.T @ R_b) - 1.0) / 2.0
    return math.acos(min(1.0, max(-1.0, cos_angle)))


def assert_pose_close(T_a: np.ndarray, T_b: np.ndarray, tol: float = POSE_TOL) -> None:
    assert np.linalg.norm(T_a[:3, 3] - T_b[:3, 3]) < tol
    assert rotation_angle_rad(T_a[:3, :3], T_b[:3, :3]) < tol


def wrap_to_pi(angle: np.ndarray) -> np.ndarray:
    return (angle + np.pi) % (2.0 * np.pi) - np.pi


# ------------------------------------------------------------------ parameters and limits
def test_parameters_come_from_ctu_crs(kin, crs97):
    np.testing.assert_array_equal(kin.dh_d_m, crs97.dh_d)
    np.testing.assert_array_equal(kin.dh_a_m, crs97.dh_a)
    np.testing.assert_array_equal(kin.dh_alpha_rad, crs97.dh_alpha)
    np.testing.assert_array_equal(kin.dh_offset_rad, crs97.dh_offset)
    np.testing.assert_array_equal(kin.q_min, crs97.q_min)
    np.testing.assert_array_equal(kin.q_max, crs97.q_max)
    np.testing.assert_array_equal(limits.q_min_rad, crs97.q_min)
    np.testing.assert_array_equal(limits.q_max_rad, crs97.q_max)


def test_parameter_arrays_are_read_only(kin):
    with pytest.raises(ValueError):
        kin.dh_d_m[0] = 1.0
    with pytest.raises(ValueError):
        kin.q_min[0] = 0.0
    with pytest.raises(ValueError):
        limits.joint_velocity_limits_rad_s[0] = 0.0


def test_velocity_and_acceleration_limits():
    np.testing.assert_allclose(
        np.rad2deg(limits.joint_velocity_limits_rad_s), [180, 180, 180, 172, 172, 172]
    )
    np.testing.assert_allclose(
        np.rad2deg(limits.joint_acceleration_limits_rad_s2), [720, 720, 720, 1430, 1430, 1430]
    )
    assert limits.joint_velocity_limits_rad_s.shape == (6,)
    assert limits.joint_acceleration_limits_rad_s2.shape == (6,)


def test_within_limits(kin, crs97):
    assert kin.within_limits(np.zeros(6))
    assert limits.within_limits(crs97.q_home)
    assert kin.within_limits(kin.q_min) and kin.within_limits(kin.q_max)
    above = kin.q_max.copy()
    above[3] += 1e-6
    assert not kin.within_limits(above)
    assert kin.within_limits(above, tol_rad=1e-5)
    below = kin.q_min.copy()
    below[0] -= 1e-6
    assert not limits.within_limits(below)
    for q in random_configurations(kin, 200, seed=7):
        assert kin.within_limits(q) == crs97.in_limits(q)


@pytest.mark.parametrize(
    "bad_q",
    [np.full(6, np.nan), [0.0] * 5, [0.0] * 7, np.zeros((6, 1)), "abcdef", [0, 0, 0, np.inf, 0, 0]],
)
def test_within_limits_rejects_bad_input(bad_q):
    with pytest.raises(ValueError):
        limits.within_limits(bad_q)


def test_within_limits_rejects_negative_tolerance():
    with pytest.raises(ValueError, match="tol_rad"):
        limits.within_limits(np.zeros(6), tol_rad=-1.0)


def test_joint_ranges_beyond_two_pi_are_joints_4_and_6(kin):
    wide = np.flatnonzero(kin.q_max - kin.q_min > 2 * np.pi)
    np.testing.assert_array_equal(wide, [3, 5])


def test_structure_check_rejects_a_table_the_closed_form_does_not_cover():
    dh = DhParameters.from_ctu_crs()
    shifted = DhParameters(
        d_m=dh.d_m,
        a_m=np.array([0.0, dh.a_m[1], 0.05, 0.0, 0.0, 0.0]),
        alpha_rad=dh.alpha_rad,
        offset_rad=dh.offset_rad,
    )
    with pytest.raises(ValueError, match=r"a\[2\]"):
        CrsKinematics(dh=shifted)


def test_inverted_limits_are_refused(kin):
    with pytest.raises(ValueError, match="q_min_rad"):
        CrsKinematics(q_min_rad=kin.q_max, q_max_rad=kin.q_min)


# ------------------------------------------------------------------ forward kinematics
def test_fk_equals_ctu_crs_on_random_configurations(kin, crs97):
    for q in random_configurations(kin, N_RANDOM, seed=1):
        T_ours = kin.fk(q)
        T_ctu = crs97.fk(q)
        assert np.max(np.abs(T_ours[:3, 3] - T_ctu[:3, 3])) < 1e-9
        assert np.max(np.abs(T_ours[:3, :3] - T_ctu[:3, :3])) < 1e-9
        np.testing.assert_array_equal(T_ours[3], [0, 0, 0, 1])


def test_fk_at_zero_points_straight_up(kin):
    T = kin.fk(np.zeros(6))
    np.testing.assert_allclose(T[:3, :3], np.eye(3), atol=1e-12)
    np.testing.assert_allclose(T[:3, 3], [0, 0, 0.3052 + 0.3048 + 0.3302 + 0.0762], atol=1e-12)


def test_fk_all_frames(kin):
    for q in random_configurations(kin, 50, seed=2):
        frames = kin.fk_all(q)
        assert frames.shape == (7, 4, 4)
        np.testing.assert_array_equal(frames[0], np.eye(4))
        np.testing.assert_allclose(frames[-1], kin.fk(q), atol=1e-12)
        # Frame 1 sits at the shoulder height on the base axis, whatever q is.
        np.testing.assert_allclose(frames[1][:3, 3], [0, 0, kin.dh_d_m[0]], atol=1e-12)
        # The wrist centre (frames 4 and 5) is d6 behind the flange along its z axis.
        wrist = frames[-1][:3, 3] - kin.dh_d_m[5] * frames[-1][:3, 2]
        np.testing.assert_allclose(frames[4][:3, 3], wrist, atol=1e-12)
        np.testing.assert_allclose(frames[5][:3, 3], wrist, atol=1e-12)
        # Rotating joint i only turns the links after frame i-1 about frame i-1's z axis.
        for i in range(6):
            dq = np.zeros(6)
            dq[i] = 0.3
            moved = kin.fk_all(q + dq)
            np.testing.assert_allclose(moved[: i + 1], frames[: i + 1], atol=1e-12)


@pytest.mark.parametrize("bad_q", [np.full(6, np.nan), [0.0] * 5, None, [[0.0] * 6]])
def test_fk_rejects_bad_input(kin, bad_q):
    with pytest.raises(ValueError, match="q"):
        kin.fk(bad_q)
    with pytest.raises(ValueError):
        kin.fk_all(bad_q)


def test_fk_nan_message_names_the_argument(kin):
    q = np.zeros(6)
    q[2] = np.nan
    with pytest.raises(ValueError, match="q must be finite"):
        kin.fk(q)


# ------------------------------------------------------------------ inverse kinematics
def test_ik_round_trip_on_random_configurations(kin):
    for q in random_configurations(kin, N_RANDOM, seed=3):
        T = kin.fk(q)
        solutions = kin.ik(T, seed_q=q)
        assert solutions, f"no IK solution for q = {q.tolist()}"
        distances = [np.max(np.abs(s - q)) for s in solutions]
        assert min(distances) < 1e-6, f"q = {q.tolist()} not among the solutions"
        # The seed itself is a solution, so it comes first.
        assert distances[0] < 1e-6
        for s in solutions:
            assert s.shape == (6,)
            assert kin.within_limits(s), f"{s.tolist()} outside limits"
            assert_pose_close(kin.fk(s), T)


SINGULAR_CONFIGURATIONS = [
    np.zeros(6),  # straight up: shoulder, elbow and wrist singular at once
    np.array([0.3, 0.5, 0.0, 0.4, 0.6, 0.2]),  # elbow stretched (q3 = 0)
    np.array([0.3, 0.5, 0.9, 0.4, 0.0, 0.2]),  # wrist singular (q5 = 0)
    np.array([-0.7, -0.4, 0.0, 1.1, 0.0, -2.0]),  # elbow and wrist
]


def test_ik_solutions_are_distinct(kin):
    configurations = [*random_configurations(kin, 200, seed=4), *SINGULAR_CONFIGURATIONS]
    for q in configurations:
        T = kin.fk(q)
        solutions = kin.ik(T, seed_q=q)
        assert solutions
        np.testing.assert_allclose(solutions[0], q, atol=1e-6)
        for i, a in enumerate(solutions):
            assert_pose_close(kin.fk(a), T)
            for b in solutions[i + 1:]:
                assert np.max(np.abs(a - b)) > 1e-7


def test_ik_matches_ctu_crs_solution_set(kin, crs97):
    """Away from the elbow-stretched (q3 = 0) and wrist (q5 = 0) singularities, where ctu_crs
    returns approximate solutions on purpose, both solvers give the same set."""
    rng = np.random.default_rng(5)
    compared = 0
    while compared < 500:
        q = rng.uniform(kin.q_min, kin.q_max)
        if abs(q[2]) < 0.05 or abs(q[4]) < 0.05:
            continue
        compared += 1
        T = kin.fk(q)
        ours = kin.ik(T)
        theirs = [c for c in crs97.ik(T) if np.max(np.abs(crs97.fk(c) - T)) < 1e-9]
        # Every ctu_crs solution within limits is one of ours ...
        for c in theirs:
            if crs97.in_limits(c):
                assert any(np.max(np.abs(c - s)) < 1e-6 for s in ours), c
        # ... and every one of ours is a ctu_crs solution up to 2*pi shifts of joints.
        for s in ours:
            assert any(np.max(np.abs(wrap_to_pi(c - s))) < 1e-6 for c in theirs), s


def test_ik_includes_two_pi_shifts_of_joints_4_and_6(kin):
    q = np.array([0.3, 0.2, 0.5, -3.10, 0.7, -3.15])
    assert kin.within_limits(q)
    solutions = kin.ik(kin.fk(q), seed_q=q)
    expected = [
        q,
        q + [0, 0, 0, 2 * np.pi, 0, 0],
        q + [0, 0, 0, 0, 0, 2 * np.pi],
        q + [0, 0, 0, 2 * np.pi, 0, 2 * np.pi],
    ]
    for e in expected:
        assert kin.within_limits(e)
        assert any(np.max(np.abs(s - e)) < 1e-6 for s in solutions), e
    np.testing.assert_allclose(solutions[0], q, atol=1e-6)


def test_ik_filters_by_limits():
    q = np.array([0.4, -0.3, 0.8, 0.5, -0.9, 1.2])
    full = CrsKinematics()
    assert len(full.ik(full.fk(q))) >= 4
    narrow = CrsKinematics(q_min_rad=q - 0.01, q_max_rad=q + 0.01)
    solutions = narrow.ik(narrow.fk(q))
    assert len(solutions) == 1
    np.testing.assert_allclose(solutions[0], q, atol=1e-9)
    # Moving one joint just outside its (narrow) range makes the pose unreachable.
    outside = q.copy()
    outside[4] += 0.02
    assert narrow.ik(full.fk(outside)) == []


def test_ik_order_is_deterministic_and_nearest_first(kin):
    rng = np.random.default_rng(6)
    for q in random_configurations(kin, 100, seed=6):
        T = kin.fk(q)
        seed = rng.uniform(kin.q_min, kin.q_max)
        np.random.seed(1)  # ctu_crs shuffles with the global generator; we must not care
        first = kin.ik(T, seed_q=seed)
        np.random.seed(2)
        second = kin.ik(T, seed_q=seed)
        assert len(first) == len(second)
        for a, b in zip(first, second):
            np.testing.assert_array_equal(a, b)
        distances = [np.linalg.norm(s - seed) for s in first]
        assert distances == sorted(distances)
        assert distances[0] == min(distances)


def test_ik_default_seed_is_ctu_home(kin, crs97):
    np.testing.assert_allclose(kin.q_default_seed, crs97.q_home)
    T = kin.fk(crs97.q_home)
    solutions = kin.ik(T)
    np.testing.assert_allclose(solutions[0], crs97.q_home, atol=1e-9)
    for a, b in zip(solutions, kin.ik(T, seed_q=crs97.q_home)):
        np.testing.assert_array_equal(a, b)


def test_ik_joint_weights_change_the_order(kin):
    q = np.array([0.2, 0.3, 0.6, 0.4, 0.8, -0.5])
    T = kin.fk(q)
    seed = np.zeros(6)
    plain = kin.ik(T, seed_q=seed)
    weights = np.array([100.0, 1, 1, 0, 0, 0])
    weighted = kin.ik(T, seed_q=seed, joint_weights=weights)
    assert len(plain) == len(weighted)
    keys = [np.sqrt(np.sum(weights * (s - seed) ** 2)) for s in weighted]
    assert keys == sorted(keys)
    with pytest.raises(ValueError, match="joint_weights"):
        kin.ik(T, joint_weights=[-1, 1, 1, 1, 1, 1])


def test_ik_unreachable_pose_gives_empty_list(kin):
    far = np.eye(4)
    far[:3, 3] = (2.0, 0.0, 0.3)
    assert kin.ik(far) == []
    assert kin.ik_tcp(far) == []
    below_base = np.eye(4)
    below_base[:3, 3] = (0.0, 0.0, -1.5)
    assert kin.ik(below_base) == []
    assert not kin.reachable_down(2.0, 0.0, 0.02, 0.0)


def test_ik_tiny_pose_errors_beyond_reach_do_not_raise(kin):
    q = np.zeros(6)  # fully stretched upwards: the edge of the workspace
    T = kin.fk(q)
    T[2, 3] += 1e-13
    solutions = kin.ik(T, seed_q=q)
    assert solutions
    assert_pose_close(kin.fk(solutions[0]), T)


@pytest.mark.parametrize(
    "bad_pose",
    [
        np.full((4, 4), np.nan),
        np.eye(3),
        np.zeros((4, 4)),
        np.diag([1.0, 1.0, -1.0, 1.0]),  # a reflection
        np.diag([2.0, 1.0, 1.0, 1.0]),  # not orthonormal
        [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 1, 1]],  # bad last row
        "pose",
    ],
)
def test_ik_rejects_malformed_pose(kin, bad_pose):
    with pytest.raises(ValueError, match="T_base_flange"):
        kin.ik(bad_pose)


def test_ik_nan_in_pose_raises_clear_error(kin):
    T = kin.fk(np.zeros(6))
    T[0, 3] = np.nan
    with pytest.raises(ValueError, match="T_base_flange must be finite"):
        kin.ik(T)
    with pytest.raises(ValueError, match="T_base_tcp must be finite"):
        kin.ik_tcp(T)
    with pytest.raises(ValueError, match="seed_q must be finite"):
        kin.ik(kin.fk(np.zeros(6)), seed_q=[np.nan] * 6)
    with pytest.raises(ValueError):
        kin.reachable_down(0.4, 0.0, float("nan"), 0.0)


def test_ik_wrist_singularity_is_deterministic(kin):
    q = np.array([0.3, 0.2, 0.7, 0.9, 0.0, -0.4])  # q5 = 0: axes 4 and 6 aligned
    T = kin.fk(q)
    seed = np.array([0.3, 0.2, 0.7, 0.5, 0.0, 0.0])
    solutions = kin.ik(T, seed_q=seed)
    assert solutions
    for s in solutions:
        assert_pose_close(kin.fk(s), T)
        assert kin.within_limits(s)
    # The free joint 4 is taken from the seed; joint 6 takes the rest of q4 + q6.
    best = solutions[0]
    np.testing.assert_allclose(best[:3], q[:3], atol=1e-9)
    np.testing.assert_allclose(best[3], seed[3], atol=1e-9)
    np.testing.assert_allclose(wrap_to_pi(best[3] + best[5] - q[3] - q[5]), 0.0, atol=1e-9)
    assert abs(best[4]) < 1e-9
    again = kin.ik(T, seed_q=seed)
    for a, b in zip(solutions, again):
        np.testing.assert_array_equal(a, b)


def test_ik_near_wrist_singularity_stays_exact(kin):
    for q5 in (1e-6, -1e-7, 1e-10):
        q = np.array([-0.4, 0.1, 0.9, 1.3, q5, 0.2])
        T = kin.fk(q)
        solutions = kin.ik(T, seed_q=q)
        assert solutions
        for s in solutions:
            assert_pose_close(kin.fk(s), T)


def test_ik_shoulder_singularity_uses_seed_joint_1(kin):
    q = np.zeros(6)  # the wrist centre on the joint 1 axis
    T = kin.fk(q)
    for q1 in (0.0, 0.8, -1.2):
        seed = np.array([q1, 0, 0, 0, 0, 0])
        solutions = kin.ik(T, seed_q=seed)
        assert solutions
        np.testing.assert_allclose(solutions[0][0], q1, atol=1e-9)
        for s in solutions:
            assert_pose_close(kin.fk(s), T)


# ------------------------------------------------------------------ tool and grasp poses
def test_tool_offset_and_tcp_ik(kin):
    tool = Tool.from_offset(0.12)
    np.testing.assert_allclose(tool.T_flange_tcp @ tool.T_tcp_flange, np.eye(4), atol=1e-15)
    assert kin.tool.T_flange_tcp[2, 3] == pytest.approx(0.12)
    for q in random_configurations(kin, 200, seed=8):
        T_base_tcp = kin.fk_tcp(q)
        T_base_flange = kin.fk(q)
        np.testing.assert_allclose(
            T_base_tcp[:3, 3], T_base_flange[:3, 3] + 0.12 * T_base_flange[:3, 2], atol=1e-12
        )
        solutions = kin.ik_tcp(T_base_tcp, seed_q=q)
        np.testing.assert_allclose(solutions[0], q, atol=1e-6)
        for s in solutions:
            assert_pose_close(kin.fk_tcp(s), T_base_tcp)


def test_general_tool_transform():
    T_flange_tcp = np.eye(4)
    T_flange_tcp[:3, :3] = [[0, -1, 0], [1, 0, 0], [0, 0, 1]]
    T_flange_tcp[:3, 3] = (0.01, -0.02, 0.15)
    kin = CrsKinematics(tool=Tool(T_flange_tcp))
    q = np.array([0.1, 0.4, 0.6, -0.3, 0.9, 0.5])
    np.testing.assert_allclose(kin.fk_tcp(q), kin.fk(q) @ T_flange_tcp, atol=1e-15)
    solutions = kin.ik_tcp(kin.fk_tcp(q), seed_q=q)
    np.testing.assert_allclose(solutions[0], q, atol=1e-6)


def test_tool_rejects_bad_transform():
    with pytest.raises(ValueError, match="T_flange_tcp"):
        Tool(np.full((4, 4), np.nan))
    with pytest.raises(ValueError, match="tcp_offset_m"):
        Tool.from_offset(float("nan"))


def test_grasp_pose_down_geometry():
    T = grasp_pose_down(0.45, -0.1, 0.02, 0.3)
    np.testing.assert_allclose(T[:3, 2], [0, 0, -1])
    np.testing.assert_allclose(T[:3, 0], [math.cos(0.3), math.sin(0.3), 0])
    np.testing.assert_allclose(T[:3, :3].T @ T[:3, :3], np.eye(3), atol=1e-15)
    assert np.linalg.det(T[:3, :3]) == pytest.approx(1.0)
    np.testing.assert_allclose(T[:3, 3], [0.45, -0.1, 0.02])
    with pytest.raises(ValueError):
        grasp_pose_down(0.4, 0.0, 0.0, float("inf"))
    with pytest.raises(ValueError, match="finite"):
        grasp_pose_down(0.4, None, 0.0, 0.0)


def test_reachable_down_on_the_table(kin):
    # A cube centre (20 mm above the table) in front of the robot, tool pointing down.
    for yaw in np.linspace(-np.pi, np.pi, 13):
        assert kin.reachable_down(0.45, 0.0, 0.02, yaw)
        for q in kin.ik_down(0.45, 0.0, 0.02, yaw):
            assert_pose_close(kin.fk_tcp(q), grasp_pose_down(0.45, 0.0, 0.02, yaw))
    assert not kin.reachable_down(0.05, 0.0, 0.02, 0.0)  # too close to the base
    assert not kin.reachable_down(0.75, 0.0, 0.02, 0.0)  # too far


# ------------------------------------------------------------------ Jacobian
def finite_difference_jacobian(kin: CrsKinematics, q: np.ndarray, at: str) -> np.ndarray:
    step = 1e-6
    fk = kin.fk if at == "flange" else kin.fk_tcp
    J = np.empty((6, 6))
    for i in range(6):
        dq = np.zeros(6)
        dq[i] = step
        T_plus, T_minus = fk(q + dq), fk(q - dq)
        J[:3, i] = (T_plus[:3, 3] - T_minus[:3, 3]) / (2 * step)
        # R+ R-^T = I + 2 step [w]x + O(step^2), in base axes.
        S = T_plus[:3, :3] @ T_minus[:3, :3].T
        J[3:, i] = np.array([S[2, 1] - S[1, 2], S[0, 2] - S[2, 0], S[1, 0] - S[0, 1]]) / (4 * step)
    return J


@pytest.mark.parametrize("at", ["flange", "tcp"])
def test_jacobian_matches_finite_differences(kin, at):
    for q in random_configurations(kin, 100, seed=9):
        J = kin.jacobian(q, at=at)
        assert J.shape == (6, 6)
        np.testing.assert_allclose(J, finite_difference_jacobian(kin, q, at), atol=1e-7)


def test_jacobian_rejects_bad_reference(kin):
    with pytest.raises(ValueError, match="at"):
        kin.jacobian(np.zeros(6), at="elbow")


def test_jacobian_cross_check_with_pinocchio(kin):
    pin = pytest.importorskip("pinocchio")

    # DH link i = [Tz(d_i) Rz(offset_i)] Rz(q_i) [Tx(a_i) Rx(alpha_i)]: the first bracket goes
    # into joint i's placement, the last into the next joint's (or the flange frame's).
    model = pin.Model()
    parent = 0
    previous = pin.SE3.Identity()  # Tx(a_{i-1}) Rx(alpha_{i-1}) of the link before
    for i in range(6):
        placement = previous * pin.SE3(
            pin.utils.rotate("z", kin.dh_offset_rad[i]), np.array([0.0, 0.0, kin.dh_d_m[i]])
        )
        parent = model.addJoint(parent, pin.JointModelRZ(), placement, f"joint_{i + 1}")
        previous = pin.SE3(
            pin.utils.rotate("x", kin.dh_alpha_rad[i]), np.array([kin.dh_a_m[i], 0.0, 0.0])
        )
    flange = model.addFrame(pin.Frame("flange", parent, previous, pin.FrameType.OP_FRAME))
    data = model.createData()
    for q in random_configurations(kin, 50, seed=10):
        pin.framesForwardKinematics(model, data, q)
        np.testing.assert_allclose(data.oMf[flange].homogeneous, kin.fk(q), atol=1e-12)
        J_pin = pin.computeFrameJacobian(model, data, q, flange, pin.LOCAL_WORLD_ALIGNED)
        np.testing.assert_allclose(J_pin, kin.jacobian(q), atol=1e-12)


def test_nearest_solution_is_the_nearest_entry_of_ik():
    """ik_tcp_branches + nearest_solution (what the motion planner follows paths with) choose
    the same configuration as the nearest of everything ik_tcp lists, shifts by 2*pi included,
    and None exactly where ik_tcp has nothing."""
    kin = CrsKinematics()
    rng = np.random.default_rng(7)
    checked_none = 0
    for k in range(600):
        q = rng.uniform(kin.q_min, kin.q_max)
        T = kin.fk_tcp(q)
        if k % 50 == 0:                      # out of reach: nothing either way
            T = T.copy()
            T[:3, 3] *= 4.0
        ref = q + rng.normal(0.0, 0.5, 6)
        solutions = kin.ik_tcp(T)
        nearest = kin.nearest_solution(kin.ik_tcp_branches(T), ref)
        if not solutions:
            assert nearest is None
            checked_none += 1
            continue
        d = np.sum((np.array(solutions) - ref) ** 2, axis=1)
        best = min((solutions[i] for i in np.flatnonzero(d == d.min())), key=tuple)
        assert np.max(np.abs(best - nearest)) < 1e-9
    assert checked_none >= 10


def _angle_gap(a: np.ndarray, b: np.ndarray) -> float:
    """Largest joint difference of two configurations modulo 2*pi [rad]."""
    return float(np.max(np.abs((a - b + math.pi) % (2.0 * math.pi) - math.pi)))


def test_batched_ik_branches_match_the_scalar_ones():
    """ik_tcp_branches_batch gives, pose by pose, the branches of ik_tcp_branches in the same
    order (NaN after the last), on random poses, poses out of reach, and poses at the wrist
    and shoulder singularities (solved one by one)."""
    kin = CrsKinematics()
    rng = np.random.default_rng(11)
    qs = rng.uniform(kin.q_min, kin.q_max, size=(500, 6))
    qs[::25, 4] = 0.0                              # wrist singularity
    poses = np.array([kin.fk_tcp(q) for q in qs])
    poses[::40, :3, 3] *= 4.0                      # out of reach
    # tool down, the wrist centre on the joint 1 axis 0.6 m up (shoulder singularity)
    wrist_centre_on_axis = grasp_pose_down(0.0, 0.0, 0.6 - kin.dh_d_m[5]
                                           - kin.tool.T_flange_tcp[2, 3], 0.2)
    poses = np.concatenate([poses, wrist_centre_on_axis[None]])
    batch = kin.ik_tcp_branches_batch(poses)
    assert batch.shape == (len(poses), 8, 6)
    counts = {"none": 0, "some": 0}
    for pose, rows in zip(poses, batch):
        scalar = kin.ik_tcp_branches(pose)
        present = ~np.isnan(rows[:, 0])
        assert present.sum() == len(scalar) and np.all(present[: len(scalar)])
        counts["none" if len(scalar) == 0 else "some"] += 1
        for a, b in zip(rows[: len(scalar)], scalar):
            assert _angle_gap(a, b) < 1e-9
    assert counts["none"] >= 10 and counts["some"] >= 400
    with pytest.raises(ValueError):
        kin.ik_tcp_branches_batch(np.eye(4))
    with pytest.raises(ValueError):
        kin.ik_tcp_branches_batch(np.full((2, 4, 4), np.nan))
    skewed = np.eye(4)[None].copy()
    skewed[0, 0, 1] = 0.5
    with pytest.raises(ValueError):
        kin.ik_tcp_branches_batch(skewed)


def test_batched_nearest_solutions_match_nearest_solution():
    """nearest_solutions chooses, row by row, what nearest_solution chooses (None as NaN and
    branch -1), and says which branch the solution comes from."""
    kin = CrsKinematics()
    rng = np.random.default_rng(12)
    qs = rng.uniform(kin.q_min, kin.q_max, size=(400, 6))
    poses = np.array([kin.fk_tcp(q) for q in qs])
    poses[::30, :3, 3] *= 4.0
    refs = qs + rng.normal(0.0, 1.0, qs.shape)
    batch = kin.ik_tcp_branches_batch(poses)
    chosen, branch = kin.nearest_solutions(batch, refs)
    nones = 0
    for k, pose in enumerate(poses):
        expected = kin.nearest_solution(kin.ik_tcp_branches(pose), refs[k])
        if expected is None:
            assert np.all(np.isnan(chosen[k])) and branch[k] == -1
            nones += 1
            continue
        assert np.max(np.abs(chosen[k] - expected)) < 1e-9
        assert branch[k] >= 0 and _angle_gap(batch[k, branch[k]], chosen[k]) < 1e-9
        assert kin.reachable_tcp(pose)
    assert nones >= 10
    assert not kin.reachable_tcp(poses[0])
