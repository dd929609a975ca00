"""scripts/benchmark.sh --stress: its failure classes, table and summary on run directories made up
here (final_state.json, run_report.json, verdict.json as the main job writes them; no simulation)."""
import importlib.util
import json
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _load(name, file):
    spec = importlib.util.spec_from_file_location(name, ROOT / "scripts" / file)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def bench():
    return _load("benchmark_for_stress_test", "benchmark.py")


@pytest.fixture(scope="module")
def stress():
    return _load("benchmark_stress_under_test", "benchmark_stress.py")


BOX = {0: (0.33, -0.33), 1: (0.33, 0.33)}
# six cubes on the table: id 10 goes to box 0, id 11 to box 1
CUBES = [(10, 0.42, -0.10), (11, 0.42, 0.00), (10, 0.42, 0.10), (11, 0.50, -0.10), (10, 0.50, 0.00),
         (11, 0.50, 0.10)]
REACHABLE = {f"cube_{k:02d}": True for k in range(6)}


@pytest.fixture(scope="module")
def scene(bench):
    from cube_sorter_robot.scene import scene_from_dict
    return scene_from_dict(bench._hand("canned", [
        {"marker_id": 0, "x": BOX[0][0], "y": BOX[0][1], "yaw": -1.5708},
        {"marker_id": 1, "x": BOX[1][0], "y": BOX[1][1], "yaw": 1.5708}],
        [{"marker_id": m, "x": x, "y": y, "yaw": 0.0} for m, x, y in CUBES]), "test")


def _run_dir(tmp_path, name, scene, where=None, records=None, ending="done"):
    """A run directory: cube k ends in its id's box unless where[k] gives an (x, y, z); records:
    run_report.json's cube entries; ending: verdict.json's; where=None writes no final_state."""
    d = tmp_path / name
    d.mkdir()
    if where is not None:
        cubes = []
        for k, c in enumerate(scene.cubes):
            pos = where.get(k, (*BOX[0 if c.marker_id == 10 else 1], 0.02))
            cubes.append({"name": c.name, "marker_id": c.marker_id, "position": list(pos),
                          "quaternion_wxyz": [1, 0, 0, 0]})
        boxes = [{"marker_id": b.marker_id, "position": [b.x_m, b.y_m, 0.0], "yaw": b.yaw_rad,
                  "inner_size": list(scene.box_inner_size_m)} for b in scene.boxes]
        (d / "final_state.json").write_text(json.dumps({"scene": scene.name, "sim_time": 100.0,
                                                        "cubes": cubes, "boxes": boxes}))
    if records is not None:
        (d / "run_report.json").write_text(json.dumps({"cubes": records, "timings": {"total_sim_s": 100.0}}))
    (d / "verdict.json").write_text(json.dumps({"ending": ending}))
    return d


def _record(k, outcome, kind, reason=""):
    m, x, y = CUBES[k]
    return {"marker_id": m, "first_seen_xy": [x + 0.003, y - 0.002], "outcome": outcome,
            "reason_kind": kind, "reason": reason}


ARGS = {"seed": 7, "n_ids": 2, "n_boxes": 2, "near_walls": 2, "dense": 1, "odd_box_yaws": False}


def _row(bench, stress, scene, d, rc=0, timed_out=False, args=None):
    row = bench.summarize_run(scene, d, rc, 60.0, timed_out, REACHABLE)
    return stress.stress_row(scene, dict(ARGS, **(args or {})), d, row)


def test_a_sorted_scene_has_no_failure_class(tmp_path, bench, stress, scene):
    d = _run_dir(tmp_path, "ok", scene, {}, [_record(k, "sorted", "none") for k in range(6)])
    row = _row(bench, stress, scene, d)
    assert row["success"] and row["verdict_word"] == "SUCCESS" and row["reasons"] == {}
    assert row["options"] == "walls 2, dense 1"


def test_each_unsorted_cube_gets_the_class_of_its_report_record(tmp_path, bench, stress, scene):
    off = (0.42, -0.10, 0.02)
    where = {0: off, 1: (0.42, 0.0, 0.02), 2: (0.42, 0.10, 0.02), 3: (0.50, -0.10, 0.02),
             4: (0.50, 0.0, -0.5)}                                       # cube 4 fell off the table
    records = [_record(0, "skipped", "never_pickable", "never pickable: mixed_neighbours"),
               _record(1, "skipped", "no_motion", "no motion: joint 5 would jump 3.58 rad"),
               _record(2, "sorted", "none"),                              # says sorted: it is not
               _record(4, "failed", "empty_grasp", "the grasp closed on nothing: twice"),
               _record(5, "sorted", "none")]                              # cube 3: no record at all
    row = _row(bench, stress, scene, _run_dir(tmp_path, "mixed", scene, where, records), rc=1)
    assert not row["success"] and row["sorted"] == 1 and row["lost"] == 1
    assert row["reasons"] == {"no grasp fits": 1, "motion failed": 1, "reported sorted, not in box": 1,
                              "never seen": 1, "lost": 1}
    by_name = {c["name"]: c for c in row["unsorted_cubes"]}
    assert by_name["cube_01"]["reason"].startswith("no motion: joint 5")
    assert by_name["cube_04"]["class"] == "lost"


def test_a_cut_short_run_names_its_ending_and_counts_the_waiting_cubes(tmp_path, bench, stress, scene):
    where = {3: (0.50, -0.10, 0.02), 4: (0.50, 0.0, 0.02), 5: (0.50, 0.10, 0.02)}
    records = [_record(k, "sorted", "none") for k in range(3)] + [
        _record(3, "pending", "none"), _record(4, "skipped", "out_of_reach", "out of reach: ...")]
    d = _run_dir(tmp_path, "late", scene, where, records, ending="timeout")
    row = _row(bench, stress, scene, d, rc=124, timed_out=True)
    # cube 3 waited, cube 5 was never seen: both count under the time-out; cube 4 was skipped
    assert row["reasons"] == {"time-out": 2, "unreachable": 1}
    died = _run_dir(tmp_path, "died", scene, None, None, ending="node_died")
    row = _row(bench, stress, scene, died, rc=3)
    assert row["reasons"] == {"node died": 0} and row["sorted"] == 0


def test_table_and_summary(tmp_path, bench, stress, scene):
    ok = _row(bench, stress, scene, _run_dir(tmp_path, "a", scene, {},
                                             [_record(k, "sorted", "none") for k in range(6)]))
    where = {0: (0.42, -0.10, 0.02), 1: (0.42, 0.0, 0.02)}
    bad = _row(bench, stress, scene, _run_dir(tmp_path, "b", scene, where, [
        _record(0, "skipped", "never_pickable", "never pickable: mixed_neighbours"),
        _record(1, "skipped", "never_pickable", "never pickable: mixed_neighbours")]), rc=1,
        args={"seed": 8, "near_walls": 0, "dense": 0, "odd_box_yaws": True})
    died = _row(bench, stress, scene, _run_dir(tmp_path, "c", scene, None, None, ending="node_died"),
                rc=3, args={"seed": 9})
    rows = [ok, bad, died]
    s = stress.summary(rows)
    assert s["scenes"] == 3 and s["scenes_success"] == 1 and s["success_rate"] == pytest.approx(1 / 3)
    assert s["sorted"] == 6 + 4 and s["lost"] == 0
    assert s["failure_classes"] == {"no grasp fits": {"scenes": 1, "cubes": 2},
                                    "node died": {"scenes": 1, "cubes": 0}}
    text = stress.table(rows)
    lines = text.splitlines()
    assert lines[0].startswith("| seed | cubes | layers |") and len(lines) == 2 + 3
    assert lines[3].split(" | ")[:2] == ["| 8", "6"]
    assert "odd yaws" in lines[3] and "4/6 (6)" in lines[3] and "FAILURE" in lines[3]
    assert "no grasp fits x2" in lines[3]
    assert "node died" in lines[4] and "0/n/a (6)" in lines[4]
    summary = stress.summary_text(s)
    assert "scenes fully sorted: 1/3 (33 %)" in summary
    assert "| no grasp fits | 1 | 2 |" in summary and "| node died | 1 | 0 |" in summary
    md = stress.markdown({"summary": s, "rows": rows, "first_seed": 7, "date": "d", "command": "c"})
    assert text in md and summary in md


def test_a_stack_of_one_id_twice_gives_each_cube_its_own_record(tmp_path, bench, stress):
    """The report has no heights: the top of a stack is seen first, so it gets the first record of
    its id there. The bottom cube, never uncovered, is "under a cube left", not "reported sorted"
    (the sorted record is the top's)."""
    from cube_sorter_robot.scene import scene_from_dict
    scene = scene_from_dict(bench._hand("stack", [
        {"marker_id": 0, "x": BOX[0][0], "y": BOX[0][1], "yaw": -1.5708},
        {"marker_id": 1, "x": BOX[1][0], "y": BOX[1][1], "yaw": 1.5708}], [
        {"marker_id": 10, "x": 0.45, "y": 0.0, "yaw": 0.0},
        {"marker_id": 11, "x": 0.45, "y": 0.0, "yaw": 0.0, "layer": 1},
        {"marker_id": 10, "x": 0.45, "y": 0.0, "yaw": 0.0, "layer": 2},
        {"marker_id": 11, "x": 0.55, "y": 0.2, "yaw": 0.0}]), "test")
    where = {0: (0.45, 0.0, 0.02), 1: (0.45, 0.0, 0.06)}
    records = [{"marker_id": 10, "first_seen_xy": [0.451, 0.0], "outcome": "sorted", "reason_kind": "none"},
               {"marker_id": 11, "first_seen_xy": [0.55, 0.2], "outcome": "sorted", "reason_kind": "none"},
               {"marker_id": 11, "first_seen_xy": [0.45, 0.001], "outcome": "skipped", "reason_kind": "no_motion",
                "reason": "no motion: lift: joint 5 would jump"}]
    d = _run_dir(tmp_path, "stack", scene, where, records)
    row = stress.stress_row(scene, ARGS, d, bench.summarize_run(
        scene, d, 1, 30.0, False, {f"cube_{k:02d}": True for k in range(4)}))
    assert row["sorted"] == 2
    assert {c["name"]: c["class"] for c in row["unsorted_cubes"]} == {
        "cube_00": "under a cube left", "cube_01": "motion failed"}
