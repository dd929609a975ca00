#!/usr/bin/env python3
"""What the camera saw before and after a run, per box: the verdict of a run without ground truth.

    scripts/seen_summary.py --report DIR --cell FILE [--out DIR/seen_by_camera.json]

From the first and the last frame of DIR/detections.jsonl (marker_detector_node's frame log):
per box (its marker, the cell's box geometry: cube_sorter_planner.workspace.CellGeometry) the
cube ids whose centre lies inside it, and the cubes seen outside every box. On the real cell this
is all there is to judge by (sort_cubes.sh --real prints it); in simulation it stands beside the
ground truth. Writes the JSON atomically; exit 0 when the last frame shows no cube outside the
boxes, 1 when it does, 2 when the frame log has no frame.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def frames(path: Path) -> list[dict]:
    out = []
    for line in path.read_text().splitlines():
        try:
            doc = json.loads(line)
        except json.JSONDecodeError:
            continue                            # a line cut by a node's death: skipped
        if isinstance(doc, dict) and isinstance(doc.get("detections"), list):
            out.append(doc)
    return out


def per_box(frame: dict, geometry) -> dict:
    """{"boxes": {id: [cube ids inside]}, "outside": [cube ids], "counts": {...}} of one frame: the
    ids are of the cubes whose top is seen; the counts add the stack each stands on (its layer)."""
    from cube_sorter_robot.motion import BoxObstacle

    places = [geometry.box_of_marker(int(d["id"]), d["position"], float(d["yaw"]))
              for d in frame["detections"] if d.get("kind") == "box"]
    boxes = {b.marker_id: BoxObstacle(center_xy_m=(b.x_m, b.y_m), yaw_rad=b.yaw_rad,
                                      inner_size_m=geometry.box_inner_size_m) for b in places}
    inside = {box_id: [] for box_id in sorted(boxes)}
    outside = []
    counts = {str(box_id): 0 for box_id in sorted(boxes)} | {"outside": 0}
    for d in frame["detections"]:
        if d.get("kind") == "box":
            continue
        x, y = float(d["position"][0]), float(d["position"][1])
        for box_id, box in boxes.items():
            if box.contains_xy(x, y):
                inside[box_id].append(int(d["id"]))
                counts[str(box_id)] += max(int(d.get("layer", 0)), 0) + 1
                break
        else:
            outside.append(int(d["id"]))
            counts["outside"] += max(int(d.get("layer", 0)), 0) + 1
    return {"stamp": frame.get("stamp"), "boxes": {str(k): sorted(v) for k, v in inside.items()},
            "outside": sorted(outside), "counts": counts}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--report", required=True, type=Path, help="the run's report directory")
    ap.add_argument("--cell", required=True, help="the run's cell file")
    ap.add_argument("--out", type=Path, help="default REPORT/seen_by_camera.json")
    args = ap.parse_args()
    from cube_sorter_planner.workspace import CellGeometry
    from cube_sorter_robot.cell import load_cell
    from cube_sorter_robot.files import write_text_atomic

    geometry = CellGeometry.of_cell(load_cell(args.cell))
    log = args.report / "detections.jsonl"
    seen = frames(log) if log.exists() else []
    if not seen:
        print(f"seen by the camera: no frame in {log}")
        return 2
    doc = {"before": per_box(seen[0], geometry), "after": per_box(seen[-1], geometry), "frames": len(seen)}
    write_text_atomic(args.out or args.report / "seen_by_camera.json", json.dumps(doc, indent=2) + "\n")
    for when in ("before", "after"):
        d = doc[when]
        n = d["counts"]
        boxes = ", ".join(f"box {k}: {n[k]}" + (f" (tops {', '.join(map(str, v))})" if v else "")
                          for k, v in d["boxes"].items())
        print(f"seen by the camera {when}: {boxes}; outside the boxes: {n['outside']}"
              + (f" (tops {', '.join(map(str, d['outside']))})" if d["outside"] else "")
              + " (cubes, counting the stacks under the tops seen)")
    return 0 if not doc["after"]["outside"] else 1


if __name__ == "__main__":
    sys.exit(main())
