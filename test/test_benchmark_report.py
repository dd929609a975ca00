"""scripts/benchmark.py's aggregation, table and JSON, on run directories made up here (no simulation)."""
import importlib.util
import json
import math
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def bench():
    spec = importlib.util.spec_from_file_location("benchmark_under_test", ROOT / "scripts" / "benchmark.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def scene(bench):
    from cube_sorter_robot.scene import scene_from_dict
    # 4 cubes: cube_00 (10) / cube_01 (11, on top of 00) / cube_02 (11) / cube_03 (10, at 0.72 m)
    return scene_from_dict(bench._out_of_reach_dict(), "test")


REACHABLE = {"cube_00": True, "cube_01": True, "cube_02": True, "cube_03": False}
BOX = {0: (0.33, -0.33), 1: (0.33, 0.33)}


def _final(scene, where: dict, sim_time: float) -> dict:
    """final_state.json with each cube at where[name] (a box id, or an (x, y, z) position)."""
    cubes = []
    for c in scene.cubes:
        w = where.get(c.name, (c.x_m, c.y_m, 0.02 + 0.04 * c.layer))
        pos = [*BOX[w], 0.02] if isinstance(w, int) else list(w)
        cubes.append({"name": c.name, "marker_id": c.marker_id, "position": pos,
                      "quaternion_wxyz": [1, 0, 0, 0]})
    boxes = [{"marker_id": b.marker_id, "position": [b.x_m, b.y_m, 0.0], "yaw": b.yaw_rad,
              "inner_size": list(scene.box_inner_size_m)} for b in scene.boxes]
    return {"scene": scene.name, "sim_time": sim_time, "cubes": cubes, "boxes": boxes}


def _report(scene, sim_s: float, plan_wall: float, retries: int, xy_offset: float) -> dict:
    return {"counts": {"cubes_seen": 3, "sorted": 3, "grasp_retries": retries},
            "cubes": [{"marker_id": c.marker_id, "first_seen_xy": [c.x_m + xy_offset, c.y_m],
                       "outcome": "sorted"} for c in scene.cubes if REACHABLE[c.name]],
            "timings": {"total_sim_s": sim_s, "total_wall_s": 9.0,
                        "phases": {"plan": {"sim_s": 0.0, "wall_s": plan_wall},
                                   "perceive": {"sim_s": 5.0, "wall_s": 1.5}}}}


def _frame_logs(d: Path, scene) -> None:
    """Two camera frames: the truth at the scene's places, and what the detector said."""
    truth = [{"name": c.name, "marker_id": c.marker_id, "position": [c.x_m, c.y_m, 0.02 + 0.04 * c.layer],
              "quaternion_wxyz": [1, 0, 0, 0]} for c in scene.cubes]
    in_box = {"name": "cube_09", "marker_id": 10, "position": [*BOX[0], 0.02], "quaternion_wxyz": [1, 0, 0, 0]}
    c0, c1, c2 = scene.cubes[0], scene.cubes[1], scene.cubes[2]

    def det(cube_id, x, y, z, layer, kind="cube"):
        return {"id": cube_id, "kind": kind, "layer": layer, "position": [x, y, z], "yaw": 0.0,
                "reprojection_px": 0.1, "views": 1}
    frames = [
        # frame 1: cube_01 (top of the stack) 3 mm off in x, 1 mm high; cube_02 4 mm off in y,
        # z right, but in the wrong layer; a box (not a cube, not counted)
        {"stamp": 10.5, "detect_ms": 7.0, "total_ms": 12.0, "rejected": [],
         "detections": [det(11, c1.x_m + 0.003, c1.y_m, 0.061, 1), det(11, c2.x_m, c2.y_m + 0.004, 0.02, 1),
                        det(0, 0.33, -0.33, 0.05, -1, "box")]},
        # frame 2: cube_00 exact; an id 10 where no id 10 is (unmatched); a cube in a box (left out)
        {"stamp": 20.25, "detect_ms": 9.0, "total_ms": 18.0, "rejected": [{"id": 12, "reason": "tilted"}],
         "detections": [det(10, c0.x_m, c0.y_m, 0.02, 0), det(10, 0.55, 0.2, 0.02, 0),
                        det(10, BOX[0][0] + 0.001, BOX[0][1], 0.02, 0)]},
        # frame 3: no truth logged for its stamp: times count, errors do not
        {"stamp": 30.0, "detect_ms": 8.0, "total_ms": 15.0, "rejected": [],
         "detections": [det(10, c0.x_m + 0.01, c0.y_m, 0.02, 0)]},
    ]
    (d / "detections.jsonl").write_text("".join(json.dumps(f) + "\n" for f in frames) + '{"torn')
    (d / "camera_truth.jsonl").write_text(
        json.dumps({"stamp": 10.5, "cubes": truth}) + "\n"
        + json.dumps({"stamp": 20.25, "cubes": truth + [in_box]}) + "\n")


def _run_dir(tmp: Path, name: str, final: dict | None, report: dict | None, verdict: dict | None = None,
             frames_of=None) -> Path:
    d = tmp / "runs" / name
    d.mkdir(parents=True)
    if frames_of is not None:
        _frame_logs(d, frames_of)
    if final is not None:
        (d / "final_state.json").write_text(json.dumps(final))
    if report is not None:
        (d / "run_report.json").write_text(json.dumps(report))
    if verdict is not None:
        (d / "verdict.json").write_text(json.dumps(verdict))
    return d


def test_rows_totals_table_json(bench, scene, tmp_path):
    # run "good": every reachable cube in its box; the unreachable one left where it was
    good = _run_dir(tmp_path, "good", _final(scene, {"cube_00": 0, "cube_01": 1, "cube_02": 1}, 30.0),
                    _report(scene, 30.0, 0.5, 1, 0.002), frames_of=scene)
    # run "bad": the nodes *believe* all went well (run_report says 3 sorted, verdict.json says
    # success), but the ground truth has cube_00 off the table and cube_02 in the other id's box
    bad = _run_dir(tmp_path, "bad", _final(scene, {"cube_00": (0.5, 0.0, -0.3), "cube_01": 1, "cube_02": 0}, 40.0),
                   _report(scene, 40.0, 0.25, 0, 0.0), verdict={"success": True, "sorted": 3})
    # run "dead": timed out, no files at all
    dead = _run_dir(tmp_path, "dead", None, None)

    from dataclasses import replace
    r_good = bench.summarize_run(replace(scene, name="good"), good, 0, 20.0, False, REACHABLE)
    r_bad = bench.summarize_run(replace(scene, name="bad"), bad, 1, 25.0, False, REACHABLE)
    r_dead = bench.summarize_run(replace(scene, name="dead"), dead, None, 310.0, True, REACHABLE)

    assert r_good["status"] == "finished" and r_good["success"] is True
    assert (r_good["sorted"], r_good["reachable"], r_good["misplaced"], r_good["lost"]) == (3, 3, 0, 0)
    assert r_good["cubes_per_sim_min"] == pytest.approx(6.0)
    assert r_good["sim_s_per_cube"] == pytest.approx(10.0)
    assert r_good["plan_wall_s"] == 0.5 and r_good["grasp_retries"] == 1
    # detector figures from the frame logs: 3 cube detections matched (3, 4, 0 mm in xy;
    # 1, 0, 0 mm in z), one in the wrong layer, one unmatched, the cube in a box left out
    assert r_good["frames"] == 3 and r_good["detections_matched"] == 3
    assert r_good["xy_err_mean_mm"] == pytest.approx(7.0 / 3, abs=1e-6)
    assert r_good["z_err_mean_mm"] == pytest.approx(1.0 / 3, abs=1e-6)
    assert r_good["layer_errors"] == 1 and r_good["unmatched_detections"] == 1
    assert r_good["detection_s_per_frame"] == pytest.approx(0.015)
    assert r_good["detect_markers_s_per_frame"] == pytest.approx(0.008)
    # a run without frame logs has no detector figures (n/a, not zero)
    r_nolog = bench.summarize_run(replace(scene, name="nolog"), bad, 1, 25.0, False, REACHABLE)
    assert r_nolog["detection_s_per_frame"] is None and r_nolog["z_err_mean_mm"] is None
    assert r_nolog["layer_errors"] is None

    # ground truth wins over what the run files claim
    assert r_bad["success"] is False
    assert r_bad["lost"] == 1
    assert r_bad["sorted"] == 1      # id 11 split over boxes 0 and 1: one of the two counts, the other is misplaced
    assert r_bad["misplaced"] == 1

    assert r_dead["status"] == "timeout" and r_dead["success"] is False and r_dead["sorted"] == 0
    assert r_dead["sim_s"] is None and r_dead["cubes_per_sim_min"] is None

    rows = [r_good, r_bad, r_dead]
    tot = bench.totals(rows)
    assert tot["scenes"] == 3 and tot["scenes_success"] == 1
    assert tot["sorted"] == 4 and tot["cubes"] == 12 and tot["lost"] == 1 and tot["misplaced"] == 1
    assert tot["sim_s"] == pytest.approx(70.0)
    assert tot["cubes_per_sim_min"] == pytest.approx(60 * 4 / 70.0)
    assert tot["wall_s"] == pytest.approx(355.0)
    assert tot["plan_wall_s"] == pytest.approx(0.75)

    out = tmp_path / "out"
    result = bench.build_result(rows, "quick", "scripts/benchmark.sh --quick", out, date="2026-01-01T00:00:00")
    bench.write_outputs(result, out)
    doc = json.loads((out / "benchmark.json").read_text())
    assert doc["totals"]["sorted"] == 4 and len(doc["scenes"]) == 3
    assert doc["scenes"][2]["cubes_per_sim_min"] is None
    md = (out / "benchmark.md").read_text()
    table = [line for line in md.split("## Totals")[0].splitlines() if line.startswith("| ")]
    assert len(table) == 4       # header + 3 scenes
    assert "scripts/benchmark.sh --quick" in md and "2026-01-01" in md
    assert "| timeout | NO |" in md and "n/a" in md
    for png in ("plot_vs_cubes.png", "plot_vs_layers.png", "plot_pose_error.png"):
        assert (out / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not [p for p in out.iterdir() if p.name.startswith(".")]   # no temporary files left

    # a second run beside the first: deltas and regressions visible
    rows2 = [dict(r_good, success=False, sorted=2, cubes_per_sim_min=4.0), r_bad]
    result2 = bench.build_result(rows2, "quick", "scripts/benchmark.sh --quick --previous out", tmp_path / "out2")
    bench.write_outputs(result2, tmp_path / "out2", previous=doc)
    md2 = (tmp_path / "out2" / "benchmark.md").read_text()
    assert "Against the previous run" in md2
    good_line = next(line for line in md2.splitlines() if line.startswith("| good |") and " / " in line)
    assert "REGRESSED" in good_line and "2 / 3 (-1)" in good_line and "4.0 / 6.0 (-2.0)" in good_line
    assert "not in this one: dead" in md2


def _bound(planned: int, motion_s: float, grip_s: float) -> dict:
    """A motion_bound result as bench_motion.motion_bound makes it."""
    return {"cubes": 4, "planned": planned, "unreachable": [], "motion_s": motion_s, "grip_s": grip_s,
            "cubes_per_sim_min": 60.0 * planned / (motion_s + grip_s), "compute_s": 0.5}


def test_speed_table_figures_from_the_run_files(bench, scene, tmp_path):
    from dataclasses import replace
    # "good": 3 sorted in 30 sim s (5 of them perceiving), 20 s wall, plan 0.5 s wall; frames
    # 12/18/15 ms in all, of which 7/9/8 ms detectMarkers; bound 3 cubes in 12 + 3 s -> 12/min
    good = _run_dir(tmp_path, "good", _final(scene, {"cube_00": 0, "cube_01": 1, "cube_02": 1}, 30.0),
                    _report(scene, 30.0, 0.5, 0, 0.0), frames_of=scene)
    r_good = bench.summarize_run(replace(scene, name="good"), good, 0, 20.0, False, REACHABLE,
                                 bound=_bound(3, 12.0, 3.0))
    assert r_good["cubes_per_sim_min"] == pytest.approx(6.0)
    assert r_good["bound_cubes_per_sim_min"] == pytest.approx(12.0) and r_good["bound_planned"] == 3
    assert r_good["bound_ratio"] == pytest.approx(0.5)
    assert r_good["perception_share"] == pytest.approx(5.0 / 30.0)
    assert r_good["plan_ms_per_cube"] == pytest.approx(500.0 / 3)
    assert r_good["detection_ms"] == pytest.approx(15.0) and r_good["detect_markers_ms"] == pytest.approx(8.0)
    assert r_good["detect_ratio"] == pytest.approx(15.0 / 8.0)
    assert r_good["real_time_factor"] == pytest.approx(1.5)

    # "slow": 1 sorted in 40 sim s (5 perceiving), 25 s wall, plan 0.25 s; no frame logs; the
    # real-time factor from final_state's sim time when run_report.json has none
    slow = _run_dir(tmp_path, "slow", _final(scene, {"cube_00": (0.5, 0.0, -0.3), "cube_01": 1, "cube_02": 0}, 40.0),
                    _report(scene, 40.0, 0.25, 0, 0.0))
    r_slow = bench.summarize_run(replace(scene, name="slow"), slow, 1, 25.0, False, REACHABLE,
                                 bound=_bound(3, 17.0, 3.0))
    assert r_slow["sorted"] == 1 and r_slow["bound_ratio"] == pytest.approx(1.5 / 9.0)
    assert r_slow["perception_share"] == pytest.approx(0.125) and r_slow["plan_ms_per_cube"] == pytest.approx(250.0)
    assert r_slow["detection_ms"] is None and r_slow["detect_markers_ms"] is None and r_slow["detect_ratio"] is None
    assert r_slow["real_time_factor"] == pytest.approx(1.6)

    # "noreport": final_state.json only: no phases, so no share or plan time; sim from final_state
    noreport = _run_dir(tmp_path, "noreport", _final(scene, {"cube_00": 0, "cube_01": 1, "cube_02": 1}, 24.0), None)
    r_noreport = bench.summarize_run(replace(scene, name="noreport"), noreport, 0, 12.0, False, REACHABLE)
    assert r_noreport["perception_share"] is None and r_noreport["plan_ms_per_cube"] is None
    assert r_noreport["bound_cubes_per_sim_min"] is None and r_noreport["bound_ratio"] is None  # no bound given
    assert r_noreport["real_time_factor"] == pytest.approx(2.0)

    # "dead": timed out, no files; it has a bound but no run: n/a everywhere but the bound
    dead = _run_dir(tmp_path, "dead", None, None)
    r_dead = bench.summarize_run(replace(scene, name="dead"), dead, None, 310.0, True, REACHABLE,
                                 bound=_bound(2, 8.0, 2.0))
    assert r_dead["bound_cubes_per_sim_min"] == pytest.approx(12.0)
    for key in ("bound_ratio", "perception_share", "plan_ms_per_cube", "detect_ratio", "real_time_factor"):
        assert r_dead[key] is None, key

    rows = [r_good, r_slow, r_noreport, r_dead]
    tot = bench.totals(rows)
    # the bound over every scene that has one: 8 cubes in 15 + 20 + 10 s
    assert tot["bound_cubes_per_sim_min"] == pytest.approx(60.0 * 8 / 45.0)
    assert tot["bound_compute_s"] == pytest.approx(1.5)
    # of bound: the scenes that ran and have a bound: 4 sorted in 70 sim s against 6 in 35 s
    assert tot["bound_ratio"] == pytest.approx((60.0 * 4 / 70.0) / (60.0 * 6 / 35.0))
    assert tot["perception_share"] == pytest.approx(10.0 / 70.0)      # run_report.json's runs only
    assert tot["plan_ms_per_cube"] == pytest.approx(750.0 / 4)
    assert tot["detect_ratio"] == pytest.approx(15.0 / 8.0) and tot["detect_markers_ms"] == pytest.approx(8.0)
    assert tot["detection_ms"] == pytest.approx(15.0)
    assert tot["real_time_factor"] == pytest.approx((30.0 + 40.0 + 24.0) / (20.0 + 25.0 + 12.0))

    out = tmp_path / "out"
    result = bench.build_result(rows, "quick", "scripts/benchmark.sh --quick", out, date="2026-01-01T00:00:00")
    bench.write_outputs(result, out)
    doc = json.loads((out / "benchmark.json").read_text())
    assert doc["scenes"][0]["bound_ratio"] == pytest.approx(0.5)
    assert doc["totals"]["perception_share"] == pytest.approx(10.0 / 70.0)
    md = (out / "benchmark.md").read_text()
    speed = md.split("## Speed")[1]
    assert "bench_motion.py" in speed and "in-order" in speed and "1.5 s in all" in speed
    table = [line.split(" | ") for line in speed.splitlines() if line.startswith("| ")]
    header = [h.strip("| ") for h in table[0]]
    assert [r[0].strip("| ") for r in table[1:]] == ["good", "slow", "noreport", "dead", "TOTAL"]
    cells = dict(zip(header, (c.strip("| ") for c in table[1])))
    assert (cells["cubes/sim min"], cells["bound cubes/sim min"], cells["of bound"]) == ("6.0", "12.0", "0.50")
    assert (cells["perception share"], cells["plan ms/cube"], cells["detect/bare"]) == ("0.17", "167", "1.88")
    assert cells["real-time factor"] == "1.5"
    total = dict(zip(header, (c.strip("| ") for c in table[-1])))
    assert total["of bound"] == "0.33" and total["perception share"] == "0.14"
    assert (total["detect ms/frame"], total["bare ms/frame"], total["real-time factor"]) == ("15.0", "8.0", "1.6")


def test_motion_bound_is_bench_motions_in_order_pass(bench, scene):
    bound = bench.motion_bound(scene)
    # the cube at 0.72 m is beyond the arm: the other three are planned
    assert (bound["cubes"], bound["planned"], bound["unreachable"]) == (4, 3, ["cube_03"])
    assert bound["motion_s"] > 0 and bound["grip_s"] > 0
    assert bound["cubes_per_sim_min"] == pytest.approx(60.0 * 3 / (bound["motion_s"] + bound["grip_s"]))
    assert bound["compute_s"] > 0


def test_a_calibrate_run_shows_its_calibration_errors(bench, scene, tmp_path):
    calibration = {"camera_info": {"fx_percent": -0.04, "fy_percent": -0.04, "cx_px": 0.1, "cy_px": 0.0},
                   "hand_eye": {"translation_mm": 1.49, "rotation_deg": 0.087}}
    run = _run_dir(tmp_path, "cal", _final(scene, {"cube_00": 0, "cube_01": 1, "cube_02": 1}, 30.0),
                   _report(scene, 30.0, 0.5, 0, 0.0), verdict={"success": True, "calibration": calibration})
    plain = _run_dir(tmp_path, "plain", _final(scene, {"cube_00": 0, "cube_01": 1, "cube_02": 1}, 30.0),
                     _report(scene, 30.0, 0.5, 0, 0.0), verdict={"success": True})
    from dataclasses import replace
    row = bench.summarize_run(replace(scene, name="cal"), run, 0, 20.0, False, REACHABLE)
    other = bench.summarize_run(replace(scene, name="plain"), plain, 0, 20.0, False, REACHABLE)
    assert (row["calib_mm"], row["calib_deg"], row["calib_fx_pct"]) == (1.49, 0.087, -0.04)
    assert other["calib_mm"] is None
    tot = bench.totals([row, other])
    assert tot["calib_mm"] == 1.49 and tot["calib_deg"] == 0.087
    md = bench.markdown(bench.build_result([row, other], "full", "scripts/benchmark.sh --calibrate", tmp_path / "o"))
    assert "camera pose at most 1.49 mm, 0.087 deg from the truth" in md
    assert "calib mm" in md.splitlines()[next(i for i, line in enumerate(md.splitlines()) if line.startswith("| scene"))]


def test_percentile_and_format(bench):
    assert bench._percentile([], 95) is None
    assert bench._percentile([1.0, 2.0, 3.0, 4.0, 5.0], 50) == 3.0
    assert bench._percentile([0.0, 10.0], 95) == pytest.approx(9.5)
    assert bench.fmt(None) == "n/a" and bench.fmt(True) == "yes" and bench.fmt(1.234, 2) == "1.23"
    assert not math.isnan(bench._mean([1.0, 3.0]))


def test_scene_sets_are_valid_and_fixed(bench):
    from cube_sorter_robot.scene import validate_scene
    quick = bench.scene_set(True)
    full = bench.scene_set(False)
    assert [s.name for s in quick] == [s.name for s in bench.scene_set(True)]
    assert [c.x_m for c in quick[1].cubes] == [c.x_m for c in bench.scene_set(True)[1].cubes]  # seeded
    for s in quick + full:
        validate_scene(s)
    sizes = {len(s.cubes) for s in full}
    assert {5, 10, 20, 30} <= sizes
    assert max(max(c.layer for c in s.cubes) + 1 for s in full) == 10
    assert max(len({c.marker_id for c in s.cubes}) for s in full) == 6
    assert len({s.name for s in full}) == len(full)
