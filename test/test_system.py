"""The whole graph, as the main job runs it: every node started with `ros2 run` by sort_cubes.sh
on a small scene (a few cubes, one stack, two boxes); success judged from the simulator's
ground truth (final_state.json), never from what the nodes believe."""
import json
import math
import subprocess

import pytest

from cube_sorter_robot.outcome import judge
from cube_sorter_robot.scene import load_scene


@pytest.mark.slow
def test_sort_cubes_sorts_the_small_scene(repo_root, tmp_path, ros_env):
    report = tmp_path / "report"
    scene_file = repo_root / "config/scenes/small.yaml"
    env = dict(ros_env, CUBE_SORTER_KEEP_DOMAIN="1")
    run = subprocess.run([str(repo_root / "scripts/sort_cubes.sh"), "--scene", str(scene_file), "--report",
                          str(report), "--timeout", "400"], env=env, capture_output=True, text=True, timeout=600)
    out = run.stdout + run.stderr
    assert (report / "final_state.json").exists(), out[-3000:]
    final = json.loads((report / "final_state.json").read_text())
    scene = load_scene(scene_file)
    verdict = judge(scene, final)
    # every cube lies inside a box, and the cubes of one id share one box
    assert verdict.success, verdict.message + "\n" + out[-3000:]
    boxes_by_id = {}
    for c in verdict.cubes:
        assert c.box is not None, f"{c.name} is in no box"
        boxes_by_id.setdefault(c.marker_id, set()).add(c.box)
    assert all(len(b) == 1 for b in boxes_by_id.values()), boxes_by_id
    assert len({next(iter(b)) for b in boxes_by_id.values()}) == len(boxes_by_id)  # one box per id here
    assert run.returncode == 0, out[-3000:]
    # the report directory holds what spec.md promises
    for name in ("run_report.json", "before.png", "after.png", "timeline.png", "verdict.json"):
        assert (report / name).exists(), name
    rr = json.loads((report / "run_report.json").read_text())
    assert rr["final_state"] == "DONE" and rr["counts"]["sorted"] >= 1
    assert "SUCCESS" in run.stdout


def _sorted_fully(repo_root, ros_env, scene_file, report, timeout_s: int):
    """sort_cubes.sh on ``scene_file``: every reachable cube sorted, none lost, by ground truth.
    Returns (the finished process, its output, the verdict, run_report.json)."""
    env = dict(ros_env, CUBE_SORTER_KEEP_DOMAIN="1")
    run = subprocess.run([str(repo_root / "scripts/sort_cubes.sh"), "--scene", str(scene_file), "--report",
                          str(report), "--timeout", str(timeout_s)], env=env, capture_output=True, text=True,
                         timeout=timeout_s + 200)
    out = run.stdout + run.stderr
    assert (report / "final_state.json").exists(), out[-3000:]
    verdict = judge(load_scene(scene_file), json.loads((report / "final_state.json").read_text()))
    assert verdict.success and verdict.lost == 0, verdict.message + "\n" + out[-3000:]
    return run, out, verdict, json.loads((report / "run_report.json").read_text())


@pytest.mark.slow
def test_a_cube_whose_box_is_behind_a_tower_is_parked_then_sorted(repo_root, tmp_path, ros_env):
    """config/scenes/tower_in_front.yaml: the tower's top cube belongs in the box behind the tower,
    where the forearm would sweep through the tower. The coordinator must not knock it down: it
    parks that cube on the table, takes the tower down, then sorts the parked cube."""
    run, _, _, rr = _sorted_fully(repo_root, ros_env, repo_root / "config/scenes/tower_in_front.yaml",
                                  tmp_path / "report", 400)
    assert rr["counts"]["parked"] >= 1, rr["counts"]
    top = [c for c in rr["cubes"] if c["marker_id"] == 10]
    assert len(top) == 1 and top[0]["outcome"] == "sorted" and top[0]["parks"] >= 1
    assert run.returncode == 0


@pytest.mark.slow
def test_a_cube_8_mm_from_a_box_wall_is_blocked_not_given_up_and_sorted(repo_root, tmp_path, ros_env):
    """config/scenes/beside_wall.yaml: a cube 8 mm outside a box wall with a neighbour 12 mm away
    along the wall; no finger fits between it and either. Every grasp is tried by the collision
    model: blocked by the neighbour (not given up because of the wall), it is pushed clear of the
    neighbour or tried again once the neighbour is sorted, and taken with the fingers closing
    along the wall."""
    run, out, verdict, rr = _sorted_fully(repo_root, ros_env, repo_root / "config/scenes/beside_wall.yaml",
                                          tmp_path / "report", 300)
    beside = next(c for c in verdict.cubes if c.name == "cube_00")          # the one beside the wall
    assert beside.box == 0, beside
    # its record (a push moves where the record says it was first seen, by at most 36 mm a push)
    record = min((c for c in rr["cubes"] if c["marker_id"] == 10),
                 key=lambda c: math.dist(c["first_seen_xy"], (0.3365, 0.1648)))
    assert record["outcome"] == "sorted" and record["blocks"] >= 1, record
    assert record["grasp"].startswith("the other finger axis") or record["pushes"] >= 1, record
    assert run.returncode == 0, out[-3000:]


@pytest.mark.slow
def test_a_cube_7_mm_from_a_wall_with_a_corner_to_it_is_held_off_centre_and_sorted(repo_root, tmp_path, ros_env):
    """config/scenes/beside_wall_turned.yaml: turned 44 deg, 7 mm outside a box wall, no centred
    grasp fits; the pads close 9 mm off the middle of the faces, the fingers hold it by friction
    off centre, and it lands in its box (ground truth), inside the slot it was planned for."""
    run, out, verdict, rr = _sorted_fully(repo_root, ros_env, repo_root / "config/scenes/beside_wall_turned.yaml",
                                          tmp_path / "report", 300)
    record = next(c for c in rr["cubes"] if c["marker_id"] == 11)
    assert record["outcome"] == "sorted" and "mm off the middle of the faces" in record["grasp"], record
    final = json.loads((tmp_path / "report" / "final_state.json").read_text())
    cube = next(c for c in final["cubes"] if c["marker_id"] == 11)
    box = next(b for b in final["boxes"] if b["marker_id"] == next(c.box for c in verdict.cubes if c.marker_id == 11))
    dx, dy = cube["position"][0] - box["position"][0], cube["position"][1] - box["position"][1]
    c, s = math.cos(box["yaw"]), math.sin(box["yaw"])
    local = (c * dx + s * dy, -s * dx + c * dy)
    # set down where it was planned to go (a slot: 45 mm from the box centre per axis, or the centre)
    assert all(min(abs(v), abs(abs(v) - 0.045)) < 0.004 for v in local), local
    assert run.returncode == 0, out[-3000:]


@pytest.mark.slow
def test_sort_cubes_calibrate_sorts_with_the_files_it_measured(repo_root, tmp_path, ros_env):
    """--calibrate: the intrinsics from rendered ChArUco views, the camera pose from the arm
    showing a cube it picked itself (calibrate_hand_eye --live --pick-free), then the small
    scene sorted by the detector working from those files, not from the simulator's truth."""
    report = tmp_path / "report"
    scene_file = repo_root / "config/scenes/small.yaml"
    env = dict(ros_env, CUBE_SORTER_KEEP_DOMAIN="1")
    run = subprocess.run([str(repo_root / "scripts/sort_cubes.sh"), "--scene", str(scene_file), "--report",
                          str(report), "--timeout", "400", "--calibrate"], env=env, capture_output=True, text=True,
                         timeout=600)
    out = run.stdout + run.stderr
    calibrated = report / "calibration" / "hand_eye" / "calibrated.yaml"
    assert calibrated.exists(), out[-3000:]
    # the detector and the camera ran with the measured files
    assert f"camera pose from {calibrated}" in (report / "log_detector.txt").read_text()
    assert str(report / "calibration" / "camera_info" / "calibrated.yaml") in (report / "log_camera.txt").read_text()
    verdict = judge(load_scene(scene_file), json.loads((report / "final_state.json").read_text()))
    assert verdict.success and verdict.lost == 0, verdict.message + "\n" + out[-3000:]
    assert run.returncode == 0, out[-3000:]
    errors = json.loads((report / "verdict.json").read_text())["calibration"]
    # measured, so not exact; a wrong face or a pairing error would be centimetres and degrees
    assert abs(errors["camera_info"]["fx_percent"]) < 0.2 and abs(errors["camera_info"]["cx_px"]) < 1.0, errors
    assert errors["hand_eye"]["translation_mm"] < 3.0 and errors["hand_eye"]["rotation_deg"] < 0.2, errors


#: config/scenes/small.yaml with both boxes moved (5-14 cm) and turned: where no file the nodes read puts them
MOVED_BOXES = [{"marker_id": 0, "x": 0.45, "y": -0.27, "yaw": -1.0}, {"marker_id": 1, "x": 0.38, "y": 0.32, "yaw": 1.8}]


@pytest.mark.slow
def test_boxes_standing_elsewhere_than_any_file_says_are_found_by_the_camera(repo_root, tmp_path, ros_env):
    """Only the simulator knows where the boxes are: the other nodes read the run's cell file (no
    positions at all), so the places, the box obstacles and the park spots must come from the
    photo. Every cube must end in its box by ground truth, and the coordinator's boxes must be
    where the simulator put them."""
    import re

    import yaml

    from cube_sorter_robot.cell import load_cell

    doc = yaml.safe_load((repo_root / "config/scenes/small.yaml").read_text())
    doc["name"], doc["boxes"] = "small_boxes_moved", MOVED_BOXES
    scene_file = tmp_path / "moved.yaml"
    scene_file.write_text(yaml.safe_dump(doc, sort_keys=False))
    scene = load_scene(scene_file)                  # a valid scene (visible tabs, in the sector)
    report = tmp_path / "report"
    env = dict(ros_env, CUBE_SORTER_KEEP_DOMAIN="1")
    run = subprocess.run([str(repo_root / "scripts/sort_cubes.sh"), "--scene", str(scene_file), "--report",
                          str(report), "--timeout", "400"], env=env, capture_output=True, text=True, timeout=600)
    out = run.stdout + run.stderr
    cell_text = (report / "cell.yaml").read_text()
    assert "boxes" not in yaml.safe_load(cell_text) and load_cell(report / "cell.yaml").name == "small_boxes_moved"
    assert (report / "final_state.json").exists(), out[-3000:]
    verdict = judge(scene, json.loads((report / "final_state.json").read_text()))
    assert verdict.success and verdict.lost == 0, verdict.message + "\n" + out[-3000:]
    assert all(c.box is not None for c in verdict.cubes)
    seen = {int(i): (float(x), float(y)) for i, x, y in re.findall(
        r"id (\d+) at \((-?[\d.]+), (-?[\d.]+)\), yaw", (report / "log_coordinator.txt").read_text())}
    assert set(seen) == {0, 1}, seen
    for box in MOVED_BOXES:
        x, y = seen[box["marker_id"]]
        assert abs(x - box["x"]) < 0.005 and abs(y - box["y"]) < 0.005, (box, seen)
    assert run.returncode == 0, out[-3000:]


def test_the_digital_twin_sorts_the_small_scene_through_the_crs97_backend(repo_root, tmp_path, ros_env):
    """sort_cubes.sh --twin: robot_node's crs97 backend drives ctu_crs over a pty into the MARS
    emulator, whose axes drive the MuJoCo arm (twin_world_node); judged by ground truth."""
    report = tmp_path / "report"
    scene_file = repo_root / "config/scenes/small.yaml"
    # shorter: the twin's clock runs at its time_scale while the cameras and planners work too
    params = tmp_path / "params"
    params.mkdir()
    text = (repo_root / "config/params/twin_world_node.yaml").read_text()
    assert "idle_time_scale: 1.0 " in text
    (params / "twin_world_node.yaml").write_text(text.replace("idle_time_scale: 1.0 ", "idle_time_scale: 4.0 "))
    env = dict(ros_env, CUBE_SORTER_KEEP_DOMAIN="1")
    run = subprocess.run([str(repo_root / "scripts/sort_cubes.sh"), "--twin", "--scene", str(scene_file),
                          "--report", str(report), "--params", str(params), "--timeout", "500"],
                         env=env, capture_output=True, text=True, timeout=700)
    out = run.stdout + run.stderr
    assert (report / "final_state.json").exists(), out[-3000:]
    verdict = judge(load_scene(scene_file), json.loads((report / "final_state.json").read_text()))
    assert verdict.success and verdict.lost == 0, verdict.message + "\n" + out[-3000:]
    assert run.returncode == 0, out[-3000:]
    # the real-cell path ran: the driver talked to the emulator, which understood every line
    robot_log = (report / "log_robot.txt").read_text()
    assert "backend crs97 ready" in robot_log and "MARS8 emulator" in robot_log, robot_log[-2000:]
    twin_log = (report / "log_twin.txt").read_text()
    assert "MARS emulator on /dev/pts/" in twin_log and "did not understand" not in twin_log, twin_log[-2000:]
    rr = json.loads((report / "run_report.json").read_text())
    assert rr["final_state"] == "DONE" and rr["counts"]["sorted"] == len(verdict.cubes)


#: Three short stacks 49 to 54 mm apart (gaps of 9 to 14 mm, turned -0.4, 0.24 and 0.1 rad):
#: no finger fits beside any of them on either face axis (the pure planner says so in
#: test/robot/test_push.py), a layout no benchmark scene has.
DENSE_PATCH = """\
name: dense_patch
dictionary: DICT_4X4_50
cube: {size: 0.04, marker_size: 0.03}
box: {inner_size: [0.14, 0.14], wall_height: 0.05, marker_size: 0.05}
box_marker_ids: [0, 1, 2, 3]
boxes:
  - {marker_id: 0, x: 0.33, y: -0.33, yaw: -1.5708}
  - {marker_id: 1, x: 0.33, y: 0.33, yaw: 1.5708}
cubes:
  - {marker_id: 10, x: 0.4299, y: -0.0682, yaw: -0.405}
  - {marker_id: 11, x: 0.4750, y: -0.0984, yaw: 0.242}
  - {marker_id: 10, x: 0.4792, y: -0.0497, yaw: 0.100}
  - {marker_id: 11, x: 0.4792, y: -0.0497, yaw: 0.100, layer: 1}
"""


@pytest.mark.slow
def test_a_dense_patch_of_short_stacks_is_pushed_apart_and_sorted(repo_root, tmp_path, ros_env):
    """Short stacks 49-54 mm apart, where no grasp fits: the closed fingers push a cube (contact
    physics only) until a grasp fits, the next photo sees where it went, and every cube is sorted."""
    scene_file = tmp_path / "dense_patch.yaml"
    scene_file.write_text(DENSE_PATCH)
    run, _, _, rr = _sorted_fully(repo_root, ros_env, scene_file, tmp_path / "report", 300)
    assert rr["counts"]["pushed"] >= 1, rr["counts"]
    assert any(c["pushes"] >= 1 and c["outcome"] == "sorted" and "pushed" in c["push"] for c in rr["cubes"]), rr["cubes"]
    assert run.returncode == 0


#: Two rows of two single cubes, 51 mm apart along the rows and 55 mm across (gaps of 11 and 15 mm),
#: turned 0.61-0.63 rad: every cube has two adjacent free faces, so no grasp fits any and no plain
#: push frees one (test/robot/test_push.py's two-row patch); a chain push across the rows does.
TWO_ROW_PATCH = DENSE_PATCH.split("cubes:")[0].replace("dense_patch", "two_row_patch") + """cubes:
  - {marker_id: 10, x: 0.4152, y: 0.1078, yaw: 0.620}
  - {marker_id: 11, x: 0.3833, y: 0.1526, yaw: 0.610}
  - {marker_id: 11, x: 0.4567, y: 0.1374, yaw: 0.630}
  - {marker_id: 10, x: 0.4248, y: 0.1822, yaw: 0.625}
"""


@pytest.mark.slow
def test_a_two_row_patch_is_opened_by_chain_pushes_across_the_rows_and_sorted(repo_root, tmp_path, ros_env):
    """A 2x2 patch of single cubes: a cube of one row pushes its neighbour in the other row out of
    it (contact physics only), the next photo sees both, and every cube is sorted, none lost."""
    scene_file = tmp_path / "two_row_patch.yaml"
    scene_file.write_text(TWO_ROW_PATCH)
    run, _, verdict, rr = _sorted_fully(repo_root, ros_env, scene_file, tmp_path / "report", 300)
    assert len(verdict.cubes) == 4
    assert any(c["pushes"] >= 1 and "closing the" in c["push"] for c in rr["cubes"]), rr["cubes"]
    assert run.returncode == 0


@pytest.mark.slow
def test_a_block_of_two_high_stacks_is_opened_by_a_column_push_and_sorted(repo_root, tmp_path, ros_env):
    """config/scenes/stack_block.yaml: a 2x2 block of 2-high stacks 7 and 12 mm apart and one free
    cube. No grasp fits any top and no push of a top alone opens room; a column push does (a bottom
    pushed low, its top riding, the column ahead pushed on out of its row: contact physics only),
    the next photo sees the block, and every cube is sorted, none lost, by ground truth."""
    scene_file = repo_root / "config/scenes/stack_block.yaml"
    run, out, verdict, rr = _sorted_fully(repo_root, ros_env, scene_file, tmp_path / "report", 300)
    assert len(verdict.cubes) == len(load_scene(scene_file).cubes) == 9
    assert all(c.box is not None for c in verdict.cubes), verdict.cubes
    assert any(c["pushes"] >= 1 and "column under it" in c["push"] for c in rr["cubes"]), rr["cubes"]
    assert all(c["outcome"] == "sorted" for c in rr["cubes"]), rr["cubes"]
    assert run.returncode == 0, out[-3000:]
