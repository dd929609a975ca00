#!/usr/bin/env python3
"""Write the simulated camera's ground truth (intrinsics, pose in base_link) for a scene.

    scripts/write_sim_ground_truth.py [--scene config/scenes/default.yaml] [--out config]

Writes OUT/camera_info/sim_default.yaml and OUT/hand_eye/sim_default.yaml. These are what the
camera and hand-eye calibrations must recover in simulation; the simulated main job uses them
until it calibrates itself. Run with the workspace sourced (. scripts/env.sh).
"""
import argparse
import sys
from pathlib import Path


def main() -> int:
    root = Path(__file__).resolve().parents[1]
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", default=str(root / "config/scenes/default.yaml"))
    ap.add_argument("--out", default=str(root / "config"))
    ap.add_argument("--name", default="sim_default")
    args = ap.parse_args()
    from cube_sorter_robot.scene import SceneError, load_scene
    from cube_sorter_vision.camera_info import CameraIntrinsics, save_camera_info
    from cube_sorter_vision.hand_eye import save_hand_eye
    import numpy as np

    try:
        scene = load_scene(args.scene)
    except SceneError as exc:
        print(f"write_sim_ground_truth: {exc}", file=sys.stderr)
        return 1
    cam = scene.camera
    intr = CameraIntrinsics(cam.width_px, cam.height_px, cam.camera_matrix(), np.zeros(5),
                            camera_name="sim_cage_camera")
    shown = Path(args.scene).resolve()
    shown = shown.relative_to(root) if shown.is_relative_to(root) else shown
    note = f"ground truth of the simulated cage camera of scene '{scene.name}' ({shown})"
    p1 = save_camera_info(intr, Path(args.out) / "camera_info" / f"{args.name}.yaml", comment=note)
    p2 = save_hand_eye(cam.T_base_optical(), Path(args.out) / "hand_eye" / f"{args.name}.yaml", source=note)
    print(f"wrote {p1} and {p2}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
