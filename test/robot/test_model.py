"""Tests of the MuJoCo model (cube_sorter_robot.mjcf) and its pinocchio twin (.pin_model).

No ROS. Rendering needs MUJOCO_GL=egl (conftest.py sets it when unset). What is checked:
- kinematics: the ``flange`` site equals ``ctu_crs.CRS97().fk(q)`` on 1000 random q within
  limits (1e-6 m, 1e-6 rad), joint ranges are ctu_crs's, ``tcp`` is TCP_OFFSET_M along z;
- pinocchio: the same FK, mass matrix and gravity as MuJoCo, from the same MJCF;
- servos: a smooth trajectory within the A465's velocity/acceleration limits is tracked;
- the gripper: grasp, lift, carry 0.3 m, place, open, retreat, with contact and friction
  only; the cube ends within 2 mm of the target, upright;
- the world: a 10-layer tower stands; the camera follows the pinhole model of
  ``camera_intrinsics``/``camera_pose``; cube and box markers are detected with the right id
  and orientation; the default scene renders at full resolution with every box marker seen.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import cv2
import mujoco
import numpy as np
import pytest
from ctu_crs import CRS97

from cube_sorter_robot import limits, mjcf
from cube_sorter_robot import scene as scene_module
from cube_sorter_robot.kinematics import DEFAULT_TCP_OFFSET_M, CrsKinematics, Tool

REPO_ROOT = Path(__file__).resolve().parents[2]
POSE_TOL = 1e-6


# --------------------------------------------------------------------------- helpers
def rotation_angle(R: np.ndarray) -> float:
    """Angle [rad] of a rotation matrix, accurate near 0 (unlike arccos of the trace)."""
    sin_part = 0.5 * np.linalg.norm((R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]))
    cos_part = 0.5 * (np.trace(R) - 1.0)
    return math.atan2(sin_part, cos_part)


def make_scene(name="test", cubes=(), boxes=(), camera=None):
    base = scene_module.scene_template(name)
    return dataclasses.replace(base, cubes=tuple(cubes), boxes=tuple(boxes),
                               camera=base.camera if camera is None else camera)


def min_jerk(q0: np.ndarray, q1: np.ndarray, duration_s: float, t_s: float):
    """Rest-to-rest quintic: positions [rad] and rates [rad/s] at ``t_s``."""
    u = min(max(t_s / duration_s, 0.0), 1.0)
    s = 10 * u**3 - 15 * u**4 + 6 * u**5
    ds = (30 * u**2 - 60 * u**3 + 30 * u**4) / duration_s
    return q0 + (q1 - q0) * s, (q1 - q0) * ds


def min_jerk_duration(dq: np.ndarray, fraction: float = 0.95) -> float:
    """Shortest quintic duration [s] whose peak rate (1.875 dq/T) and acceleration
    (5.7735 dq/T^2) stay within ``fraction`` of the A465's limits."""
    v = limits.joint_velocity_limits_rad_s * fraction
    a = limits.joint_acceleration_limits_rad_s2 * fraction
    return float(max(np.max(1.875 * np.abs(dq) / v), np.max(np.sqrt(5.7735 * np.abs(dq) / a)), 0.1))


def top_view_camera(width=640, height=480, fovy_deg=40.0, x=0.45, y=0.0):
    return scene_module.CameraSpec(position_m=(x, y + 0.02, 0.9), look_at_m=(x, y, 0.0),
                                   width_px=width, height_px=height, fovy_deg=fovy_deg)


def park_arm(model, data, index):
    """Turn the arm away (joint 1) so that it hides nothing under a top-view camera."""
    data.qpos[index.arm_qpos] = (2.6, 0.0, 0.0, 0.0, 0.0, 0.0)
    mujoco.mj_forward(model, data)


def render(model, data, scene):
    renderer = mujoco.Renderer(model, scene.camera.height_px, scene.camera.width_px)
    try:
        renderer.update_scene(data, camera=mjcf.CAMERA_NAME)
        return renderer.render().copy()
    finally:
        renderer.close()


def detect(image_rgb: np.ndarray, dictionary: str):
    detector = cv2.aruco.ArucoDetector(
        cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, dictionary)))
    corners, ids, _ = detector.detectMarkers(cv2.cvtColor(image_rgb, cv2.COLOR_RGB2GRAY))
    if ids is None:
        return {}
    return {int(i): c.reshape(4, 2) for i, c in zip(np.ravel(ids), corners)}


def project(scene, points_base: np.ndarray) -> np.ndarray:
    K = mjcf.camera_intrinsics(scene)
    T = mjcf.camera_pose(scene)
    p_cam = (np.atleast_2d(points_base) - T[:3, 3]) @ T[:3, :3]
    uv = p_cam @ K.T
    return uv[:, :2] / uv[:, 2:3]


def marker_corners_base(position, rotation, size_m):
    """OpenCV marker corner order: top-left, top-right, bottom-right, bottom-left."""
    h = 0.5 * size_m
    local = np.array(((-h, h, 0.0), (h, h, 0.0), (h, -h, 0.0), (-h, -h, 0.0)))
    return np.asarray(position) + local @ np.asarray(rotation).T


@pytest.fixture(scope="module")
def crs97() -> CRS97:
    return CRS97(tty_dev=None)


@pytest.fixture(scope="module")
def robot():
    model, data = mjcf.load_robot()
    return model, data, mjcf.RobotIndex.from_model(model)


# --------------------------------------------------------------------------- kinematics
def test_flange_site_equals_ctu_crs_fk_on_1000_random_configurations(robot, crs97):
    model, data, index = robot
    rng = np.random.default_rng(3)
    worst_position, worst_angle = 0.0, 0.0
    for _ in range(1000):
        q = rng.uniform(crs97.q_min, crs97.q_max)
        data.qpos[index.arm_qpos] = q
        mujoco.mj_kinematics(model, data)
        T_sim, T_ref = index.flange_pose(data), crs97.fk(q)
        worst_position = max(worst_position, float(np.max(np.abs(T_sim[:3, 3] - T_ref[:3, 3]))))
        worst_angle = max(worst_angle, rotation_angle(T_sim[:3, :3].T @ T_ref[:3, :3]))
        T_flange_tcp = np.linalg.inv(T_sim) @ index.tcp_pose(data)
        assert np.allclose(T_flange_tcp[:3, :3], np.eye(3), atol=1e-9)
        assert np.allclose(T_flange_tcp[:3, 3], (0.0, 0.0, mjcf.TCP_OFFSET_M), atol=1e-9)
    assert worst_position < POSE_TOL
    assert worst_angle < POSE_TOL


def test_joints_limits_and_names(robot, crs97):
    model, _, index = robot
    for i, name in enumerate(mjcf.JOINT_NAMES):
        joint = model.joint(name)
        assert joint.type[0] == mujoco.mjtJoint.mjJNT_HINGE
        assert joint.range == pytest.approx((crs97.q_min[i], crs97.q_max[i]), abs=1e-12)
        assert model.jnt_limited[joint.id]
        assert model.actuator(mjcf.ARM_POSITION_ACTUATOR_NAMES[i]).ctrlrange == pytest.approx(
            joint.range, abs=1e-12)
        v = limits.joint_velocity_limits_rad_s[i]
        assert model.actuator(mjcf.ARM_VELOCITY_ACTUATOR_NAMES[i]).ctrlrange == pytest.approx(
            (-v, v))
    assert np.rad2deg(mjcf.JOINT_VELOCITY_LIMITS_RAD_S) == pytest.approx(
        (180, 180, 180, 172, 172, 172))
    assert np.rad2deg(mjcf.JOINT_ACCELERATION_LIMITS_RAD_S2) == pytest.approx(
        (720, 720, 720, 1430, 1430, 1430))
    assert mjcf.TCP_OFFSET_M == DEFAULT_TCP_OFFSET_M
    for name in mjcf.FINGER_JOINT_NAMES:
        assert model.joint(name).type[0] == mujoco.mjtJoint.mjJNT_SLIDE
        assert model.joint(name).range == pytest.approx((0.0, mjcf.GRIPPER_OPENING_MAX_M / 2))
    assert model.actuator(mjcf.GRIPPER_ACTUATOR_NAME).ctrlrange == pytest.approx((0.0, 0.08))
    # About 31 kg for the arm (base included) with its gripper.
    assert 29.0 < float(model.body_mass.sum()) < 33.0
    # Held by contact only: no weld/connect constraint, no mocap body.
    assert model.nmocap == 0
    assert {int(t) for t in model.eq_type} == {int(mujoco.mjtEq.mjEQ_JOINT)}
    # The home keyframe is ctu_crs's q_home with the gripper open.
    key = model.key(mjcf.HOME_KEYFRAME_NAME)
    assert key.qpos[index.arm_qpos] == pytest.approx(crs97.q_home)
    assert key.qpos[index.finger_qpos].sum() == pytest.approx(mjcf.GRIPPER_OPENING_MAX_M)


def test_pinocchio_model_matches_ctu_crs_and_mujoco(robot, crs97):
    from cube_sorter_robot import pin_model

    arm = pin_model.PinArm()
    assert arm.model.nq == 6
    rng = np.random.default_rng(5)
    for _ in range(200):
        q = rng.uniform(crs97.q_min, crs97.q_max)
        T_ref = crs97.fk(q)
        T_flange = arm.fk(q)
        assert np.max(np.abs(T_flange[:3, 3] - T_ref[:3, 3])) < POSE_TOL
        assert rotation_angle(T_flange[:3, :3].T @ T_ref[:3, :3]) < POSE_TOL
        assert arm.fk(q, "tcp") == pytest.approx(T_ref @ Tool().T_flange_tcp, abs=1e-9)
    with pytest.raises(ValueError, match="frame"):
        arm.fk(np.zeros(6), "elbow")
    kinematics = CrsKinematics()
    for _ in range(20):
        q = rng.uniform(crs97.q_min, crs97.q_max)
        for frame in ("flange", "tcp"):
            assert arm.jacobian(q, frame) == pytest.approx(kinematics.jacobian(q, at=frame), abs=1e-9)

    # The full model (fingers free) has the same dynamics as MuJoCo's.
    model, data, index = robot
    full = pin_model.build_model(with_gripper=True)
    assert full.nq == model.nq == 8
    full_data = full.createData()
    import pinocchio

    for _ in range(20):
        q = np.concatenate((rng.uniform(crs97.q_min, crs97.q_max), rng.uniform(0.0, 0.04, 2)))
        data.qpos[:] = q
        data.qvel[:] = 0.0
        mujoco.mj_forward(model, data)
        M_mujoco = np.zeros((model.nv, model.nv))
        mujoco.mj_fullM(model, data, M_mujoco)
        M_pin = pinocchio.crba(full, full_data, q)
        M_pin = np.triu(M_pin) + np.triu(M_pin, 1).T
        assert M_pin == pytest.approx(M_mujoco, abs=1e-9)
        gravity = pinocchio.computeGeneralizedGravity(full, full_data, q)
        assert gravity == pytest.approx(data.qfrc_bias, abs=1e-9)

    _, geometry = pin_model.build_models()
    robot_geoms = sum(1 for g in range(model.ngeom)
                      if model.geom_contype[g] or model.geom_conaffinity[g])
    assert geometry.ngeoms == robot_geoms
    with pytest.raises(ValueError, match="finger_opening_m"):
        pin_model.build_model(finger_opening_m=0.2)


# --------------------------------------------------------------------------- servos
def test_smooth_trajectory_is_tracked_closely():
    scene = make_scene("tracking")
    model, data = mjcf.load_world(scene)
    index = mjcf.RobotIndex.from_model(model)
    waypoints = [np.array(w) for w in (
        (1.0, 0.6, 0.9, -1.5, 1.0, 2.0),
        (-1.2, -0.5, -1.2, 2.0, -1.5, -2.5),
        (0.3, 0.7, 1.1, 0.0, 0.5, 0.0),
    )]
    dt = model.opt.timestep
    q_start = index.arm_q(data)
    max_error = 0.0
    for q_goal in waypoints:
        duration = min_jerk_duration(q_goal - q_start)
        t0 = data.time
        while data.time < t0 + duration:
            q_ref, dq_ref = min_jerk(q_start, q_goal, duration, data.time + dt - t0)
            assert np.all(np.abs(dq_ref) <= limits.joint_velocity_limits_rad_s)
            index.set_arm_command(data, q_ref, dq_ref)
            mujoco.mj_step(model, data)
            q_now_ref, _ = min_jerk(q_start, q_goal, duration, data.time - t0)
            max_error = max(max_error, float(np.max(np.abs(index.arm_q(data) - q_now_ref))))
        q_start = q_goal
    t_end = data.time
    while data.time < t_end + 0.5:  # settle
        mujoco.mj_step(model, data)
    assert max_error < 1e-2
    assert np.max(np.abs(index.arm_q(data) - waypoints[-1])) < 1e-3
    assert np.max(np.abs(index.arm_dq(data))) < 1e-3


# --------------------------------------------------------------------------- gripper
class _Script:
    """Drives the simulated arm along straight TCP lines (tool down) with IK at every step."""

    def __init__(self, model, data):
        self.model, self.data = model, data
        self.index = mjcf.RobotIndex.from_model(model)
        self.kinematics = CrsKinematics(tool=Tool.from_offset(mjcf.TCP_OFFSET_M))
        self.max_joint_step_rad = 0.0

    def wait(self, duration_s, opening_m=None):
        if opening_m is not None:
            self.index.set_gripper_opening(self.data, opening_m)
        t_end = self.data.time + duration_s
        while self.data.time < t_end:
            mujoco.mj_step(self.model, self.data)

    def joint_move(self, q_goal, duration_s):
        q_start, t0, dt = self.index.arm_q(self.data), self.data.time, self.model.opt.timestep
        while self.data.time < t0 + duration_s:
            self.index.set_arm_command(self.data, *min_jerk(q_start, q_goal, duration_s,
                                                           self.data.time + dt - t0))
            mujoco.mj_step(self.model, self.data)

    def line(self, p_from, p_to, yaw_rad, duration_s):
        dt, t0 = self.model.opt.timestep, self.data.time
        q_prev = self.index.arm_q(self.data)
        while self.data.time < t0 + duration_s:
            u = min((self.data.time + dt - t0) / duration_s, 1.0)
            p = p_from + (p_to - p_from) * (10 * u**3 - 15 * u**4 + 6 * u**5)
            solutions = self.kinematics.ik_down(*p, yaw_rad, seed_q=q_prev)
            assert solutions, f"no IK solution at {p}"
            q = solutions[0]
            step = float(np.max(np.abs(q - q_prev)))
            self.max_joint_step_rad = max(self.max_joint_step_rad, step)
            self.index.set_arm_command(self.data, q, (q - q_prev) / dt)
            q_prev = q
            mujoco.mj_step(self.model, self.data)


def test_grasp_carry_place_by_contact_only():
    start_xy, yaw = np.array((0.45, -0.15)), 0.3
    cube = scene_module.CubeSpec("cube_00", 10, float(start_xy[0]), float(start_xy[1]), yaw, 0)
    scene = make_scene("grasp", cubes=[cube])
    model, data = mjcf.load_world(scene)
    script = _Script(model, data)
    body = model.body("cube_00").id
    pads = {model.geom(name).id for name in mjcf.FINGER_PAD_GEOM_NAMES}
    cube_geom = model.geom("cube_00").id

    size = scene.cube_size_m
    start = np.array((*start_xy, size / 2))
    goal = start + np.array((0.0, 0.3, 0.0))
    above = np.array((0.0, 0.0, 0.10))
    # The fingers close along the TCP x axis; yaw + pi grasps the same two faces and keeps
    # joint 6 away from its limit all the way to the goal.
    grasp_yaw = yaw + math.pi

    q_above = script.kinematics.ik_down(*(start + above), grasp_yaw,
                                        seed_q=script.index.arm_q(data))[0]
    script.joint_move(q_above, 2.0)
    script.wait(0.3)
    script.line(start + above, start, grasp_yaw, 1.0)
    script.wait(0.2)
    script.wait(0.6, opening_m=0.0)  # squeeze
    assert script.index.gripper_opening(data) == pytest.approx(size, abs=1e-3)
    script.line(start, start + above, grasp_yaw, 1.0)
    lifted = data.xpos[body].copy()
    assert lifted[2] > start[2] + 0.09  # the cube came up with the fingers
    touching = {
        (c.geom1, c.geom2) for c in data.contact[: data.ncon] if cube_geom in (c.geom1, c.geom2)
    }
    assert touching and all(pads & set(pair) for pair in touching)  # only the pads hold it
    # Carry in joint space as fast as the A465's limits allow: braking hard with the cube
    # in the fingers is the demanding part for the contact solver.
    q_over_goal = script.kinematics.ik_down(*(goal + above), grasp_yaw,
                                            seed_q=script.index.arm_q(data))[0]
    script.joint_move(q_over_goal, min_jerk_duration(q_over_goal - script.index.arm_q(data)))
    script.wait(0.2)
    carried = data.xpos[body] - script.index.tcp_pose(data)[:3, 3]
    assert np.linalg.norm(carried) < 0.002  # still between the pads, where it was grasped
    place = goal + np.array((0.0, 0.0, 0.0005))
    script.line(goal + above, place, grasp_yaw, 1.0)
    script.wait(0.3)
    script.wait(0.6, opening_m=mjcf.GRIPPER_OPENING_MAX_M)
    script.line(place, goal + above, grasp_yaw, 1.0)
    script.wait(1.0)

    assert script.max_joint_step_rad < 0.05  # no IK branch switch along the way
    position, R = data.xpos[body], data.xmat[body].reshape(3, 3)
    assert np.linalg.norm(position[:2] - goal[:2]) < 0.002
    assert math.degrees(math.acos(min(1.0, R[2, 2]))) < 2.0
    assert position[2] == pytest.approx(size / 2, abs=0.001)


def test_held_cube_stays_in_the_fingers_through_hard_motion():
    """Fast swings between two points 0.45 m up, with random kicks of the rate reference:
    the squeezed cube must neither slip out nor be launched by an unconverged contact solve."""
    yaw = 0.3
    scene = make_scene("shake", cubes=[scene_module.CubeSpec("cube_00", 10, 0.45, -0.15, yaw, 0)])
    model, data = mjcf.load_world(scene)
    script = _Script(model, data)
    body = model.body("cube_00").id
    dof = model.jnt_dofadr[model.body("cube_00").jntadr[0]]
    grasp_yaw = yaw + math.pi
    start = np.array((0.45, -0.15, scene.cube_size_m / 2))
    goal = start + np.array((0.0, 0.3, 0.0))
    high = np.array((0.0, 0.0, 0.43))
    script.joint_move(script.kinematics.ik_down(*(start + (0, 0, 0.1)), grasp_yaw,
                                                seed_q=script.index.arm_q(data))[0], 2.0)
    script.line(start + (0, 0, 0.1), start, grasp_yaw, 0.8)
    script.wait(0.5, opening_m=0.0)
    script.line(start, start + high, grasp_yaw, 1.0)
    rng = np.random.default_rng(0)
    max_spin = 0.0
    for swing in range(4):
        q_from = script.index.arm_q(data)
        target = (goal if swing % 2 == 0 else start) + high
        q_to = script.kinematics.ik_down(*target, grasp_yaw, seed_q=q_from)[0]
        duration, t0 = min_jerk_duration(q_to - q_from), data.time
        while data.time < t0 + duration + 0.2:
            q_ref, dq_ref = min_jerk(q_from, q_to, duration, data.time + model.opt.timestep - t0)
            if rng.random() < 0.02:
                dq_ref = dq_ref + rng.normal(0.0, 0.3, 6)
            script.index.set_arm_command(data, q_ref, dq_ref)
            mujoco.mj_step(model, data)
            max_spin = max(max_spin, float(np.max(np.abs(data.qvel[dof + 3:dof + 6]))))
    assert max_spin < 5.0  # rad/s; the gripper itself turns at less than 1 rad/s here
    assert np.linalg.norm(data.xpos[body] - script.index.tcp_pose(data)[:3, 3]) < 0.003


# --------------------------------------------------------------------------- world
def test_ten_layer_tower_stands():
    cubes = [scene_module.CubeSpec(f"cube_{k:02d}", 10 + k % 3, 0.45, 0.0, 0.2 + 0.01 * k, k)
             for k in range(10)]
    model, data = mjcf.load_world(make_scene("tower", cubes=cubes))
    top = model.body("cube_09").id
    start = data.xpos[top].copy()
    while data.time < 2.0:
        mujoco.mj_step(model, data)
    assert np.linalg.norm(data.xpos[top] - start) < 0.001


def test_world_contents(tmp_path):
    box = scene_module.BoxSpec(0, 0.33, -0.33, -1.2)
    cubes = [scene_module.CubeSpec("cube_00", 10, 0.45, 0.1, 0.5, 0),
             scene_module.CubeSpec("cube_01", 11, 0.45, 0.1, 0.5, 1)]
    scene = make_scene("contents", cubes=cubes, boxes=[box])
    xml = mjcf.world_mjcf(scene, str(tmp_path))
    pngs = sorted(p.name for p in tmp_path.iterdir())
    assert len(pngs) == 18 and all(name.endswith(".png") for name in pngs)
    model = mujoco.MjModel.from_xml_string(xml)
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, 0)
    mujoco.mj_forward(model, data)

    table = model.geom(mjcf.TABLE_GEOM_NAME)
    assert table.pos[2] + table.size[2] == pytest.approx(0.0)
    for g in range(model.ngeom):
        if model.geom(g).name.startswith("cage_post"):
            assert np.hypot(*model.geom_pos[g][:2]) > mjcf.WORKSPACE_RADIUS_M + 0.2
    for cube in cubes:
        body = model.body(cube.name)
        assert model.body_mass[body.id] == pytest.approx(scene.cube_mass_kg)
        assert model.geom(cube.name).size == pytest.approx([scene.cube_size_m / 2] * 3)
        assert model.jnt_type[body.jntadr[0]] == mujoco.mjtJoint.mjJNT_FREE
        assert data.xpos[body.id] == pytest.approx(scene.cube_center(cube))
    box_body = model.body("box_0")
    assert box_body.jntnum[0] == 0 and box_body.geomnum[0] == 6  # floor, 4 walls, marker tab
    p_marker, R_marker = scene_module.box_marker_pose(scene, box)
    tab = model.geom("box_0_marker").id
    R_tab = data.geom_xmat[tab].reshape(3, 3)
    top_face = data.geom_xpos[tab] + R_tab @ (0, 0, model.geom_size[tab][2])
    assert top_face == pytest.approx(p_marker, abs=1e-9)
    assert data.geom_xmat[tab].reshape(3, 3) == pytest.approx(R_marker, abs=1e-9)
    camera = model.camera(mjcf.CAMERA_NAME)
    assert camera.fovy[0] == pytest.approx(scene.camera.fovy_deg)
    assert tuple(model.cam_resolution[camera.id]) == (scene.camera.width_px, scene.camera.height_px)
    assert model.cam_mode[camera.id] == mujoco.mjtCamLight.mjCAMLIGHT_FIXED
    assert model.vis.global_.offwidth >= scene.camera.width_px
    assert model.vis.global_.offheight >= scene.camera.height_px

    with pytest.raises(ValueError, match="asset_dir"):
        mjcf.world_mjcf(scene, str(tmp_path / "missing"))
    with pytest.raises(ValueError, match="dictionary"):
        mjcf.world_mjcf(dataclasses.replace(scene, dictionary="DICT_NOPE"), str(tmp_path))


def test_camera_follows_the_pinhole_model():
    """Small unlit spheres drawn at known points appear where K and T_base_camera put them."""
    for camera in (top_view_camera(),
                   scene_module.CameraSpec((1.0, 0.3, 1.2), (0.4, 0.0, 0.0), 640, 400, 55.0)):
        scene = make_scene("pinhole", camera=camera)
        K = mjcf.camera_intrinsics(scene)
        f = 0.5 * camera.height_px / math.tan(math.radians(camera.fovy_deg) / 2)
        assert K == pytest.approx(np.array(((f, 0, (camera.width_px - 1) / 2),
                                            (0, f, (camera.height_px - 1) / 2), (0, 0, 1))))
        T = mjcf.camera_pose(scene)
        assert T[:3, 3] == pytest.approx(camera.position_m)
        forward = np.subtract(camera.look_at_m, camera.position_m)
        assert T[:3, 2] == pytest.approx(forward / np.linalg.norm(forward))
        assert T[2, 1] < 0.0  # optical y (image down) points down in the world

        model, data = mjcf.load_world(scene)
        park_arm(model, data, mjcf.RobotIndex.from_model(model))
        points = np.array(((0.45, 0.0, 0.0), (0.3, 0.2, 0.05), (0.6, -0.25, 0.1),
                           (0.5, 0.3, 0.0), (0.25, -0.1, 0.2)))
        renderer = mujoco.Renderer(model, camera.height_px, camera.width_px)
        renderer.update_scene(data, camera=mjcf.CAMERA_NAME)
        for p in points:
            geom = renderer.scene.geoms[renderer.scene.ngeom]
            renderer.scene.ngeom += 1
            mujoco.mjv_initGeom(geom, mujoco.mjtGeom.mjGEOM_SPHERE, np.array((0.006, 0, 0)), p,
                                np.eye(3).ravel(), np.array((1, 0, 0, 1), dtype=np.float32))
            geom.emission = 1.0
        image = renderer.render().astype(int)
        renderer.close()
        red = (image[:, :, 0] > 200) & (image[:, :, 1] < 60) & (image[:, :, 2] < 60)
        count, labels = cv2.connectedComponents(red.astype(np.uint8))
        centroids = np.array([np.argwhere(labels == k).mean(axis=0)[::-1] for k in range(1, count)])
        assert len(centroids) == len(points)
        residuals = []
        for uv in project(scene, points):
            nearest = centroids[np.argmin(np.linalg.norm(centroids - uv, axis=1))]
            residuals.append(nearest - uv)
        residuals = np.array(residuals)
        assert np.max(np.linalg.norm(residuals, axis=1)) < 0.3
        # No half-pixel bias: a principal point at (width / 2, height / 2) in OpenCV's pixel
        # convention would shift every residual by about -0.5 px in u and v.
        assert np.all(np.abs(residuals.mean(axis=0)) < 0.15)


def test_cube_top_marker_is_detected_with_its_id_and_yaw():
    yaws = (0.0, 0.4, 1.2, -0.7, 2.5, -3.0)
    cubes = [scene_module.CubeSpec(f"cube_{i:02d}", 10 + i, 0.35 + 0.1 * (i % 3),
                                   -0.08 + 0.16 * (i // 3), yaw, 0) for i, yaw in enumerate(yaws)]
    scene = make_scene("markers", cubes=cubes, camera=top_view_camera())
    model, data = mjcf.load_world(scene)
    park_arm(model, data, mjcf.RobotIndex.from_model(model))
    found = detect(render(model, data, scene), scene.dictionary)
    assert set(found) == {c.marker_id for c in cubes}
    for cube in cubes:
        position, rotation = scene_module.cube_top_marker_pose(scene, cube)
        assert rotation[:, 0] == pytest.approx((math.cos(cube.yaw_rad), math.sin(cube.yaw_rad), 0.0))
        expected = project(scene, marker_corners_base(position, rotation, scene.cube_marker_size_m))
        corners = found[cube.marker_id]
        assert np.max(np.linalg.norm(corners - expected, axis=1)) < 1.5
        # The marker's x axis (corner 0 -> corner 1) is the cube's yaw direction in the image.
        x_image = corners[1] - corners[0]
        x_expected = expected[1] - expected[0]
        cos_angle = x_image @ x_expected / np.linalg.norm(x_image) / np.linalg.norm(x_expected)
        assert cos_angle > math.cos(math.radians(3.0))


def test_cube_side_markers_stand_upright():
    camera = scene_module.CameraSpec((0.75, 0.0, 0.025), (0.45, 0.0, 0.02), 320, 240, 20.0)
    for k, yaw in enumerate((0.0, math.pi / 2, math.pi, -math.pi / 2)):
        scene = make_scene("side", camera=camera,
                           cubes=[scene_module.CubeSpec("cube_00", 20 + k, 0.45, 0.0, yaw, 0)])
        model, data = mjcf.load_world(scene)
        found = detect(render(model, data, scene), scene.dictionary)
        assert set(found) == {20 + k}
        x_image = found[20 + k][1] - found[20 + k][0]
        assert x_image[0] > 0 and abs(x_image[1]) < 0.05 * abs(x_image[0])  # marker x: right


def test_box_marker_is_detected_where_box_marker_pose_says():
    box = scene_module.BoxSpec(3, 0.50, 0.05, 0.4)
    scene = make_scene("box", boxes=[box], camera=top_view_camera())
    model, data = mjcf.load_world(scene)
    park_arm(model, data, mjcf.RobotIndex.from_model(model))
    found = detect(render(model, data, scene), scene.dictionary)
    assert set(found) == {3}
    expected = project(scene, marker_corners_base(*scene_module.box_marker_pose(scene, box),
                                                  scene.box_marker_size_m))
    assert np.max(np.linalg.norm(found[3] - expected, axis=1)) < 1.5


def test_default_scene_renders_at_full_resolution_and_shows_every_box():
    scene = scene_module.load_scene(REPO_ROOT / "config" / "scenes" / "default.yaml")
    model, data = mjcf.load_world(scene)
    park_arm(model, data, mjcf.RobotIndex.from_model(model))
    image = render(model, data, scene)
    assert image.shape == (scene.camera.height_px, scene.camera.width_px, 3)
    found = detect(image, scene.dictionary)
    assert {b.marker_id for b in scene.boxes} <= set(found)
    assert set(found) - {b.marker_id for b in scene.boxes} <= {c.marker_id for c in scene.cubes}
    # The topmost cube of every stack shows its marker.
    tops = {}
    for cube in scene.cubes:
        key = (round(cube.x_m, 2), round(cube.y_m, 2))
        if key not in tops or cube.layer > tops[key].layer:
            tops[key] = cube
    assert {c.marker_id for c in tops.values()} <= set(found)
