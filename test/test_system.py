"""The whole graph, as the main job runs it: every node started with `ros2 run` by sort_cubes.sh
on a small scene (a few cubes, one stack, two boxes); success judged from the simulator's
ground truth (final_state.json), never from what the nodes believe."""
import json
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


@pytest.mark.slow
def test_a_cube_whose_box_is_behind_a_tower_is_parked_then_sorted(repo_root, tmp_path, ros_env):
    """config/scenes/tower_in_front.yaml: the tower's top cube belongs in the box behind the tower,
    where the forearm would sweep through the tower. The coordinator must not knock it down: it
    parks that cube on the table, takes the tower down, then sorts the parked cube."""
    report = tmp_path / "report"
    scene_file = repo_root / "config/scenes/tower_in_front.yaml"
    env = dict(ros_env, CUBE_SORTER_KEEP_DOMAIN="1")
    run = subprocess.run([str(repo_root / "scripts/sort_cubes.sh"), "--scene", str(scene_file), "--report",
                          str(report), "--timeout", "400"], env=env, capture_output=True, text=True, timeout=600)
    out = run.stdout + run.stderr
    assert (report / "final_state.json").exists(), out[-3000:]
    verdict = judge(load_scene(scene_file), json.loads((report / "final_state.json").read_text()))
    assert verdict.success and verdict.lost == 0, verdict.message + "\n" + out[-3000:]
    rr = json.loads((report / "run_report.json").read_text())
    assert rr["counts"]["parked"] >= 1, rr["counts"]
    top = [c for c in rr["cubes"] if c["marker_id"] == 10]
    assert len(top) == 1 and top[0]["outcome"] == "sorted" and top[0]["parks"] >= 1
    assert run.returncode == 0


@pytest.mark.slow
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
