#!/usr/bin/env python3
"""Did a photo a plan used hide a cube that plan needed? A judge of a run's frame logs (issue 13, item 1).

    python scripts/photo_occlusion.py REPORT_DIR [REPORT_DIR ...] [--json OUT]

For every photo in REPORT_DIR/run_report.json (``photos``: the stamp of each frame a pick list was
planned from, and where the arm was: the photo pose, in place, joint 1 turned) it takes the
simulator's truth of that frame (camera_truth.jsonl, joined by stamp) and the detector's markers
(detections.jsonl). A cube *faces the camera* when its top face is free (no cube rests on it),
its centre projects into the image of the scene's true camera, and no higher cube (a tower beside
it) covers its top face in that image. A cube facing the camera with no
detection of its id within MATCH_RADIUS_M is *missed*; *occluded* when its top face meets the
arm's silhouette at the frame's true joints (cube_sorter_planner.occlusion's boxes, no margin, the
scene's true camera), otherwise a miss of the detector's own (as at the photo pose). Occluded
cubes are counted apart:
- on the table (every one of them is of the working set),
- in a box that the plan of that photo put a cube into (the run's timeline: its slots needed),
- in a box that plan did not put a cube into (the plan did not need them).
The first two must be 0. Prints one line per run and per photo with a miss; exit 1 when any
photo hid a needed cube. The simulator's truth is read here only: a judge, not a node.
"""
from __future__ import annotations

import argparse
import json
import math
import re
import sys
from pathlib import Path

import numpy as np

#: A detection of the same id within this xy distance [m] of a cube's true centre sees it.
MATCH_RADIUS_M = 0.02
_PLACED = re.compile(r"cube id (\d+) at .* -> box (\d+)")


def _faces_up(cube: dict, cubes: list[dict], size: float) -> bool:
    x, y, z = cube["position"]
    return not any(math.hypot(o["position"][0] - x, o["position"][1] - y) < 0.5 * size
                   and 0.5 * size < o["position"][2] - z < 1.5 * size for o in cubes if o is not cube)


def _top(cube: dict, size: float):
    """A cube's top face (a thin Watched prism) from its true pose (its yaw about base z)."""
    from cube_sorter_planner.occlusion import Watched

    w, _, _, z = cube["quaternion_wxyz"]
    x, y, h = cube["position"]
    return Watched((x, y), 2.0 * math.atan2(z, w), size, h + 0.5 * size - 1e-3, h + 0.5 * size, cube["name"])


def _boxes_filled_after(timeline: list[dict], photos: list[dict]) -> list[set]:
    """Per photo, the boxes a cube was placed into before the next photo (the plan's places)."""
    out = []
    times = [p["sim_s"] for p in photos] + [math.inf]
    for k in range(len(photos)):
        boxes, box = set(), None
        for t in timeline:
            if not times[k] - 1e-6 <= t["sim_s"] < times[k + 1] - 1e-6:
                continue
            m = _PLACED.search(t["why"]) if t["state"] == "SORT_CUBE" else None
            if m:
                box = int(m.group(2))
            elif t["state"] == "ORDER" and t["why"].endswith(" placed") and box is not None:
                boxes.add(box)
                box = None
        out.append(boxes)
    return out


def judge_run(run_dir: Path) -> dict:
    from cube_sorter_planner.occlusion import CameraModel, Watched, _convex_within, hidden, outlines
    from cube_sorter_robot.files import read_json_lines
    from cube_sorter_robot.kinematics import CrsKinematics
    from cube_sorter_robot.outcome import box_containing
    from cube_sorter_robot.scene import load_scene

    scene = load_scene(str(run_dir / "scene.yaml"))
    report = json.loads((run_dir / "run_report.json").read_text())
    photos = report.get("photos")
    if photos is None:     # a run from before the photo log: every frame, where the arm was unknown
        photos = [{"stamp_ns": int(round(float(f["stamp"]) * 1e9)), "where": "not logged", "sim_s": float(f["stamp"])}
                  for f in read_json_lines(run_dir / "detections.jsonl")]
    size, cam = float(scene.cube_size_m), scene.camera
    K, T_cb = cam.camera_matrix(), np.linalg.inv(cam.T_base_optical())
    true_camera = CameraModel(K, np.zeros(5), cam.width_px, cam.height_px, cam.T_base_optical())
    kinematics = CrsKinematics()
    boxes = [{"marker_id": b.marker_id, "position": [b.x_m, b.y_m, 0.0], "yaw": b.yaw_rad,
              "inner_size": list(scene.box_inner_size_m)} for b in scene.boxes]
    truth = {round(float(t["stamp"]), 6): t for t in read_json_lines(run_dir / "camera_truth.jsonl")}
    seen = {round(float(f["stamp"]), 6): f for f in read_json_lines(run_dir / "detections.jsonl")}
    filled = _boxes_filled_after(report.get("timeline", []), photos)
    out = {"run": str(run_dir), "photos": len(photos), "by_where": {}, "judged": 0, "facing": 0, "missed": 0,
           "occluded_table": 0, "occluded_needed_box": 0, "occluded_other_box": 0, "misses": []}
    for photo, needed in zip(photos, filled):
        where = photo["where"] if photo["where"] in ("photo pose", "in place", "not logged") else "turned"
        out["by_where"][where] = out["by_where"].get(where, 0) + 1
        stamp = round(photo["stamp_ns"] * 1e-9, 6)
        t, f = truth.get(stamp), seen.get(stamp)
        if t is None or f is None:
            continue
        out["judged"] += 1
        cubes = t["cubes"]
        tops = [_top(c, size) for c in cubes]
        bodies = outlines(true_camera, [Watched(w.xy_m, w.yaw_rad, size, w.top_z_m - size, w.top_z_m, "") for w in tops])
        faces = outlines(true_camera, tops)
        for i, c in enumerate(cubes):
            p = np.asarray(c["position"], float)
            pc = T_cb[:3, :3] @ p + T_cb[:3, 3]
            u, v = (K[0, 0] * pc[0] / pc[2] + K[0, 2], K[1, 1] * pc[1] / pc[2] + K[1, 2])
            if pc[2] <= 0 or not (0 <= u < cam.width_px and 0 <= v < cam.height_px) or not _faces_up(c, cubes, size):
                continue
            if any(o["position"][2] > p[2] + 0.5 * size and _convex_within(faces.hulls[i], bodies.hulls[j], 0.0)
                   for j, o in enumerate(cubes)):
                continue                                   # behind a tower: no arm needed to hide it
            out["facing"] += 1
            if any(d.get("kind") == "cube" and d["id"] == c["marker_id"]
                   and math.hypot(d["position"][0] - p[0], d["position"][1] - p[1]) <= MATCH_RADIUS_M
                   for d in f.get("detections", [])):
                continue
            box = box_containing(boxes, c["position"], size, float(scene.box_wall_height_m))
            if not hidden(true_camera, kinematics, t["joints"], [tops[i]], margin_px=0.0):
                kind = "missed"
            else:
                kind = "occluded_" + ("table" if box is None else "needed_box" if box in needed else "other_box")
            out[kind] += 1
            out["misses"].append({"stamp": stamp, "where": photo["where"], "cube": c["name"],
                                  "marker_id": c["marker_id"], "box": box, "kind": kind,
                                  "position": [round(float(v), 3) for v in p]})
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("runs", nargs="+", type=Path, help="report directories of sort_cubes.sh runs")
    ap.add_argument("--json", type=Path, help="write the figures here")
    args = ap.parse_args(argv)
    results, bad = [], False
    for run in args.runs:
        if not (run / "run_report.json").is_file():
            print(f"photo_occlusion: {run}: no run_report.json (give a sort_cubes.sh --report directory)",
                  file=sys.stderr)
            return 2
        r = judge_run(run)
        results.append(r)
        where = ", ".join(f"{n} {k}" for k, n in sorted(r["by_where"].items()))
        print(f"{run}: {r['photos']} photos ({where}); {r['judged']} judged, {r['facing']} cubes facing the camera; "
              f"occluded by the arm: {r['occluded_table']} on the table, {r['occluded_needed_box']} in boxes the "
              f"plan filled, {r['occluded_other_box']} in other boxes; {r['missed']} missed by the detector "
              "where the arm was not")
        for m in r["misses"]:
            print(f"    {m['stamp']:.2f} s ({m['where']}): {m['cube']} id {m['marker_id']} at {m['position']} "
                  f"{m['kind']}")
        bad |= r["occluded_table"] + r["occluded_needed_box"] > 0
    if args.json:
        args.json.write_text(json.dumps(results, indent=2) + "\n")
    return 1 if bad else 0


if __name__ == "__main__":
    raise SystemExit(main())
