"""As a user would: `ros2 run` a node of each package, `ros2 topic echo --once` its topic."""
import subprocess
from pathlib import Path

import numpy as np
import pytest
from ros_procs import start_ros2_run, stop


def _echo(topic, env, extra=(), timeout=60):
    out = subprocess.run(["ros2", "topic", "echo", topic, "--once", *extra], env=env, capture_output=True,
                         text=True, timeout=timeout)
    assert out.returncode == 0, out.stderr
    return out.stdout


ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture
def env(ros_env):
    e = dict(ros_env)
    assert e["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
    return e


def test_robot_node_status(env, repo_root):
    proc = start_ros2_run(["cube_sorter_robot", "robot_node", "--ros-args", "-p",
                   f"scene_file:={repo_root / 'config/scenes/small.yaml'}"], env)
    try:
        text = _echo("/robot/status", env)
        assert "state_name: idle" in text and "backend: mujoco" in text and text.rstrip().endswith("---")
        text = _echo("/joint_states", env, ["--field", "name"])
        assert "'joint_1'" in text and "'gripper'" in text  # ros2cli prints a non-message field as Python does
    finally:
        log = stop(proc)
    assert proc.returncode == 0, log
    assert "Traceback" not in log


def test_camera_node_files(env, tmp_path):
    import cv2

    from cube_sorter_vision.camera_info import pinhole_intrinsics, save_camera_info

    cv2.imwrite(str(tmp_path / "a.png"), np.zeros((30, 40, 3), np.uint8))
    info = save_camera_info(pinhole_intrinsics(40, 30, 50.0, "demo"), tmp_path / "c.yaml")
    proc = start_ros2_run(["cube_sorter_vision", "camera_node", "--ros-args", "-p", "backend:=files",
                   "-p", f"files:={tmp_path}", "-p", f"camera_info_file:={info}", "-p", "rate_hz:=5.0"], env)
    try:
        text = _echo("/camera/camera_info", env)
        assert "width: 40" in text and "height: 30" in text and "frame_id: camera_optical_frame" in text
        assert "distortion_model: plumb_bob" in text
    finally:
        log = stop(proc)
    assert proc.returncode == 0, log


def test_planner_node_plans_published_markers(env, repo_root):
    from cube_sorter_robot.scene import box_marker_pose, load_scene

    scene_file = repo_root / "config/scenes/small.yaml"
    scene = load_scene(scene_file)
    proc = start_ros2_run(["cube_sorter_planner", "planner_node", "--ros-args", "-p",
                           f"cell_file:={repo_root / 'config/cell.yaml'}"], env)
    try:
        markers = []
        for box in scene.boxes:
            p, _ = box_marker_pose(scene, box)
            markers.append(f"{{marker_id: {box.marker_id}, kind: 1, layer: -1, pose: {{position: "
                           f"{{x: {p[0]}, y: {p[1]}, z: {p[2]}}}}}}}")
        markers.append("{marker_id: 10, kind: 0, layer: 0, pose: {position: {x: 0.45, y: 0.02, z: 0.02}}}")
        yaml_msg = "{header: {frame_id: base_link}, markers: [" + ", ".join(markers) + "]}"
        pub = subprocess.run(["ros2", "topic", "pub", "--once", "/vision/markers",
                              "cube_sorter_interfaces/msg/MarkerArray", yaml_msg],
                             env=env, capture_output=True, text=True, timeout=60)
        assert pub.returncode == 0, pub.stderr
        text = _echo("/planner/pick_list", env)
        assert "cube_marker_id: 10" in text and "working_layer: 0" in text and "grasp_axis:" in text
    finally:
        log = stop(proc)
    assert proc.returncode == 0, log


@pytest.mark.parametrize("node, args, named", [
    (("cube_sorter_planner", "coordinator_node"), ["-p", "speed_scale:=-1.0"], "speed_scale"),
    (("cube_sorter_planner", "coordinator_node"), ["-p", "photo_timeout_s:=-5.0"], "photo_timeout_s"),
    (("cube_sorter_planner", "coordinator_node"), ["-p", "report_dir:=/proc/no/such/dir"], "report_dir"),
    (("cube_sorter_planner", "planner_node"), ["-p", "slot_layers:=7"], "slot_layers"),
    # a scene file is no cell file: the nodes outside the simulator refuse to read where boxes stand
    (("cube_sorter_planner", "coordinator_node"), ["-p", f"cell_file:={ROOT / 'config/scenes/small.yaml'}"],
     "boxes: a cell file holds no box positions"),
    (("cube_sorter_planner", "planner_node"), ["-p", f"cell_file:={ROOT / 'config/scenes/small.yaml'}"],
     "boxes: a cell file"),
    (("cube_sorter_vision", "marker_detector_node"), ["-p", f"cell_file:={ROOT / 'config/no-such-cell.yaml'}"],
     "cannot read the cell file"),
])
def test_a_bad_parameter_at_start_is_one_line_and_exit_1(env, node, args, named):
    out = subprocess.run(["ros2", "run", *node, "--ros-args", *args], env=env, capture_output=True, text=True,
                         timeout=60)
    assert out.returncode == 1, out.stderr
    lines = [line for line in out.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and named in lines[0] and node[1] in lines[0], out.stderr
    assert "Traceback" not in out.stderr + out.stdout
