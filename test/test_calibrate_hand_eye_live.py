"""calibrate_hand_eye --live as a user runs it: robot_node (mujoco) and camera_node (sim) started
with `ros2 run`, the calibration driving them through the ROS graph: it picks a real cube off
the table (held by contact and friction), shows one of its faces to the camera in 15 poses and
solves A X = Y B. Judged against the simulated camera's true pose; the processes get the
test's ROS_DOMAIN_ID and stay on loopback (conftest)."""
import math
import subprocess
import sys
import time

import numpy as np
import pytest
import yaml

from cube_sorter_vision import hand_eye_calibration as he
from cube_sorter_vision.hand_eye import load_hand_eye, save_hand_eye
from ros_procs import start_ros2_run, stop

#: One cube on the table within reach and in view, and the one box the schema needs, away
#: from the calibration region (x 0.30..0.58, |y| <= 0.25).
SCENE = {
    "name": "calibration_one_cube",
    "dictionary": "DICT_4X4_50",
    "cube": {"size": 0.04, "marker_size": 0.03},
    "box": {"inner_size": [0.14, 0.14], "wall_height": 0.05, "marker_size": 0.05},
    "box_marker_ids": [0, 1, 2, 3],
    "boxes": [{"marker_id": 0, "x": 0.45, "y": -0.45, "yaw": -1.5708}],
    "cubes": [{"marker_id": 10, "x": 0.45, "y": 0.05, "yaw": 0.3}],
}
#: What the test accepts against the truth. Issue 4 asks 0.5 mm / 0.05 deg, and the same
#: images with the cube rigidly at the TCP (--sim) give 0.06 mm / 0.003 deg. Here the cube is
#: grasped: in the MuJoCo model it slides along the finger pads while the arm moves (the tool
#: prints it from /sim/world_state: 1.1 to 1.8 mm over a run at the default 10 % speed, more
#: at higher speeds; the solve assumes a constant T_flange_marker), which gave 1.2 to 1.8 mm
#: and 0.05 to 0.09 deg in repeated runs. A wrong face, a wrong joint-state pairing or the
#: rough guess leaking into the result would give centimetres and degrees.
MAX_TRANSLATION_MM = 3.0
MAX_ROTATION_DEG = 0.2


def _rough_guess(truth: np.ndarray) -> np.ndarray:
    """The true camera pose moved by 2.5 cm and turned by 2 deg: the planning guess."""
    import cv2

    T = truth.copy()
    T[:3, 3] += (0.02, -0.01, 0.01)
    T[:3, :3] = cv2.Rodrigues(np.radians([1.2, -1.0, 1.2]))[0] @ T[:3, :3]
    return T


def _wait_for_robot_status(executor, spin_until, timeout_s: float = 60.0) -> None:
    import rclpy
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    from cube_sorter_interfaces.msg import RobotStatus

    probe = rclpy.create_node("probe_status", context=executor.context)
    executor.add_node(probe)
    got = []
    probe.create_subscription(RobotStatus, "robot/status", got.append, QoSProfile(
        depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL, reliability=ReliabilityPolicy.RELIABLE))
    assert spin_until(executor, lambda: bool(got), timeout_s), "robot_node did not start"


def _wait_for_service(executor, spin_until, name: str, timeout_s: float = 60.0) -> None:
    from std_srvs.srv import Trigger

    probe = next(iter(executor.get_nodes()))
    client = probe.create_client(Trigger, name)
    assert spin_until(executor, client.service_is_ready, timeout_s), f"{name} did not appear"


def _cube_on_the_table(executor, spin_until, timeout_s: float = 30.0):
    """(x, y, z, gripper opening) from /sim/world_state once the cube rests."""
    import rclpy

    from cube_sorter_interfaces.msg import WorldState

    probe = rclpy.create_node("probe_world", context=executor.context)
    executor.add_node(probe)
    states = []
    probe.create_subscription(WorldState, "sim/world_state", states.append, 10)
    assert spin_until(executor, lambda: len(states) >= 3, timeout_s), "no /sim/world_state"
    ws = states[-1]
    p = ws.cubes[0].pose.position
    return p.x, p.y, p.z, ws.gripper_opening_m


@pytest.mark.parametrize("args", [["--live", "--pick-yaw", "0.3"], ["--sim", "--pick", "0.4", "0.0"],
                                  ["--live", "--pick", "0.4"], ["--live", "--speed-scale", "1.5"],
                                  ["--live", "--pick", "0.4", "nan"], ["--live", "--pick-free", "--pick", "0.4", "0.0"],
                                  ["--sim", "--pick-free"]])
def test_live_bad_arguments_exit_2(args, ros_env):
    run = subprocess.run([sys.executable, "-m", "cube_sorter_vision.calibrate_hand_eye", *args], env=ros_env,
                         capture_output=True, text=True, timeout=60, stdin=subprocess.DEVNULL)
    assert run.returncode == 2, run.stderr
    assert "usage:" in run.stderr and "Traceback" not in run.stderr


def test_live_without_robot_node_exits_1_naming_it(ros_env, tmp_path):
    out = tmp_path / "he.yaml"
    started = time.monotonic()
    run = subprocess.run(["ros2", "run", "cube_sorter_vision", "calibrate_hand_eye", "--live", "--no-prompt",
                          "--pick", "0.45", "0.05", "--out", str(out)],
                         env=ros_env, capture_output=True, text=True, timeout=60, stdin=subprocess.DEVNULL)
    elapsed = time.monotonic() - started
    assert run.returncode == 1, run.stdout + run.stderr
    assert "robot_node" in run.stderr and "ros2 run cube_sorter_robot robot_node" in run.stderr, run.stderr
    assert "Traceback" not in run.stderr and run.stderr.strip().count("\n") == 0, run.stderr
    assert elapsed < 20.0, f"took {elapsed:.1f} s"   # the default --connect-timeout is 5 s
    assert not out.exists()


@pytest.mark.slow
def test_live_calibration_on_the_simulated_cell(repo_root, ros_env, tmp_path, executor, spin_until):
    scene = tmp_path / "scene.yaml"
    scene.write_text(yaml.safe_dump(SCENE, sort_keys=False))
    truth = load_hand_eye(repo_root / "config/hand_eye/sim_default.yaml")
    guess_file = save_hand_eye(_rough_guess(truth), tmp_path / "guess.yaml", "the truth, moved 2.5 cm, turned 2 deg")
    guess_t, guess_r = he.pose_error(load_hand_eye(guess_file), truth)
    out = tmp_path / "he.yaml"
    logs = {name: open(tmp_path / f"{name}.log", "w") for name in ("robot", "camera")}
    procs = []
    try:
        procs.append(start_ros2_run(["cube_sorter_robot", "robot_node", "--ros-args", "-p", f"scene_file:={scene}",
                             "-p", "real_time_factor:=0.0"], ros_env, logs["robot"]))
        procs.append(start_ros2_run(["cube_sorter_vision", "camera_node", "--ros-args", "-p", "backend:=sim",
                             "-p", f"scene_file:={scene}", "-p", "rate_hz:=0.0", "-p", "reliable:=true"],
                            ros_env, logs["camera"]))
        started = time.monotonic()
        run = subprocess.run(["ros2", "run", "cube_sorter_vision", "calibrate_hand_eye", "--live", "--no-prompt",
                              "--pick", "0.45", "0.05", "--poses", "15", "--scene", str(scene),
                              "--hand-eye-guess", str(guess_file), "--out", str(out), "--connect-timeout", "30",
                              "--put-back"],
                             env=ros_env, capture_output=True, text=True, timeout=240, stdin=subprocess.DEVNULL)
        wall_s = time.monotonic() - started
        cube_after = _cube_on_the_table(executor, spin_until) if run.returncode == 0 else None
    finally:
        for proc in procs:
            stop(proc)
        for log in logs.values():
            log.close()
    text = run.stdout + run.stderr
    node_logs = "\n".join((tmp_path / f"{n}.log").read_text()[-2000:] for n in logs)
    assert run.returncode == 0, text[-4000:] + "\n" + node_logs
    assert "Traceback" not in text
    # the cube was picked and held: the fingers stopped on its faces, not closed on nothing
    assert "grip check after the lift: the fingers hold" in run.stdout
    progress = [line for line in run.stdout.splitlines() if line.startswith(("pose ", "extra pose "))]
    assert sum(line.startswith("pose ") for line in progress) == 15, run.stdout
    assert sum(": seen: " in line for line in progress) >= 15, run.stdout
    # the result: solved from the images and the joint states only, far better than the guess
    doc = yaml.safe_load(out.read_text())
    assert doc["source"].startswith("calibrate_hand_eye --live, robot_node backend mujoco")
    assert len(doc["samples"]) >= 15
    t_err, r_err = he.pose_error(load_hand_eye(out), truth)
    print(f"live hand-eye: {t_err * 1000:.3f} mm, {r_err:.4f} deg from the truth (the guess: "
          f"{guess_t * 1000:.1f} mm, {guess_r:.2f} deg); {wall_s:.1f} s wall")
    assert t_err * 1000 < MAX_TRANSLATION_MM and r_err < MAX_ROTATION_DEG, run.stdout[-3000:]
    # the tool reports the same comparison, and how far the cube slid in the grip
    assert "T_base_camera against the true camera pose" in run.stdout
    assert "the held cube in the gripper over the samples (simulator): moved up to" in run.stdout
    # --put-back: the simulator has the cube lying where it was picked, the fingers open
    x, y, z, opening = cube_after
    assert math.hypot(x - 0.45, y - 0.05) < 0.005 and abs(z - 0.02) < 0.002, cube_after
    assert opening > 0.05, cube_after


@pytest.mark.slow
def test_live_failures_name_the_cause(ros_env, tmp_path, ros_context, executor, spin_until):
    """No camera; a robot_node slower than asked (the trajectory is refused); a grasp that
    closes on nothing: each ends with exit 1 and one line that says what is wrong."""
    scene = tmp_path / "scene.yaml"
    scene.write_text(yaml.safe_dump(SCENE, sort_keys=False))
    base = ["ros2", "run", "cube_sorter_vision", "calibrate_hand_eye", "--live", "--no-prompt", "--scene", str(scene),
            "--out", str(tmp_path / "he.yaml"), "--connect-timeout", "10"]

    def calibrate(*extra):
        run = subprocess.run([*base, *extra], env=ros_env, capture_output=True, text=True, timeout=120,
                             stdin=subprocess.DEVNULL)
        assert run.returncode == 1, run.stdout + run.stderr
        assert "Traceback" not in run.stderr and run.stderr.strip().count("\n") == 0, run.stderr
        return run.stderr

    logs = {name: open(tmp_path / f"{name}.log", "w") for name in ("robot", "camera")}
    procs = []
    try:
        # robot_node allows 5 % of the arm's speed, the calibration asks for 10 %
        procs.append(start_ros2_run(["cube_sorter_robot", "robot_node", "--ros-args", "-p", f"scene_file:={scene}",
                             "-p", "real_time_factor:=0.0", "-p", "speed_scale:=0.05"], ros_env, logs["robot"]))
        _wait_for_robot_status(executor, spin_until)
        err = calibrate("--pick", "0.45", "0.05")
        assert "camera_node" in err and "ros2 run cube_sorter_vision camera_node" in err, err
        procs.append(start_ros2_run(["cube_sorter_vision", "camera_node", "--ros-args", "-p", "backend:=sim",
                             "-p", f"scene_file:={scene}", "-p", "rate_hz:=0.0", "-p", "reliable:=true"],
                            ros_env, logs["camera"]))
        _wait_for_service(executor, spin_until, "camera/trigger")
        err = calibrate("--pick", "0.45", "0.05")
        assert "robot_node refused the photo move" in err and "over its limit" in err, err
        # an empty place on the table: the fingers close on nothing
        err = calibrate("--pick", "0.40", "-0.12", "--pick-yaw", "0.0", "--marker-id", "10", "--speed-scale", "0.05")
        assert "grip check after closing" in err and "holds nothing" in err, err
    finally:
        for proc in procs:
            stop(proc)
        for log in logs.values():
            log.close()
    assert not (tmp_path / "he.yaml").exists()
