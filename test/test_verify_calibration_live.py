"""verify_calibration --live as a user runs it: robot_node (mujoco), camera_node (sim) and
marker_detector_node started with `ros2 run` with the simulated camera's true calibration;
the tool moves a real cube (held by contact and friction) to three places through the ROS
graph and compares what vision/markers says with where the robot put it. The maths of
verify.py is tested here too, without ROS. Processes get the test's ROS_DOMAIN_ID and stay
on loopback (conftest)."""
import json
import math
import subprocess
import sys
import time

import cv2
import numpy as np
import pytest
import yaml

from cube_sorter_robot.cell import cell_of_scene, save_cell
from cube_sorter_robot.scene import DEFAULT_CAMERA, load_scene
from cube_sorter_vision import verify
from cube_sorter_vision.verify import CubePose, PlaceCheck
from ros_procs import ros2_nodes
from test_calibrate_hand_eye_live import _cube_on_the_table   # the scene's first cube

#: Three cubes (check C has three pairs) and one box, in reach and in view. The moved cube's
#: yaw keeps its places' yaws (0.5 +- 0.3 rad) away from the image axes: a marker whose edges
#: run along the pixel rows (yaw a multiple of 90 deg) is measured worse by the detector in
#: these renders (up to 0.3 deg and 2.6 mm of height from its size, 0.1 mm in xy).
SCENE = {
    "name": "verify_three_cubes",
    "dictionary": "DICT_4X4_50",
    "cube": {"size": 0.04, "marker_size": 0.03},
    "box": {"inner_size": [0.14, 0.14], "wall_height": 0.05, "marker_size": 0.05},
    "box_marker_ids": [0, 1, 2, 3],
    "boxes": [{"marker_id": 0, "x": 0.45, "y": -0.45, "yaw": -1.5708}],
    "cubes": [{"marker_id": 10, "x": 0.45, "y": 0.05, "yaw": 0.5},
              {"marker_id": 11, "x": 0.36, "y": -0.18, "yaw": -0.2},
              {"marker_id": 12, "x": 0.52, "y": 0.24, "yaw": 0.5}],
}
#: What the test accepts, measured: five runs of this scene (default speed 0.5, three places)
#: gave place errors of 0.69 mm mean and 1.14 mm max in xy, 0.19 mm max in z (marker size),
#: 0.04 deg max in yaw; relative motions 1.0 mm / 0.03 deg max; the detection alone is 0.01 mm
#: from the simulator, so the place error is how the cube lands (it slides a little in the
#: grip while carried; 1.6 mm mean at speed 0.95). A wrong commanded place or face would give
#: centimetres or 90 degrees.
MAX_PLACE_XY_MEAN_MM = 1.5
MAX_PLACE_XY_MM = 2.5
MAX_PLACE_Z_MM = 1.0
MAX_YAW_DEG = 0.3
MAX_RELATIVE_MM = 2.5
MAX_DISTANCE_MM = 0.2


def _tool(*args) -> list[str]:
    return ["ros2", "run", "cube_sorter_vision", "verify_calibration", *args]


# =========================================================================== verify.py, no ROS
def test_free_places_keep_clear_and_spread_out():
    grid = verify.Grid(0.40, 0.55, 0.05, -40.0, 40.0, 10.0)
    cubes = [(0.45, 0.05), (0.36, -0.18)]
    boxes = [(0.45, -0.45)]
    places = verify.free_places(grid, cubes, boxes, (0.45, 0.05), 0.08, 0.16)
    points = grid.points_m()
    expected = {tuple(np.round(p, 9)) for p in points
                if min(math.dist(p, c) for c in cubes) >= 0.08 and math.dist(p, boxes[0]) >= 0.16}
    assert {tuple(np.round(p, 9)) for p in places} == expected and len(places) == len(expected) > 10
    # first the nearest to the cube, then always the place farthest from all listed before
    assert places[0] == min(places, key=lambda p: math.dist(p, (0.45, 0.05)))
    for k in range(1, 4):
        gap = min(math.dist(places[k], q) for q in places[:k])
        assert all(gap >= min(math.dist(p, q) for q in places[:k]) - 1e-12 for p in places[k:])
    assert verify.free_places(grid, points, [], (0.45, 0.05)) == []


@pytest.mark.parametrize("values", [(0.5, 0.4, 0.05, -40, 40, 10), (0.4, 0.5, 0.0, -40, 40, 10),
                                    (0.4, 0.5, 0.05, -200, 40, 10), (0.4, math.nan, 0.05, -40, 40, 10)])
def test_bad_grid_is_refused(values):
    with pytest.raises(ValueError, match="grid"):
        verify.Grid(*values)


@pytest.mark.parametrize("distortion", [np.zeros(5), np.array([-0.12, 0.05, 0.001, -0.002, 0.0])])
def test_marker_height_from_its_apparent_size(distortion):
    T_base_camera = DEFAULT_CAMERA.T_base_optical()
    K = DEFAULT_CAMERA.camera_matrix()
    for x, y, z_top, yaw in ((0.40, 0.10, 0.04, 0.3), (0.55, -0.25, 0.28, -1.0), (0.30, 0.30, 0.0, 2.0)):
        h = 0.015
        local = np.array([[-h, h, 0.0], [h, h, 0.0], [h, -h, 0.0], [-h, -h, 0.0]])
        c, s = math.cos(yaw), math.sin(yaw)
        corners_base = local @ np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]).T + (x, y, z_top)
        T_camera_base = np.linalg.inv(T_base_camera)
        in_camera = corners_base @ T_camera_base[:3, :3].T + T_camera_base[:3, 3]
        px, _ = cv2.projectPoints(in_camera, np.zeros(3), np.zeros(3), K, distortion)
        z = verify.marker_top_height_m(px.reshape(4, 2), K, distortion, T_base_camera, 0.03)
        assert z == pytest.approx(z_top, abs=1e-6)
        # a marker taken as larger than it is looks nearer the camera: higher
        assert verify.marker_top_height_m(px.reshape(4, 2), K, distortion, T_base_camera, 0.031) < z


def _place(index, commanded_xy, commanded_yaw, measured_xy=None, measured_yaw=None):
    commanded = CubePose(10, (*commanded_xy, 0.02), commanded_yaw)
    measured = None if measured_xy is None else CubePose(10, (*measured_xy, 0.02), measured_yaw)
    return PlaceCheck(index, commanded, measured, 0.0205 if measured is not None else None)


def test_place_and_relative_errors():
    # the camera sees everything 1 % too far from the base axis and turned by 0.2 deg
    scale, turn = 1.01, math.radians(0.2)
    R = np.array([[math.cos(turn), -math.sin(turn)], [math.sin(turn), math.cos(turn)]])
    commanded = [((0.50, 0.10), 0.6), ((0.40, -0.20), 0.2), ((0.35, 0.25), 0.6), ((0.55, 0.0), 0.2)]
    places = [_place(k + 1, xy, yaw, tuple(scale * R @ xy), yaw + turn) for k, (xy, yaw) in enumerate(commanded)]
    places[2] = _place(3, *commanded[2])   # not seen
    a = places[0]
    assert a.error_xy_m == pytest.approx(np.linalg.norm(scale * R @ (0.5, 0.1) - (0.5, 0.1)))
    assert a.error_z_m == pytest.approx(0.0005) and a.error_z_published_m == 0.0
    assert math.degrees(a.error_yaw_rad) == pytest.approx(0.2)
    rel = verify.relative_checks(places)
    assert [(r.from_index, r.to_index) for r in rel] == [(1, 2), (2, 4)]   # around the unseen place
    for r, (i, j) in zip(rel, [(0, 1), (1, 3)]):
        d = np.subtract(commanded[j][0], commanded[i][0])
        assert r.error_length_m == pytest.approx((scale - 1.0) * np.linalg.norm(d))
        assert r.error_xy_m == pytest.approx(np.linalg.norm(scale * R @ d - d))
        assert r.error_yaw_rad == pytest.approx(0.0, abs=1e-12)
    result = verify.Verification(places=places, places_wanted=4)
    assert result.check_problems() == ["check A: 3 of 4 places measured"]
    rows = {what: s for _, what, s in result.rows()}
    assert rows["yaw error [deg]"] == {"n": 3, "mean": pytest.approx(0.2), "max": pytest.approx(0.2)}
    assert rows["length error [mm]"]["n"] == 2
    assert "0.200" in result.table()
    # a yaw error across +-pi is small, not 2 pi
    wrap = _place(1, (0.5, 0.0), math.pi - 0.001, (0.5, 0.0), -math.pi + 0.001)
    assert math.degrees(wrap.error_yaw_rad) == pytest.approx(math.degrees(0.002))


def test_distances_against_a_truth_file(tmp_path):
    scene = tmp_path / "scene.yaml"
    scene.write_text(yaml.safe_dump({**SCENE, "cubes": SCENE["cubes"] + [
        {"marker_id": 11, "x": 0.36, "y": -0.18, "yaw": 0.0, "layer": 1}]}))
    truth = verify.load_reference_cubes(scene, 0.04)
    assert [c.position_m[2] for c in truth] == [0.02, 0.02, 0.02, 0.06]
    seen = [CubePose(12, (0.5203, 0.2401, 0.02)), CubePose(10, (0.4497, 0.0502, 0.02)),
            CubePose(11, (0.3601, -0.1799, 0.06)), CubePose(13, (0.45, 0.05, 0.02)),   # no such id
            CubePose(10, (0.30, 0.30, 0.02))]                                           # too far
    matches = verify.match_cubes(seen, truth, 0.02)
    assert [(s.marker_id, t.position_m) for s, t in matches] == [
        (12, (0.52, 0.24, 0.02)), (10, (0.45, 0.05, 0.02)), (11, (0.36, -0.18, 0.06))]
    pairs = verify.distance_checks(matches)
    assert len(pairs) == 3
    for p in pairs:
        assert p.reference_m == pytest.approx(np.linalg.norm(np.subtract(p.a.position_m, p.b.position_m)),
                                              abs=1e-3)
        assert abs(p.error_m) < 1e-3
    bad = tmp_path / "bad.yaml"
    bad.write_text("cubes:\n  - {marker_id: 10, x: 0.4}\n")
    with pytest.raises(ValueError, match=r"cubes\[0\]"):
        verify.load_reference_cubes(bad, 0.04)
    with pytest.raises(ValueError, match="does not exist"):
        verify.load_reference_cubes(tmp_path / "none.yaml", 0.04)


def test_report_round_trip(tmp_path):
    places = [_place(1, (0.5, 0.1), 0.3, (0.5005, 0.1), 0.301), _place(2, (0.4, -0.1), 0.0, (0.4, -0.1002), 0.0)]
    result = verify.Verification(places=places, places_wanted=2, info={"robot_backend": "mujoco"})
    for name, load in (("r.json", json.loads), ("r.yaml", yaml.safe_load)):
        doc = load(verify.write_report(tmp_path / name, result.to_dict()).read_text())
        assert doc["ok"] is True and doc["problems"] == [] and doc["robot_backend"] == "mujoco"
        assert doc["check_a_places"][0]["error_xy_mm"] == pytest.approx(0.5)
        assert doc["check_b_relative"][0]["commanded_mm"] == pytest.approx([-100.0, -200.0])
        assert doc["check_c_distances"] is None and doc["simulator_truth"] is None
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.json", "r.yaml"]   # no temporary left
    with pytest.raises(ValueError, match=r"\.json, \.yaml or \.yml"):
        verify.write_report(tmp_path / "r.txt", {})


# =========================================================================== the command line
@pytest.mark.parametrize("args, says", [
    (["--cube-id", "10"], "--live is required"),
    (["--live"], "--cube-id ID or --pick X Y"),
    (["--live", "--cube-id", "10", "--pick", "0.4", "0.0"], "not allowed with"),
    (["--live", "--cube-id", "10", "--places", "1"], "2 or more"),
    (["--live", "--pick", "0.4", "nan"], "finite"),
    (["--live", "--cube-id", "10", "--grid", "0.5", "0.4", "0.05", "-40", "40", "10"], "grid"),
    (["--live", "--cube-id", "10", "--out", "report.txt"], ".json, .yaml or .yml"),
])
def test_bad_arguments_exit_2(args, says, ros_env):
    run = subprocess.run([sys.executable, "-m", "cube_sorter_vision.verify_calibration", *args], env=ros_env,
                         capture_output=True, text=True, timeout=60, stdin=subprocess.DEVNULL)
    assert run.returncode == 2, run.stderr
    assert "usage:" in run.stderr and says in run.stderr and "Traceback" not in run.stderr


def test_without_robot_node_exits_1_naming_it(ros_env, tmp_path):
    out = tmp_path / "report.json"
    started = time.monotonic()
    run = subprocess.run(_tool("--live", "--cube-id", "10", "--out", str(out), "--connect-timeout", "2"),
                         env=ros_env, capture_output=True, text=True, timeout=60, stdin=subprocess.DEVNULL)
    elapsed = time.monotonic() - started
    assert run.returncode == 1, run.stdout + run.stderr
    assert "robot_node" in run.stderr and "ros2 run cube_sorter_robot robot_node" in run.stderr, run.stderr
    assert "Traceback" not in run.stderr and run.stderr.strip().count("\n") == 0, run.stderr
    assert elapsed < 15.0, f"took {elapsed:.1f} s"
    assert not out.exists()


def test_live_verification_on_the_simulated_cell(repo_root, ros_env, tmp_path, executor, spin_until):
    scene = tmp_path / "scene.yaml"
    scene.write_text(yaml.safe_dump(SCENE, sort_keys=False))
    cell = save_cell(cell_of_scene(load_scene(scene), hand_eye_file=repo_root / "config/hand_eye/sim_default.yaml"),
                     tmp_path / "cell.yaml")          # what the detector (and so the tool) knows: no positions
    out = tmp_path / "report.json"
    nodes = {
        "robot": ["cube_sorter_robot", "robot_node", "--ros-args", "-p", f"scene_file:={scene}",
                  "-p", "real_time_factor:=0.0"],
        "camera": ["cube_sorter_vision", "camera_node", "--ros-args", "-p", "backend:=sim",
                   "-p", f"scene_file:={scene}", "-p", "rate_hz:=0.0", "-p", "reliable:=true", "-p", "encoding:=mono8",
                   "-p", f"camera_info_file:={repo_root / 'config/camera_info/sim_default.yaml'}"],
        "detector": ["cube_sorter_vision", "marker_detector_node", "--ros-args", "-p", f"cell_file:={cell}",
                     "-p", "reliable_images:=true", "-p", "publish_debug_image:=false"],
    }
    with ros2_nodes(nodes, ros_env, tmp_path) as node_logs:
        run = subprocess.run(_tool("--live", "--cube-id", "10", "--places", "3", "--truth", str(scene),
                                   "--out", str(out), "--connect-timeout", "30"),
                             env=ros_env, capture_output=True, text=True, timeout=150, stdin=subprocess.DEVNULL)
        cube_after = _cube_on_the_table(executor, spin_until) if run.returncode == 0 else None
    text = run.stdout + run.stderr
    assert run.returncode == 0, text[-4000:] + "\n" + node_logs()
    assert "Traceback" not in text
    print(run.stdout)
    doc = json.loads(out.read_text())
    assert doc["ok"] is True and doc["problems"] == [] and doc["robot_backend"] == "mujoco"
    assert doc["hand_eye_file"].endswith("config/hand_eye/sim_default.yaml")   # asked from the detector
    places = doc["check_a_places"]
    assert len(places) == 3 and all(p["measured"] is not None for p in places)
    # three different places on free table, away from the other cubes and the box
    xy = [p["commanded"]["position_m"][:2] for p in places]
    others = [(c["x"], c["y"]) for c in SCENE["cubes"]]
    assert all(min(math.dist(q, o) for o in others) >= 0.08 and math.dist(q, (0.45, -0.45)) >= 0.16 for q in xy)
    assert min(math.dist(a, b) for i, a in enumerate(xy) for b in xy[i + 1:]) > 0.08
    # the cube was turned by +-0.3 rad from its 0.5 rad, the robot's yaw is the reference
    assert [p["commanded"]["yaw_deg"] for p in places] == pytest.approx([45.84, 11.46, 45.84], abs=0.5)
    errors_xy = [p["error_xy_mm"] for p in places]
    assert np.mean(errors_xy) < MAX_PLACE_XY_MEAN_MM and max(errors_xy) < MAX_PLACE_XY_MM, errors_xy
    assert max(abs(p["error_z_mm"]) for p in places) < MAX_PLACE_Z_MM, places
    assert all(p["error_z_published_mm"] == 0.0 for p in places)   # on layer 0
    assert max(abs(p["error_yaw_deg"]) for p in places) < MAX_YAW_DEG, places
    # the error is where the simulator has the cube against the commanded place: the tool
    # compares with the robot's place, not with the camera's own measurement
    for p in places:
        assert abs(p["error_xy_mm"] - p["landing_error_xy_mm"]) < 0.1, p
        assert p["detection_error_xy_mm"] < 0.1, p
    relative = doc["check_b_relative"]
    assert len(relative) == 2
    assert all(r["error_xy_mm"] < MAX_RELATIVE_MM and abs(r["error_yaw_deg"]) < MAX_YAW_DEG for r in relative)
    assert all(math.hypot(*r["commanded_mm"]) > 80.0 for r in relative)
    distances = doc["check_c_distances"]
    assert distances["reference"] == "scene.yaml" and len(distances["pairs"]) == 3
    assert all(abs(d["error_mm"]) < MAX_DISTANCE_MM for d in distances["pairs"])
    assert len(doc["simulator_truth"]) == 15 and max(s["error_mm"] for s in doc["simulator_truth"]) < 0.1
    for check in ("A place", "B relative", "C distances", "sim truth"):
        assert check in run.stdout
    # --put-back: the cube lies where it was, the fingers are open
    x, y, z, opening = cube_after
    assert math.hypot(x - 0.45, y - 0.05) < 0.003 and abs(z - 0.02) < 0.002, cube_after
    assert opening > 0.05, cube_after
