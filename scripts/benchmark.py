#!/usr/bin/env python3
"""Benchmark suite: run the main job on a fixed set of seeded scenes and tabulate how it did.

    benchmark.py [--quick] [--out DIR] [--previous DIR] [--timeout SECONDS] [--only NAME ...] [--params DIR]
    benchmark.py --stress N [--seed S] [--out DIR] [--timeout SECONDS] [--rejudge]

Builds the scenes (random_scene with fixed seeds and hand-written scenes), validates and saves
them into OUT/scenes/, runs ``scripts/sort_cubes.sh --scene FILE --report OUT/runs/<name>`` for
each one after the other (its output in OUT/runs/<name>.log; a failed or timed-out run is
recorded as such and the suite goes on), then reads each run's files and writes
OUT/benchmark.md (table, totals, the speed table, command, date), OUT/benchmark.json (every
figure) and PNG plots. The speed table (also printed at the end) sets each scene's cubes per
simulated minute beside its motion-only bound: scripts/bench_motion.py's motion_bound, computed
once per scene before its run.

--stress runs the stress set instead: N scenes of the stress profile, scene i from seed S + i
(default S = 1000), with a table of seed, size, options, sorted/reachable, lost, verdict and
failure reason classes, and a summary (scripts/benchmark_stress.py; OUT/stress.md, stress.json).

--params DIR runs sort_cubes.sh with --params DIR (node parameter files from DIR where it has
them). The table's photo columns: where each photo was taken (at the photo pose / after a turn of
joint 1 / in place, coordinator_node's photo_where_clear) and the cubes a plan needed that its
photo's arm hid (scripts/photo_occlusion.py); both must be judged from the frame logs.

Success is judged only from the simulator's ground truth: final_state.json, through
cube_sorter_robot.outcome.judge. Figures the run files do not hold are reported as "n/a".
Run it through scripts/benchmark.sh (sets up and sources the workspace).
"""
from __future__ import annotations

import argparse
import datetime as _dt
import json
import math
import os
import shlex
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "src" / "cube_sorter_robot"))

from cube_sorter_robot.files import write_text_atomic  # noqa: E402
from cube_sorter_robot.scene import (  # noqa: E402
    load_scene, random_scene, save_scene, scene_from_dict, scene_to_dict, validate_scene)

NA = "n/a"

# the box layout and dimensions of config/scenes/small.yaml and default.yaml
_BASE = {
    "dictionary": "DICT_4X4_50",
    "cube": {"size": 0.04, "marker_size": 0.03},
    "box": {"inner_size": [0.14, 0.14], "wall_height": 0.05, "marker_size": 0.05},
    "box_marker_ids": [0, 1, 2, 3],
}


def _hand(name: str, boxes: list[dict], cubes: list[dict]) -> dict:
    return {"name": name, **json.loads(json.dumps(_BASE)), "boxes": boxes, "cubes": cubes}


def _out_of_reach_dict() -> dict:
    """Two boxes, a 2-layer stack and loose cubes, one cube at 0.72 m: inside the sector, out
    of the arm's reach (nominal 0.33..0.62 m); the system must report and skip it."""
    return _hand("out_of_reach", [
        {"marker_id": 0, "x": 0.33, "y": -0.33, "yaw": -1.5708},
        {"marker_id": 1, "x": 0.33, "y": 0.33, "yaw": 1.5708}], [
        {"marker_id": 10, "x": 0.45, "y": -0.05, "yaw": 0.2},
        {"marker_id": 11, "x": 0.45, "y": -0.05, "yaw": 0.2, "layer": 1},
        {"marker_id": 11, "x": 0.42, "y": 0.10, "yaw": 0.4},
        {"marker_id": 10, "x": 0.72, "y": 0.0, "yaw": 0.0},
    ])


def _touching_dict() -> dict:
    """A row of three touching cubes and an L of touching cubes: the grasp rule decides which
    can be taken first (fingers need free space either side)."""
    return _hand("touching", [
        {"marker_id": 0, "x": 0.33, "y": -0.33, "yaw": -1.5708},
        {"marker_id": 1, "x": 0.33, "y": 0.33, "yaw": 1.5708},
        {"marker_id": 2, "x": 0.55, "y": 0.0, "yaw": 0.0}], [
        {"marker_id": 10, "x": 0.40, "y": -0.12, "yaw": 0.0},
        {"marker_id": 11, "x": 0.44, "y": -0.12, "yaw": 0.0},
        {"marker_id": 12, "x": 0.48, "y": -0.12, "yaw": 0.0},
        {"marker_id": 11, "x": 0.40, "y": 0.12, "yaw": 0.0},
        {"marker_id": 10, "x": 0.44, "y": 0.12, "yaw": 0.0},
        {"marker_id": 12, "x": 0.40, "y": 0.16, "yaw": 0.0},
        {"marker_id": 10, "x": 0.40, "y": 0.16, "yaw": 0.0, "layer": 1},
    ])


def _boxes_edge_dict() -> dict:
    """Boxes with their centres near the outer edge of the reach (0.58..0.60 m), tabs turned
    towards the camera, cubes in the middle of the workspace."""
    cam = scene_to_dict(random_scene(0, seed=0, max_layers=1, n_ids=1, n_boxes=1))["camera"]
    cx, cy = cam["position"][0], cam["position"][1]
    boxes = []
    for marker_id, (r, az) in zip((0, 1, 2), ((0.58, -40.0), (0.60, 0.0), (0.58, 40.0))):
        x, y = round(r * math.cos(math.radians(az)), 4), round(r * math.sin(math.radians(az)), 4)
        boxes.append({"marker_id": marker_id, "x": x, "y": y,
                      "yaw": round(math.atan2(y - cy, x - cx), 3)})
    return _hand("boxes_edge", boxes, [
        {"marker_id": 10, "x": 0.38, "y": -0.06, "yaw": 0.1},
        {"marker_id": 11, "x": 0.38, "y": -0.06, "yaw": 0.1, "layer": 1},
        {"marker_id": 12, "x": 0.38, "y": 0.08, "yaw": -0.2},
        {"marker_id": 10, "x": 0.40, "y": 0.17, "yaw": 0.5},
        {"marker_id": 11, "x": 0.40, "y": -0.17, "yaw": -0.5},
        {"marker_id": 12, "x": 0.36, "y": 0.0, "yaw": 0.0},
    ])


def _random(name: str, n: int, seed: int, layers: int, ids: int, boxes: int):
    from dataclasses import replace
    scene = replace(random_scene(n, seed=seed, max_layers=layers, n_ids=ids, n_boxes=boxes), name=name)
    validate_scene(scene)
    return scene


def scene_set(quick: bool) -> list:
    """The fixed benchmark scenes (Scene objects, validated), in run order."""
    if quick:
        return [
            _random("q05_ids2_l2", 5, 101, 2, 2, 2),
            _random("q10_ids3_l4", 10, 102, 4, 3, 3),
            scene_from_dict(_out_of_reach_dict(), "benchmark:out_of_reach"),
        ]
    return [
        _random("n05_ids2_l1", 5, 201, 1, 2, 2),
        _random("n10_ids3_l4", 10, 202, 4, 3, 3),
        _random("n20_ids4_l6", 20, 203, 6, 4, 3),
        _random("n30_ids5_l8", 30, 204, 8, 5, 3),
        _random("n30_ids6_l10", 30, 205, 10, 6, 3),
        _random("n12_ids2_l10", 12, 206, 10, 2, 2),
        scene_from_dict(_touching_dict(), "benchmark:touching"),
        scene_from_dict(_out_of_reach_dict(), "benchmark:out_of_reach"),
        scene_from_dict(_boxes_edge_dict(), "benchmark:boxes_edge"),
    ]


# ------------------------------------------------------------------------------------------
# reading one run
# ------------------------------------------------------------------------------------------

def _load_json(path: Path):
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None


def _percentile(values: list[float], q: float) -> float | None:
    if not values:
        return None
    s = sorted(values)
    k = (len(s) - 1) * q / 100.0
    lo, hi = math.floor(k), math.ceil(k)
    return s[lo] + (s[hi] - s[lo]) * (k - lo)


def _mean(values: list[float]) -> float | None:
    return sum(values) / len(values) if values else None


#: A detection belongs to the nearest same-id cube of the ground truth within this xy radius [m];
#: farther, it is counted as unmatched (a cube seen where none of its id is).
MATCH_RADIUS_M = 0.02


def detection_figures(scene, run_dir: Path) -> dict:
    """Detector figures of one run from its frame logs (no rclpy): detections.jsonl (the
    detector: per frame its stamp, times and detections) joined by stamp with camera_truth.jsonl
    (the simulated camera: per frame the simulator's pose of every cube it rendered).

    Every cube detection is matched to the nearest cube of its id in the truth of its frame;
    cubes inside a box are left out (the layers of the table do not apply there). Returns
    lists ``xy_errors_m``, ``z_errors_m``, and counts ``layer_errors`` (detected layer against
    round((z_centre - size/2) / size) of the truth), ``detections_matched``, ``unmatched``,
    ``frames``, ``frames_with_truth``, plus ``detection_ms`` (image in to detections out, per
    frame), ``detect_markers_ms`` (the bare ArUco detection part of it) and
    ``detection_vs_bare_ms`` (both, [total, bare], for the frames that log both)."""
    from cube_sorter_robot.files import read_json_lines
    from cube_sorter_robot.outcome import box_containing

    frames = read_json_lines(run_dir / "detections.jsonl")
    truth = {round(float(t["stamp"]), 6): t.get("cubes", [])
             for t in read_json_lines(run_dir / "camera_truth.jsonl") if "stamp" in t}
    boxes = [{"marker_id": b.marker_id, "position": [b.x_m, b.y_m, 0.0], "yaw": b.yaw_rad,
              "inner_size": list(scene.box_inner_size_m)} for b in scene.boxes]
    size = float(scene.cube_size_m)
    out = {"frames": len(frames), "frames_with_truth": 0, "xy_errors_m": [], "z_errors_m": [],
           "layer_errors": 0, "detections_matched": 0, "unmatched": 0,
           "detection_ms": [float(f["total_ms"]) for f in frames if "total_ms" in f],
           "detect_markers_ms": [float(f["detect_ms"]) for f in frames if "detect_ms" in f],
           "detection_vs_bare_ms": [[float(f["total_ms"]), float(f["detect_ms"])] for f in frames
                                    if "total_ms" in f and "detect_ms" in f]}
    for f in frames:
        cubes = truth.get(round(float(f.get("stamp", -1.0)), 6))
        if cubes is None:
            continue
        out["frames_with_truth"] += 1
        for d in f.get("detections", []):
            if d.get("kind") != "cube":
                continue
            x, y, z = d["position"]
            best = None
            for c in cubes:
                if c["marker_id"] != d["id"]:
                    continue
                cx, cy, cz = c["position"]
                dist = math.hypot(x - cx, y - cy)
                if dist <= MATCH_RADIUS_M and (best is None or dist < best[0]):
                    best = (dist, c)
            if best is None:
                out["unmatched"] += 1
                continue
            dist, c = best
            if box_containing(boxes, c["position"], size, float(scene.box_wall_height_m)) is not None:
                continue
            out["detections_matched"] += 1
            out["xy_errors_m"].append(dist)
            out["z_errors_m"].append(abs(z - c["position"][2]))
            if int(d["layer"]) != int(round((c["position"][2] - size / 2) / size)):
                out["layer_errors"] += 1
    return out


def summarize_run(scene, run_dir: Path, rc: int | None, wall_s: float | None, timed_out: bool,
                  reachable: dict | None = None, bound: dict | None = None) -> dict:
    """Every figure of one scene's run, from its files; success only from final_state.json.
    ``bound``: the scene's motion_bound (None: its speed figures n/a)."""
    from cube_sorter_robot.outcome import judge

    layers = max((c.layer for c in scene.cubes), default=-1) + 1
    row = {"scene": scene.name, "cubes": len(scene.cubes),
           "ids": len({c.marker_id for c in scene.cubes}), "boxes": len(scene.boxes),
           "max_layers": layers, "rc": rc, "wall_s": wall_s, "run_dir": str(run_dir)}
    final = _load_json(run_dir / "final_state.json")
    report = _load_json(run_dir / "run_report.json")
    if timed_out:
        row["status"] = "timeout"
    elif final is None:
        row["status"] = "no final_state"
    elif rc not in (0, 1):
        row["status"] = f"failed (rc {rc})"
    else:
        row["status"] = "finished"
    if final is not None:
        v = judge(scene, final, reachable)
        row.update(success=bool(v.success), sorted=v.sorted_count, reachable=v.reachable_count,
                   misplaced=v.misplaced, lost=v.lost, verdict=v.message,
                   unsorted_reachable=list(v.unsorted_reachable),
                   lost_cubes=[c.name for c in v.cubes if c.lost])
        sim = float(final.get("sim_time", 0.0))
    else:
        row.update(success=False, sorted=0, reachable=None, misplaced=None, lost=None,
                   verdict=row["status"])
        sim = None
    if report and report.get("timings", {}).get("total_sim_s"):
        sim = float(report["timings"]["total_sim_s"])
    row["sim_s"] = sim
    n_sorted = row["sorted"] or 0
    row["sim_s_per_cube"] = sim / n_sorted if sim and n_sorted else None
    row["cubes_per_sim_min"] = 60.0 * n_sorted / sim if sim else None
    phases = (report or {}).get("timings", {}).get("phases", {})
    for ph in ("perceive", "plan", "move", "grip"):
        row[f"{ph}_sim_s"] = phases.get(ph, {}).get("sim_s")
        row[f"{ph}_wall_s"] = phases.get(ph, {}).get("wall_s")
    row["grasp_retries"] = (report or {}).get("counts", {}).get("grasp_retries")
    det = detection_figures(scene, run_dir)
    row["xy_errors_m"], row["z_errors_m"] = det["xy_errors_m"], det["z_errors_m"]
    row["detection_ms_per_frame"] = det["detection_ms"]
    for key, values in (("xy_err", det["xy_errors_m"]), ("z_err", det["z_errors_m"])):
        row[f"{key}_mean_mm"] = 1000 * _mean(values) if values else None
        row[f"{key}_p95_mm"] = 1000 * _percentile(values, 95) if values else None
    row["frames"] = det["frames"]
    calib = ((_load_json(run_dir / "verdict.json") or {}).get("calibration") or {})   # --calibrate runs
    hand_eye, info = calib.get("hand_eye") or {}, calib.get("camera_info") or {}
    row["calib_mm"], row["calib_deg"] = hand_eye.get("translation_mm"), hand_eye.get("rotation_deg")
    row["calib_fx_pct"] = info.get("fx_percent")
    row["detection_ms"] = _mean(det["detection_ms"]) if det["detection_ms"] else None
    row["detection_s_per_frame"] = row["detection_ms"] / 1000 if det["detection_ms"] else None
    row["detect_markers_s_per_frame"] = (_mean(det["detect_markers_ms"]) / 1000
                                         if det["detect_markers_ms"] else None)
    has_truth = det["frames_with_truth"] > 0
    row["detections_matched"] = det["detections_matched"] if has_truth else None
    row["layer_errors"] = det["layer_errors"] if has_truth else None
    row["unmatched_detections"] = det["unmatched"] if has_truth else None
    row.update(speed_figures(row, report, det["detection_vs_bare_ms"], bound))
    row.update(photo_figures(run_dir, report))
    return row


def photo_figures(run_dir: Path, report: dict | None) -> dict:
    """Where the photos were taken (at the photo pose, after a turn of joint 1, in place) and the
    cubes a plan needed that its photo's arm hid (scripts/photo_occlusion.py: on the table or in
    a box the plan filled, from the frame logs and the truth)."""
    photos = (report or {}).get("photos")
    if photos is None or not (run_dir / "scene.yaml").is_file():
        return {"photos_where": None, "photos_occluded": None, "photos_missed": None}
    where = [p["where"] for p in photos]
    pose, place = where.count("photo pose"), where.count("in place")
    judged = _script_module("photo_occlusion").judge_run(run_dir)
    return {"photos_where": f"{pose}/{len(where) - pose - place}/{place}",
            "photos_occluded": judged["occluded_table"] + judged["occluded_needed_box"],
            "photos_missed": judged["missed"]}


def _ratio(num, den):
    return num / den if num is not None and den else None


def speed_figures(row: dict, report: dict | None, detection_vs_bare_ms: list, bound: dict | None) -> dict:
    """The speed table's figures of one run (see SPEED) from its row so far, its run_report.json
    (``report``), the [total, bare detectMarkers] ms of its frames and its motion bound."""
    n_sorted = row.get("sorted") or 0
    report_sim = ((report or {}).get("timings") or {}).get("total_sim_s")
    bound = bound or {}
    out = {"detection_vs_bare_ms": detection_vs_bare_ms, "report_sim_s": report_sim,
           "bound_cubes_per_sim_min": bound.get("cubes_per_sim_min"), "bound_planned": bound.get("planned"),
           "bound_sim_s": (bound["motion_s"] + bound["grip_s"]) if "motion_s" in bound else None,
           "bound_compute_s": bound.get("compute_s"),
           "perception_share": _ratio(row.get("perceive_sim_s"), report_sim),
           "plan_ms_per_cube": (1000.0 * row["plan_wall_s"] / n_sorted
                                if row.get("plan_wall_s") is not None and n_sorted else None),
           "real_time_factor": _ratio(row.get("sim_s"), row.get("wall_s"))}
    out["bound_ratio"] = _ratio(row.get("cubes_per_sim_min"), out["bound_cubes_per_sim_min"])
    totals_ms, bare_ms = [t for t, _ in detection_vs_bare_ms], [b for _, b in detection_vs_bare_ms]
    out["detect_markers_ms"] = _mean(bare_ms)
    out["detect_ratio"] = _ratio(_mean(totals_ms), _mean(bare_ms))
    return out


def speed_totals(rows: list[dict]) -> dict:
    """The speed table's TOTAL row: ratios of sums, each over the scenes that have both parts."""
    def both(a, b):
        pairs = [(r[a], r[b]) for r in rows if r.get(a) is not None and r.get(b) is not None]
        return (sum(x for x, _ in pairs), sum(y for _, y in pairs)) if pairs else (None, None)
    pairs_ms = [p for r in rows for p in r.get("detection_vs_bare_ms", [])]
    b_planned, b_sim = both("bound_planned", "bound_sim_s")
    bound = 60.0 * b_planned / b_sim if b_sim else None
    # of bound: the scenes with a run (sim s) and a bound, their sorted per sim minute over their bound
    ran = [r for r in rows if r.get("sim_s") and r.get("bound_sim_s")]
    ran_cpm = _ratio(60.0 * sum(r.get("sorted") or 0 for r in ran), sum(r["sim_s"] for r in ran))
    ran_bound = _ratio(60.0 * sum(r["bound_planned"] for r in ran), sum(r["bound_sim_s"] for r in ran))
    perceive, report_sim = both("perceive_sim_s", "report_sim_s")
    plan_wall, plan_sorted = both("plan_wall_s", "sorted")
    run_sim, run_wall = both("sim_s", "wall_s")
    bound_compute = [r["bound_compute_s"] for r in rows if r.get("bound_compute_s") is not None]
    return {"bound_cubes_per_sim_min": bound, "bound_planned": b_planned, "bound_sim_s": b_sim,
            "bound_compute_s": sum(bound_compute) if bound_compute else None,
            "bound_ratio": _ratio(ran_cpm, ran_bound),
            "perception_share": _ratio(perceive, report_sim),
            "plan_ms_per_cube": 1000.0 * plan_wall / plan_sorted if plan_sorted else None,
            "detection_ms": _mean([t for r in rows for t in r.get("detection_ms_per_frame", [])]),
            "detect_markers_ms": _mean([b for _, b in pairs_ms]),
            "detect_ratio": _ratio(_mean([t for t, _ in pairs_ms]), _mean([b for _, b in pairs_ms])),
            "real_time_factor": _ratio(run_sim, run_wall)}


def totals(rows: list[dict]) -> dict:
    def s(key):
        vals = [r[key] for r in rows if r.get(key) is not None]
        return sum(vals) if vals else None
    errs = [e for r in rows for e in r.get("xy_errors_m", [])]
    z_errs = [e for r in rows for e in r.get("z_errors_m", [])]
    det_ms = [t for r in rows for t in r.get("detection_ms_per_frame", [])]
    sim, n_sorted = s("sim_s"), s("sorted") or 0
    return {"scenes": len(rows), "scenes_success": sum(bool(r.get("success")) for r in rows),
            "cubes": s("cubes"), "sorted": n_sorted, "reachable": s("reachable"),
            "misplaced": s("misplaced"), "lost": s("lost"), "grasp_retries": s("grasp_retries"),
            "sim_s": sim, "wall_s": s("wall_s"), "plan_wall_s": s("plan_wall_s"),
            "perceive_wall_s": s("perceive_wall_s"),
            "sim_s_per_cube": sim / n_sorted if sim and n_sorted else None,
            "cubes_per_sim_min": 60.0 * n_sorted / sim if sim else None,
            "xy_err_mean_mm": 1000 * _mean(errs) if errs else None,
            "xy_err_p95_mm": 1000 * _percentile(errs, 95) if errs else None,
            "z_err_mean_mm": 1000 * _mean(z_errs) if z_errs else None,
            "z_err_p95_mm": 1000 * _percentile(z_errs, 95) if z_errs else None,
            "detections_matched": s("detections_matched"), "layer_errors": s("layer_errors"),
            "unmatched_detections": s("unmatched_detections"), "frames": s("frames"),
            "detection_s_per_frame": _mean(det_ms) / 1000 if det_ms else None,
            "detection_s_p95": _percentile(det_ms, 95) / 1000 if det_ms else None,
            "not_timed_out": sum(r.get("status") != "timeout" for r in rows),
            "calib_mm": max((r["calib_mm"] for r in rows if r.get("calib_mm") is not None), default=None),
            "calib_deg": max((r["calib_deg"] for r in rows if r.get("calib_deg") is not None), default=None),
            **speed_totals(rows)}


# ------------------------------------------------------------------------------------------
# output
# ------------------------------------------------------------------------------------------

def fmt(v, digits: int = 1) -> str:
    if v is None:
        return NA
    if isinstance(v, bool):
        return "yes" if v else "NO"
    if isinstance(v, float):
        return f"{v:.{digits}f}"
    return str(v)


def _delta(now, before, digits=1) -> str:
    if now is None or before is None or isinstance(now, bool) or isinstance(before, bool):
        if isinstance(now, bool) and isinstance(before, bool):
            return "=" if now == before else ("fixed" if now else "REGRESSED")
        return NA
    d = now - before
    return f"{d:+.{digits}f}" if isinstance(d, float) else f"{d:+d}"


COLUMNS = [  # (header, key, digits)
    ("scene", "scene", 0), ("cubes", "cubes", 0), ("ids", "ids", 0), ("layers", "max_layers", 0),
    ("status", "status", 0), ("success", "success", 0), ("sorted", "sorted", 0),
    ("reachable", "reachable", 0), ("misplaced", "misplaced", 0), ("lost", "lost", 0),
    ("sim s", "sim_s", 1), ("sim s/cube", "sim_s_per_cube", 1),
    ("cubes/sim min", "cubes_per_sim_min", 1), ("wall s", "wall_s", 0),
    ("plan wall s", "plan_wall_s", 2), ("perceive wall s", "perceive_wall_s", 2),
    ("retries", "grasp_retries", 0), ("frames", "frames", 0), ("detect ms", "detection_ms", 1),
    ("xy err mean mm", "xy_err_mean_mm", 3), ("xy err p95 mm", "xy_err_p95_mm", 3),
    ("z err mean mm", "z_err_mean_mm", 3), ("z err p95 mm", "z_err_p95_mm", 3),
    ("layer errors", "layer_errors", 0), ("unmatched", "unmatched_detections", 0),
    ("calib mm", "calib_mm", 2), ("calib deg", "calib_deg", 3), ("calib fx %", "calib_fx_pct", 3),
    ("photos pose/turned/in place", "photos_where", 0), ("occluded", "photos_occluded", 0),
]
COMPARE = [("success", "success", 0), ("sorted", "sorted", 0), ("misplaced", "misplaced", 0),
           ("lost", "lost", 0), ("cubes/sim min", "cubes_per_sim_min", 1), ("wall s", "wall_s", 0),
           ("plan wall s", "plan_wall_s", 2), ("retries", "grasp_retries", 0),
           ("xy err p95 mm", "xy_err_p95_mm", 3), ("z err p95 mm", "z_err_p95_mm", 3),
           ("layer errors", "layer_errors", 0), ("calib mm", "calib_mm", 2),
           ("of bound", "bound_ratio", 2), ("real-time factor", "real_time_factor", 1)]
SPEED = [  # (header, key, digits): the speed table, one row per scene and TOTAL
    ("scene", "scene", 0), ("sorted", "sorted", 0), ("cubes/sim min", "cubes_per_sim_min", 1),
    ("bound cubes/sim min", "bound_cubes_per_sim_min", 1), ("of bound", "bound_ratio", 2),
    ("bound planned", "bound_planned", 0), ("perception share", "perception_share", 2),
    ("plan ms/cube", "plan_ms_per_cube", 0), ("detect ms/frame", "detection_ms", 1),
    ("bare ms/frame", "detect_markers_ms", 1), ("detect/bare", "detect_ratio", 2),
    ("wall s", "wall_s", 0), ("real-time factor", "real_time_factor", 1),
]


def _ms(seconds):
    return None if seconds is None else 1000.0 * seconds


def speed_markdown(result: dict) -> list[str]:
    """The "## Speed" section: how each figure is made, then the table (scenes and TOTAL)."""
    tot = result["totals"]
    lines = ["## Speed", "",
             "cubes/sim min: cubes sorted (ground truth) per simulated minute of the run. bound: the "
             "motion-only bound of the same scene, scripts/bench_motion.py's in-order pass "
             "(motion_bound) on the scene's truth, computed once per scene before its run "
             f"({fmt(tot.get('bound_compute_s'))} s in all): from the photo pose every cube's "
             "pick-and-place planned, highest layer first, the cubes not yet moved as obstacles, "
             "piles growing in the boxes; 60 x cubes planned (bound planned) / their motion + "
             "gripper seconds; no perception, photo moves or settling. of bound: cubes/sim min / "
             "bound (the figure to raise). perception share: perceive sim s / total sim s "
             "(run_report.json). plan ms/cube: plan wall ms / cubes sorted. detect ms/frame: "
             "marker_detector_node's image in to detections out, mean per frame; bare ms/frame: "
             "its detectMarkers part; detect/bare: the ratio of their means over the frames that "
             "log both. real-time factor: sim s / wall s of sort_cubes.sh (node start and judging "
             "included). TOTAL: ratios of sums, each over the scenes that have both parts.", "",
             "| " + " | ".join(h for h, _, _ in SPEED) + " |",
             "|" + "---|" * len(SPEED)]
    for r in result["scenes"] + [dict(tot, scene="TOTAL")]:
        lines.append("| " + " | ".join(fmt(r.get(k), d) for _, k, d in SPEED) + " |")
    return lines + [""]


def markdown(result: dict, previous: dict | None = None) -> str:
    rows, tot = result["scenes"], result["totals"]
    lines = [f"# Benchmark ({result['set']} set)", "",
             f"- date: {result['date']}", f"- command: `{result['command']}`",
             f"- commit: {result.get('commit') or NA}", "",
             "Success, sorted, misplaced and lost are judged from the simulator's ground truth "
             "(final_state.json). Detector figures come from the run's frame logs: every cube "
             "detection of every frame (detections.jsonl) against the simulator's pose of the "
             "nearest same-id cube in that frame (camera_truth.jsonl, joined by stamp; cubes "
             f"already in a box left out; farther than {MATCH_RADIUS_M * 1000:g} mm: unmatched). "
             "detect ms: image in to detections out in marker_detector_node, mean per frame.", "",
             "| " + " | ".join(h for h, _, _ in COLUMNS) + " |",
             "|" + "---|" * len(COLUMNS)]
    for r in rows:
        lines.append("| " + " | ".join(fmt(r.get(k), d) for _, k, d in COLUMNS) + " |")
    lines += ["", "## Totals", "",
              f"- scenes successful: {tot['scenes_success']}/{tot['scenes']}",
              f"- cubes sorted: {fmt(tot['sorted'])}/{fmt(tot['cubes'])} "
              f"({fmt(tot['reachable'])} reachable), misplaced {fmt(tot['misplaced'])}, "
              f"lost {fmt(tot['lost'])}, grasp retries {fmt(tot['grasp_retries'])}",
              f"- simulated {fmt(tot['sim_s'])} s, wall {fmt(tot['wall_s'], 0)} s; "
              f"{fmt(tot['sim_s_per_cube'])} sim s per sorted cube, "
              f"{fmt(tot['cubes_per_sim_min'])} cubes per simulated minute",
              f"- planning wall {fmt(tot['plan_wall_s'], 2)} s, perception wall "
              f"{fmt(tot['perceive_wall_s'], 2)} s (phase totals from run_report.json)",
              f"- xy error: mean {fmt(tot['xy_err_mean_mm'], 3)} mm, p95 "
              f"{fmt(tot['xy_err_p95_mm'], 3)} mm; z error: mean {fmt(tot['z_err_mean_mm'], 3)} mm, "
              f"p95 {fmt(tot['z_err_p95_mm'], 3)} mm; over {fmt(tot['detections_matched'])} cube "
              f"detections in {fmt(tot['frames'])} frames",
              f"- layer errors {fmt(tot['layer_errors'])}, unmatched detections "
              f"{fmt(tot['unmatched_detections'])}",
              *([f"- --calibrate: the measured camera pose at most {fmt(tot['calib_mm'], 2)} mm, "
                 f"{fmt(tot['calib_deg'], 3)} deg from the truth"] if tot.get("calib_mm") is not None else []),
              f"- detection time per frame: mean {fmt(_ms(tot['detection_s_per_frame']), 1)} ms, "
              f"p95 {fmt(_ms(tot['detection_s_p95']), 1)} ms",
              "", *speed_markdown(result)]
    if previous is not None:
        prev_rows = {r["scene"]: r for r in previous.get("scenes", [])}
        lines += [f"## Against the previous run ({previous.get('date', NA)}, "
                  f"{previous.get('out', NA)})", "",
                  "Each cell: this run / previous (change).", "",
                  "| scene | " + " | ".join(h for h, _, _ in COMPARE) + " |",
                  "|---|" + "---|" * len(COMPARE)]
        for r in rows + [dict(tot, scene="TOTAL")]:
            p = prev_rows.get(r["scene"]) if r["scene"] != "TOTAL" else previous.get("totals")
            if p is None:
                lines.append(f"| {r['scene']} | " + " | ".join(
                    f"{fmt(r.get(k), d)} / {NA}" for _, k, d in COMPARE) + " |")
                continue
            if r["scene"] == "TOTAL":  # in the totals, "success" is the count of successful scenes
                p = dict(p, success=p.get("scenes_success"))
                r = dict(r, success=r.get("scenes_success"))
            lines.append(f"| {r['scene']} | " + " | ".join(
                f"{fmt(r.get(k), d)} / {fmt(p.get(k), d)} ({_delta(r.get(k), p.get(k), d or 0)})"
                for _, k, d in COMPARE) + " |")
        gone = sorted(set(prev_rows) - {r["scene"] for r in rows})
        if gone:
            lines += ["", f"Scenes of the previous run not in this one: {', '.join(gone)}"]
        lines.append("")
    plots = result.get("plots") or []
    if plots:
        lines += ["## Plots", ""] + [f"![{Path(p).stem}]({Path(p).name})" for p in plots] + [""]
    return "\n".join(lines)


def _savefig(fig, path: Path) -> None:
    tmp = path.with_name(f".{path.stem}.tmp.png")
    fig.savefig(tmp, dpi=100)
    os.replace(tmp, path)


def plots(rows: list[dict], out: Path, previous: dict | None = None) -> list[str]:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    written = []
    prev = previous.get("scenes", []) if previous else []
    for xkey, xlabel, fname in (("cubes", "cubes in the scene", "plot_vs_cubes.png"),
                                ("max_layers", "max layers (tallest stack)", "plot_vs_layers.png")):
        fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 4))
        for data, style, label in ((prev, dict(marker="x", color="#999999"), "previous"),
                                   (rows, dict(marker="o", color="#1f77b4"), "this run")):
            if not data:
                continue
            xs = [r[xkey] for r in data]
            frac = [(r.get("sorted") or 0) / r["reachable"] if r.get("reachable") else 0.0 for r in data]
            a1.scatter(xs, frac, label=label, **style)
            for r, x, f in zip(data, xs, frac):
                if data is rows and not r.get("success"):
                    a1.annotate("fail", (x, f), fontsize=7, color="#d62728")
            cpm = [(r[xkey], r["cubes_per_sim_min"]) for r in data if r.get("cubes_per_sim_min")]
            if cpm:
                a2.scatter([c[0] for c in cpm], [c[1] for c in cpm], label=label, **style)
        a1.set_ylim(-0.05, 1.1)
        a1.set_xlabel(xlabel)
        a1.set_ylabel("sorted / reachable (ground truth)")
        a1.set_title("success")
        a2.set_xlabel(xlabel)
        a2.set_ylabel("cubes per simulated minute")
        a2.set_title("speed")
        for a in (a1, a2):
            a.grid(alpha=0.3)
            if prev:
                a.legend(fontsize=8)
        fig.tight_layout()
        _savefig(fig, out / fname)
        plt.close(fig)
        written.append(str(out / fname))
    errs = [1000 * e for r in rows for e in r.get("xy_errors_m", [])]
    z_errs = [1000 * e for r in rows for e in r.get("z_errors_m", [])]
    if errs or z_errs:
        fig, axes = plt.subplots(1, 2, figsize=(10, 4))
        for ax, data, what, colour in ((axes[0], errs, "xy", "#2ca02c"), (axes[1], z_errs, "z", "#9467bd")):
            if data:
                ax.hist(data, bins=min(40, max(5, len(data) // 10)), color=colour)
                ax.set_yscale("log")   # the few outliers stay visible beside the bulk
                p95 = _percentile(data, 95)
                ax.axvline(p95, color="#d62728", linestyle="--", label=f"p95 {p95:.3f} mm")
                ax.legend(fontsize=8)
            ax.set_xlabel(f"cube centre {what} error [mm]")
            ax.set_ylabel("detections (log scale)")
            ax.set_title(f"{what} error against ground truth, {len(data)} detections")
            ax.grid(alpha=0.3)
        fig.tight_layout()
        _savefig(fig, out / "plot_pose_error.png")
        plt.close(fig)
        written.append(str(out / "plot_pose_error.png"))
    return written


def write_outputs(result: dict, out: Path, previous: dict | None = None) -> None:
    out.mkdir(parents=True, exist_ok=True)
    result["plots"] = plots(result["scenes"], out, previous)
    write_text_atomic(out / "benchmark.json", json.dumps(result, indent=2) + "\n")
    write_text_atomic(out / "benchmark.md", markdown(result, previous))
    for name in ("benchmark.json", "benchmark.md"):  # mkstemp makes them private; a report is for everyone
        os.chmod(out / name, 0o644)


def build_result(rows: list[dict], set_name: str, command: str, out: Path, date: str | None = None) -> dict:
    commit = None
    try:
        commit = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"],
                                capture_output=True, text=True, timeout=10).stdout.strip() or None
    except (OSError, subprocess.SubprocessError):
        pass
    return {"set": set_name, "date": date or _dt.datetime.now().astimezone().isoformat(timespec="seconds"),
            "command": command, "commit": commit, "out": str(out), "scenes": rows,
            "totals": totals(rows)}


# ------------------------------------------------------------------------------------------
# running
# ------------------------------------------------------------------------------------------

def run_scene(scene_file: Path, run_dir: Path, timeout_s: float,
              extra: tuple[str, ...] = ()) -> tuple[int | None, float, bool]:
    """sort_cubes.sh on one scene (``extra``: more of its options, e.g. --calibrate); its output
    into run_dir.log. (rc, wall s, timed out)."""
    log = run_dir.with_suffix(".log")
    cmd = [str(ROOT / "scripts" / "sort_cubes.sh"), "--scene", str(scene_file), "--report", str(run_dir),
           "--timeout", str(int(timeout_s)), *extra]
    t0 = time.monotonic()
    timed_out = False
    with open(log, "w", encoding="utf-8") as fh:
        fh.write("$ " + shlex.join(cmd) + "\n")
        fh.flush()
        # own session so a hang can be stopped with everything it started
        proc = subprocess.Popen(cmd, stdout=fh, stderr=subprocess.STDOUT, start_new_session=True)
        try:
            # sort_cubes.sh stops itself after --timeout; allow it time to stop and judge
            rc = proc.wait(timeout=timeout_s + 60)
        except subprocess.TimeoutExpired:
            timed_out = True
            os.killpg(proc.pid, 15)
            try:
                proc.wait(timeout=15)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, 9)
                proc.wait()
            rc = None
    if rc == 124:
        timed_out = True
    return rc, time.monotonic() - t0, timed_out


def _script_module(stem: str):
    """scripts/<stem>.py as a module (the scripts are no package)."""
    import importlib.util

    spec = importlib.util.spec_from_file_location(stem, ROOT / "scripts" / f"{stem}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _stress_module():
    return _script_module("benchmark_stress")


def motion_bound(scene) -> dict:
    """The scene's motion-only bound: scripts/bench_motion.py's motion_bound (its in-order pass
    on the scene's truth, which a benchmark may read: it is a judge)."""
    return _script_module("bench_motion").motion_bound(scene)


def stress_main(n: int, first_seed: int, out: Path, timeout_s: float, command: str,
                rejudge: bool = False) -> int:
    """The stress set: N scenes of the stress profile, one run after the other; the table and
    the summary printed and written to OUT/stress.md and OUT/stress.json. With ``rejudge`` no
    run is made: the runs already in OUT are judged and tabulated again (exit code, wall time
    and time-out from OUT/stress.json)."""
    from cube_sorter_robot.scene import stress_arguments, stress_scene
    from cube_sorter_robot.scene import SceneError

    bs = _stress_module()
    (out / "scenes").mkdir(parents=True, exist_ok=True)
    (out / "runs").mkdir(parents=True, exist_ok=True)
    rows = []
    started = _dt.datetime.now().astimezone().isoformat(timespec="seconds")
    commit = build_result([], "stress", command, out, started)["commit"]
    before = {}
    if rejudge:
        old = _load_json(out / "stress.json") or {}
        before = {r.get("seed"): r for r in old.get("rows", [])}
        started, commit = old.get("date", started), old.get("commit", commit)
        if old.get("command"):
            command = f"{old['command']} (tabulated again: {command})"

    def result():
        return {"set": "stress", "date": started, "command": command, "commit": commit,
                "out": str(out), "first_seed": first_seed, "rows": rows, "summary": bs.summary(rows)}

    for i in range(n):
        seed = first_seed + i
        try:
            args = stress_arguments(seed)
            scene = stress_scene(seed)
        except SceneError as error:
            print(f"benchmark: stress scene {seed}: {error}", file=sys.stderr)
            return 1
        scene_file = out / "scenes" / f"{scene.name}.yaml"
        run_dir = out / "runs" / scene.name
        if rejudge:
            if not run_dir.is_dir():
                print(f"benchmark: --rejudge: no run {run_dir}", file=sys.stderr)
                return 2
            scene = load_scene(scene_file)
            old = before.get(seed, {})
            rc, wall, timed_out = old.get("rc"), float(old.get("wall_s") or 0.0), old.get("status") == "timeout"
        else:
            save_scene(scene, scene_file)
            scene = load_scene(scene_file)
            rc, wall, timed_out = run_scene(scene_file, run_dir, timeout_s)
        row = bs.stress_row(scene, args, run_dir, summarize_run(scene, run_dir, rc, round(wall, 1), timed_out))
        # bulky, in the runs' files
        for key in ("xy_errors_m", "z_errors_m", "detection_ms_per_frame", "detection_vs_bare_ms"):
            row.pop(key, None)
        rows.append(row)
        print(f"[{i + 1}/{n}] seed {seed}: {row['cubes']} cubes, {row['max_layers']} layers, "
              f"{row['options']}: {row['verdict_word']}, sorted {row['sorted']}/{fmt(row['reachable'])}, "
              f"lost {fmt(row['lost'])}, {wall:.0f} s wall; {bs.reasons_text(row['reasons'])}", flush=True)
        # partial results survive an interrupted set
        write_text_atomic(out / "stress.json", json.dumps(result(), indent=2) + "\n")
    final = result()
    write_text_atomic(out / "stress.json", json.dumps(final, indent=2) + "\n")
    text = bs.markdown(final)
    write_text_atomic(out / "stress.md", text)
    for name in ("stress.json", "stress.md"):
        os.chmod(out / name, 0o644)
    print()
    print(bs.table(rows))
    print()
    print(bs.summary_text(final["summary"]))
    print(f"\nbenchmark: {out}/stress.md")
    s = final["summary"]
    return 0 if s["scenes_success"] == s["scenes"] else 1


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="benchmark.sh", description=__doc__.split("\n\n")[0])
    p.add_argument("--quick", action="store_true", help="a small subset (3 scenes, a few minutes)")
    p.add_argument("--stress", type=int, metavar="N",
                   help="run the stress set of N random scenes instead (see --seed)")
    p.add_argument("--seed", type=int, metavar="S",
                   help="with --stress: scene i is drawn with seed S + i (default 1000)")
    p.add_argument("--rejudge", action="store_true",
                   help="with --stress and --out: run nothing, tabulate the runs in OUT again")
    p.add_argument("--out", help="output directory (default reports/benchmark-<date>)")
    p.add_argument("--previous", help="a previous output directory: its figures beside this run's")
    p.add_argument("--timeout", type=float, default=600.0, help="per scene, wall seconds (default 600)")
    p.add_argument("--only", nargs="+", metavar="NAME", help="run only these scenes of the set")
    p.add_argument("--params", metavar="DIR", help="sort_cubes.sh --params DIR: node parameter files taken from DIR")
    p.add_argument("--calibrate", action="store_true",
                   help="each scene with sort_cubes.sh --calibrate: the detector works from the camera and hand-eye "
                   "files measured in the run, not the simulator's truth; the calib columns give their errors "
                   "(compare with a run without it through --previous)")
    p.add_argument("--no-bound", action="store_true",
                   help="skip the motion-only bound of each scene (the speed table's 'bound' columns: n/a); it "
                   "costs about 3 min of planning on the full set")
    args = p.parse_args(argv)
    command = "scripts/benchmark.sh " + shlex.join(argv if argv is not None else sys.argv[1:])
    stamp = _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    if args.stress is not None:
        if args.stress < 1:
            p.error(f"--stress takes a number of scenes >= 1, not {args.stress}")
        if args.seed is not None and args.seed < 0:
            p.error(f"--seed takes a whole number >= 0, not {args.seed}")
        for option in ("quick", "previous", "only", "calibrate", "params"):
            if getattr(args, option):
                p.error(f"--{option} does not go with --stress")
        if args.rejudge and not args.out:
            p.error("--rejudge needs --out DIR (the stress set to tabulate again)")
        out = Path(args.out or ROOT / "reports" / f"stress-{stamp}").resolve()
        return stress_main(args.stress, 1000 if args.seed is None else args.seed, out, args.timeout,
                           command, args.rejudge)
    if args.seed is not None or args.rejudge:
        p.error("--seed and --rejudge go with --stress only")

    out = Path(args.out or ROOT / "reports" / f"benchmark-{stamp}").resolve()
    previous = None
    if args.previous:
        previous = _load_json(Path(args.previous) / "benchmark.json")
        if previous is None:
            print(f"benchmark: no readable {args.previous}/benchmark.json", file=sys.stderr)
            return 2
    scenes = scene_set(args.quick)
    if args.only:
        unknown = set(args.only) - {s.name for s in scenes}
        if unknown:
            print(f"benchmark: unknown scene(s) {sorted(unknown)}; the set has "
                  f"{[s.name for s in scenes]}", file=sys.stderr)
            return 2
        scenes = [s for s in scenes if s.name in args.only]
    (out / "scenes").mkdir(parents=True, exist_ok=True)
    (out / "runs").mkdir(parents=True, exist_ok=True)
    rows = []
    for i, scene in enumerate(scenes, 1):
        scene_file = out / "scenes" / f"{scene.name}.yaml"
        save_scene(scene, scene_file)
        scene = load_scene(scene_file)
        run_dir = out / "runs" / scene.name
        bound = None if args.no_bound else motion_bound(scene)   # before the run: not sharing the CPU with it
        extra = (("--calibrate",) if args.calibrate else ()) + (("--params", args.params) if args.params else ())
        rc, wall, timed_out = run_scene(scene_file, run_dir, args.timeout, extra)
        row = summarize_run(scene, run_dir, rc, round(wall, 1), timed_out, bound=bound)
        rows.append(row)
        speed = (f"bound {fmt(row['bound_cubes_per_sim_min'])}, computed in {bound['compute_s']:.1f} s"
                 if bound else "no bound: --no-bound")
        print(f"[{i}/{len(scenes)}] {scene.name}: {row['status']}, "
              f"{'SUCCESS' if row['success'] else 'FAILURE'}, sorted {row['sorted']}/{row['cubes']} "
              f"({fmt(row['reachable'])} reachable), lost {fmt(row['lost'])}, "
              f"{fmt(row['cubes_per_sim_min'])} cubes/sim min ({speed}), {wall:.0f} s wall", flush=True)
        # partial results survive an interrupted suite
        write_text_atomic(out / "benchmark.json",
                          json.dumps(build_result(rows, "quick" if args.quick else "full", command, out),
                                     indent=2) + "\n")
    result = build_result(rows, "quick" if args.quick else "full", command, out)
    write_outputs(result, out, previous)
    print("\n" + "\n".join(speed_markdown(result)))
    t = result["totals"]
    print(f"benchmark: {t['scenes_success']}/{t['scenes']} scenes successful, {t['sorted']}/{t['cubes']} cubes "
          f"sorted; {out}/benchmark.md")
    return 0 if t["scenes_success"] == t["scenes"] else 1


if __name__ == "__main__":
    sys.exit(main())
