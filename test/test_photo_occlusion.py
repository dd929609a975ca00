"""scripts/photo_occlusion.py: the judge of the photos a run's plans used, on hand-made frame logs."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from cube_sorter_robot.files import config_path
from cube_sorter_robot.kinematics import CrsKinematics
from cube_sorter_robot.scene import load_scene, save_scene

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "scripts" / "photo_occlusion.py"
LONE = (0.40, 0.10, 0.02)                 # small.yaml's cube id 11 on the table
IN_BOX = (0.33, -0.33, 0.025)             # a cube in box 0 (small.yaml)
PHOTO_POSE = [2.9, 0.0, -0.785398, 0.0, -0.785398, 0.0]


def _run_dir(tmp_path: Path, joints, detected: bool) -> Path:
    """A report directory with one photo (frame at 5 s) whose truth has the lone cube on the table
    and a cube in box 0; the detector saw the lone cube when ``detected``; box 0 takes a cube
    after the photo."""
    save_scene(load_scene(config_path("scenes", "small.yaml")), tmp_path / "scene.yaml")
    cubes = [{"name": "cube_03", "marker_id": 11, "position": list(LONE), "quaternion_wxyz": [1.0, 0.0, 0.0, 0.0]},
             {"name": "cube_09", "marker_id": 10, "position": list(IN_BOX), "quaternion_wxyz": [1.0, 0.0, 0.0, 0.0]}]
    (tmp_path / "camera_truth.jsonl").write_text(json.dumps({"stamp": 5.0, "joints": list(joints),
                                                             "cubes": cubes}) + "\n")
    dets = [{"id": 10, "kind": "cube", "layer": 0, "position": list(IN_BOX)}]
    if detected:
        dets.append({"id": 11, "kind": "cube", "layer": 0, "position": list(LONE)})
    (tmp_path / "detections.jsonl").write_text(json.dumps({"stamp": 5.0, "detections": dets}) + "\n")
    timeline = [{"state": "SORT_CUBE", "sim_s": 6.0, "why": "cube id 10 at (0.45, -0.05) -> box 0 (attempt 1)"},
                {"state": "ORDER", "sim_s": 9.0, "why": "cube id 10 placed"}]
    (tmp_path / "run_report.json").write_text(json.dumps({"photos": [{"stamp_ns": 5_000_000_000, "where": "in place",
                                                                      "sim_s": 5.5}], "timeline": timeline}))
    return tmp_path


def _judge(run: Path):
    out = subprocess.run([sys.executable, str(SCRIPT), str(run), "--json", str(run / "judged.json")],
                         capture_output=True, text=True, timeout=120)
    return out.returncode, json.loads((run / "judged.json").read_text())[0] if out.returncode in (0, 1) else out


def test_a_cube_the_arm_hid_from_a_plan_fails_the_run(tmp_path):
    over = CrsKinematics().ik_down(LONE[0], LONE[1], 0.15, 0.0)[0]
    rc, r = _judge(_run_dir(tmp_path, over, detected=False))
    assert rc == 1 and r["facing"] == 2 and r["occluded_table"] == 1 and r["missed"] == 0
    assert r["misses"][0]["cube"] == "cube_03" and r["by_where"] == {"in place": 1}


def test_a_cube_missed_where_no_arm_was_is_the_detectors_miss(tmp_path):
    rc, r = _judge(_run_dir(tmp_path, PHOTO_POSE, detected=False))
    assert rc == 0 and r["occluded_table"] == 0 and r["missed"] == 1


def test_seen_cubes_are_no_miss(tmp_path):
    over = CrsKinematics().ik_down(LONE[0], LONE[1], 0.15, 0.0)[0]
    rc, r = _judge(_run_dir(tmp_path, over, detected=True))
    assert rc == 0 and r["facing"] == 2 and r["missed"] + r["occluded_table"] + r["occluded_needed_box"] == 0


def test_a_cube_hidden_in_a_box_the_plan_fills_counts(tmp_path):
    run = _run_dir(tmp_path, CrsKinematics().ik_down(IN_BOX[0], IN_BOX[1], 0.15, 0.0)[0], detected=True)
    frame = json.loads((run / "detections.jsonl").read_text())
    frame["detections"] = [d for d in frame["detections"] if d["id"] != 10]
    (run / "detections.jsonl").write_text(json.dumps(frame) + "\n")
    rc, r = _judge(run)
    assert rc == 1 and r["occluded_needed_box"] == 1
    # the plan of that photo put nothing into box 0: its cubes were not needed
    report = json.loads((run / "run_report.json").read_text())
    report["timeline"] = []
    (run / "run_report.json").write_text(json.dumps(report))
    rc, r = _judge(run)
    assert rc == 0 and r["occluded_other_box"] == 1 and r["occluded_needed_box"] == 0


def test_a_cube_a_tower_beside_it_covers_is_not_counted(tmp_path):
    run = _run_dir(tmp_path, PHOTO_POSE, detected=True)
    truth = json.loads((run / "camera_truth.jsonl").read_text())
    # a 6-high tower (n20_ids4_l6 of the benchmark) and, behind it as the camera looks, a cube on the table
    truth["cubes"] += [{"name": f"tower_{k}", "marker_id": 13, "position": [0.386, 0.0, 0.02 + 0.04 * k],
                        "quaternion_wxyz": [0.44, 0.0, 0.0, 0.897]} for k in range(6)]
    truth["cubes"].append({"name": "behind", "marker_id": 10, "position": [0.361, 0.034, 0.02],
                           "quaternion_wxyz": [0.44, 0.0, 0.0, 0.897]})
    (run / "camera_truth.jsonl").write_text(json.dumps(truth) + "\n")
    frame = json.loads((run / "detections.jsonl").read_text())
    frame["detections"].append({"id": 13, "kind": "cube", "layer": 5, "position": [0.386, 0.0, 0.22]})
    (run / "detections.jsonl").write_text(json.dumps(frame) + "\n")
    rc, r = _judge(run)
    assert rc == 0 and r["facing"] == 3 and r["missed"] == 0       # the lone cube, the cube in box 0, the tower's top
