"""A 12-layer tower sorted by the whole graph (issue 11, item 3): sort_cubes.sh starts every node
with `ros2 run` on config/scenes/tower12_one.yaml (one tower of 12 cubes 0.43 m from the base
axis, two ids, two boxes, one 0.62 m out); success judged from the simulator's ground truth.

The seed's carry height (above the highest initial layer: the cube's centre at 0.53 m) is out
of the arm's reach pointing down everywhere; before the lift and the transfer could end where
the configuration's IK branch does, the top cube's lift failed ("joint 5 would jump 3.59 rad")
and nothing was sorted."""
import json
import subprocess

import pytest

from cube_sorter_robot.outcome import judge
from cube_sorter_robot.scene import load_scene


@pytest.mark.slow
def test_every_layer_of_a_12_layer_tower_is_sorted(repo_root, tmp_path, ros_env):
    report = tmp_path / "report"
    scene_file = repo_root / "config/scenes/tower12_one.yaml"
    scene = load_scene(scene_file)
    assert max(c.layer for c in scene.cubes) == 11 and len(scene.cubes) == 12
    env = dict(ros_env, CUBE_SORTER_KEEP_DOMAIN="1")
    run = subprocess.run([str(repo_root / "scripts/sort_cubes.sh"), "--scene", str(scene_file), "--report",
                          str(report), "--timeout", "400"], env=env, capture_output=True, text=True, timeout=600)
    out = run.stdout + run.stderr
    assert (report / "final_state.json").exists(), out[-3000:]
    verdict = judge(scene, json.loads((report / "final_state.json").read_text()))
    # every cube of the tower, the top one included, in its box; none lost on the way
    assert verdict.success and verdict.lost == 0, verdict.message + "\n" + out[-3000:]
    assert all(c.box is not None for c in verdict.cubes)
    assert run.returncode == 0, out[-3000:]
    rr = json.loads((report / "run_report.json").read_text())
    assert rr["counts"]["sorted"] == 12, rr["counts"]
    # the carry height was out of reach: the report says how the cubes were carried instead
    assert any("joint-space transfer" in c["grasp"] for c in rr["cubes"]), rr["cubes"]
