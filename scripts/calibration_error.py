#!/usr/bin/env python3
"""How far a run's calibrated files are from the simulated camera's truth (a judge: it reads truth).

    scripts/calibration_error.py --dir REPORT/calibration [--out REPORT/calibration.json]

DIR holds camera_info/{sim,calibrated}.yaml and hand_eye/{sim,calibrated}.yaml (as
scripts/sort_cubes.sh --calibrate leaves them; sim.yaml is scripts/write_sim_ground_truth.py's
truth). Prints one line per file and writes the figures as JSON (atomically):
fx, fy [% of the true value], cx, cy [px], the hand-eye pose [mm, deg]. A calibrated file that
is missing is reported as such (null in the JSON), exit 1.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def errors(directory: Path) -> dict:
    from cube_sorter_vision.camera_info import load_camera_info
    from cube_sorter_vision.hand_eye import load_hand_eye
    from cube_sorter_vision.hand_eye_calibration import pose_error

    doc: dict = {"camera_info": None, "hand_eye": None}
    info = directory / "camera_info" / "calibrated.yaml"
    if info.exists():
        got, truth = load_camera_info(info).K, load_camera_info(directory / "camera_info" / "sim.yaml").K
        doc["camera_info"] = {
            "fx_percent": float(100.0 * (got[0, 0] - truth[0, 0]) / truth[0, 0]),
            "fy_percent": float(100.0 * (got[1, 1] - truth[1, 1]) / truth[1, 1]),
            "cx_px": float(got[0, 2] - truth[0, 2]), "cy_px": float(got[1, 2] - truth[1, 2])}
    hand_eye = directory / "hand_eye" / "calibrated.yaml"
    if hand_eye.exists():
        t_m, r_deg = pose_error(load_hand_eye(hand_eye), load_hand_eye(directory / "hand_eye" / "sim.yaml"))
        doc["hand_eye"] = {"translation_mm": 1000.0 * t_m, "rotation_deg": r_deg}
    return doc


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dir", required=True, type=Path, help="the run's calibration directory")
    ap.add_argument("--out", type=Path, help="write the figures here as JSON")
    args = ap.parse_args()
    doc = errors(args.dir)
    c, h = doc["camera_info"], doc["hand_eye"]
    print("calibration against the truth: camera "
          + (f"fx {c['fx_percent']:+.3f} %, fy {c['fy_percent']:+.3f} %, cx {c['cx_px']:+.2f} px, "
             f"cy {c['cy_px']:+.2f} px" if c else "not calibrated")
          + "; hand-eye " + (f"{h['translation_mm']:.2f} mm, {h['rotation_deg']:.3f} deg" if h else "not calibrated"))
    if args.out:
        from cube_sorter_robot.files import write_text_atomic

        write_text_atomic(args.out, json.dumps(doc, indent=2) + "\n")
    return 0 if c and h else 1


if __name__ == "__main__":
    sys.exit(main())
