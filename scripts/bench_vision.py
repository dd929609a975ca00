#!/usr/bin/env python3
"""Accuracy and speed of the marker detector on rendered scenes, against ground truth.

    . scripts/env.sh && python scripts/bench_vision.py --scenes 20
    . scripts/env.sh && python scripts/bench_vision.py --scenes 5 --cubes 30 --layers 12 --seed 100

Renders random scenes (``random_scene``: the first column as tall as ``--layers``, the others
random, cubes 0.5..12 mm from aligned neighbours) with the simulated cage camera at its full
1920x1200 (arm turned out of view by joint 1), runs ``MarkerDetector`` with the ground-truth
calibration, and compares with the scene:

- detection time per frame (the whole detector, and bare ``detectMarkers``), median and p95,
  and their ratio per frame (wall clock inside ``detect_frame``; and CPU time, the bare call
  timed apart on the same frame, which a machine loaded by other processes distorts less),
  each frame timed ``--repeats`` times (its median);
- cube centre error in x/y (mean, p95, max), z error, yaw error (p95, max), of every top face
  matched to its cube (same id, nearest within 20 mm);
- layer errors, and for comparison the layers PnP's depth alone would give (the seed's way);
- misread ids (a detection whose nearest cube has another id, or no cube near it) and missed
  cubes: top markers the camera sees whole (ray-cast against every cube and box wall) but
  that were not detected; partly hidden top markers are counted apart;
- box marker poses through ``box_from_marker_pose`` against the box centres.

The targets (issue 4): xy <= 1 mm at p95, yaw <= 0.5 deg at p95, the layer right for every cube
up to 12 layers, no id misread. Exit status 0 when all hold, 1 otherwise.
"""
from __future__ import annotations

import argparse
import math
from dataclasses import replace
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
try:
    import cube_sorter_vision  # noqa: F401  (installed: scripts/env.sh was sourced)
except ImportError:
    # without scripts/env.sh: use the sources directly (the venv must still provide the rest)
    for package in ("cube_sorter_vision", "cube_sorter_robot"):
        sys.path.insert(0, str(ROOT / "src" / package))
os.environ.setdefault("MUJOCO_GL", "egl")

TARGET_XY_P95_M = 0.001
TARGET_YAW_P95_DEG = 0.5
MATCH_RADIUS_M = 0.02
ARM_OUT_OF_VIEW_RAD = [1.2, 0.0, 0.0, 0.0, 0.0, 0.0]


def _segment_hits_boxes(start: np.ndarray, ends: np.ndarray, centres: np.ndarray,
                        yaws: np.ndarray, halves: np.ndarray) -> np.ndarray:
    """For segments start -> ends[j] (base_link), whether each passes through any of the
    oriented boxes (centres (N, 3), yaws (N,), half extents (N, 3)); bool shape (M,)."""
    hits = np.zeros(len(ends), dtype=bool)
    for centre, yaw, half in zip(centres, yaws, halves):
        c, s = math.cos(yaw), math.sin(yaw)
        axes = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])
        origin = axes @ (start - centre)                      # (3,)
        direction = (ends - start) @ axes.T                   # (M, 3)
        with np.errstate(divide="ignore", invalid="ignore"):
            t_a = (-half - origin) / direction
            t_b = (half - origin) / direction
        t_low = np.where(np.abs(direction) < 1e-15,
                         np.where(np.abs(origin) < half, -np.inf, np.inf), np.minimum(t_a, t_b))
        t_high = np.where(np.abs(direction) < 1e-15,
                          np.where(np.abs(origin) < half, np.inf, -np.inf), np.maximum(t_a, t_b))
        enter = np.maximum(t_low.max(axis=1), 0.0)
        leave = np.minimum(t_high.min(axis=1), 1.0 - 1e-9)
        hits |= enter < leave
    return hits


def marker_visibility(scene, cube) -> float:
    """Fraction of sample points of ``cube``'s top marker (a 5x5 grid over the black square)
    the camera sees past every other cube and every box wall."""
    from cube_sorter_robot.scene import cube_top_marker_pose

    position, rotation = cube_top_marker_pose(scene, cube)
    grid = np.linspace(-0.5, 0.5, 5) * scene.cube_marker_size_m
    points = np.array([position + rotation @ np.array([u, v, 0.0]) for u in grid for v in grid])
    points[:, 2] += 1e-6
    centres, yaws, halves = [], [], []
    half_cube = scene.cube_size_m / 2.0
    for other in scene.cubes:
        if other is cube:
            continue
        centres.append(scene.cube_center(other))
        yaws.append(other.yaw_rad)
        halves.append((half_cube, half_cube, half_cube))
    for box in scene.boxes:
        outer_x, outer_y = scene.box_outer_size_m
        centres.append((box.x_m, box.y_m, scene.box_wall_height_m / 2.0))
        yaws.append(box.yaw_rad)
        halves.append((outer_x / 2.0, outer_y / 2.0, scene.box_wall_height_m / 2.0))
    camera = np.asarray(scene.camera.position_m, dtype=float)
    inside = scene.camera.sees(points)
    hidden = _segment_hits_boxes(camera, points, np.array(centres), np.array(yaws),
                                 np.array(halves)) if centres else np.zeros(len(points), bool)
    return float(np.mean(inside & ~hidden))


def render(scene, camera):
    import cv2

    cubes = [(c.name, scene.cube_center(c),
              (math.cos(c.yaw_rad / 2), 0.0, 0.0, math.sin(c.yaw_rad / 2)))
             for c in scene.cubes]
    camera.set_state(ARM_OUT_OF_VIEW_RAD, 0.05, cubes)
    return cv2.cvtColor(camera.render(), cv2.COLOR_BGR2GRAY)


def degrade(gray: np.ndarray, blur_px: float, noise_levels: float,
            rng: np.random.Generator) -> np.ndarray:
    """The rendered frame through blurrier optics and a noisy sensor (both 0: unchanged)."""
    import cv2

    if blur_px > 0:
        gray = cv2.GaussianBlur(gray, (0, 0), blur_px)
    if noise_levels > 0:
        gray = np.clip(gray + rng.normal(0.0, noise_levels, gray.shape), 0, 255).astype(np.uint8)
    return gray


def yaw_error_deg(a: float, b: float) -> float:
    return abs(math.degrees(math.atan2(math.sin(a - b), math.cos(a - b))))


def evaluate(scene, frame, stats: dict) -> None:
    """Compare one frame's detections with ``scene``; append to ``stats``."""
    from cube_sorter_robot.scene import box_from_marker_pose

    from cube_sorter_vision.detection import FACE_TOP, KIND_BOX, KIND_CUBE

    stats["time"].append(frame.total_time_s)
    stats["detect_time"].append(frame.detect_time_s)
    stats["rejected"] += len(frame.rejected)
    for r in frame.rejected:
        stats["rejection_reasons"].append(f"{scene.name}: id {r.marker_id}: {r.reason}")
    near = 0.75 * scene.cube_size_m  # a cube stands on another when its centre is over it
    tops = {id(c): c for c in scene.cubes
            if not any(o.layer == c.layer + 1 and math.hypot(o.x_m - c.x_m, o.y_m - c.y_m) < near
                       for o in scene.cubes)}
    matched = set()
    for d in frame.detections:
        if d.kind == KIND_BOX:
            try:
                box = scene.box(d.marker_id)
            except KeyError:
                stats["misread"].append(f"{scene.name}: box id {d.marker_id} is not in the scene")
                continue
            x, y, yaw = box_from_marker_pose(scene, d.position_m, d.T_base_marker[:3, :3])
            stats["box_xy"].append(math.hypot(x - box.x_m, y - box.y_m))
            stats["box_yaw"].append(yaw_error_deg(yaw, box.yaw_rad))
            continue
        assert d.kind == KIND_CUBE
        x, y = d.position_m[:2]
        if d.face != FACE_TOP:
            # the id is right when a cube of that id is where the marker is in the image
            stats["side"] += 1
            same_id = [scene.cube_center(c) for c in scene.cubes if c.marker_id == d.marker_id]
            uv, depth = scene.camera.project(same_id) if same_id else (np.zeros((0, 2)), None)
            reach_px = scene.camera.focal_length_px() * scene.cube_size_m / float(np.min(depth)) \
                if same_id else 0.0
            if not np.any(np.linalg.norm(uv - d.corners_px.mean(axis=0), axis=1) < reach_px):
                stats["misread"].append(f"{scene.name}: side face id {d.marker_id} at pixel "
                                        f"{np.round(d.corners_px.mean(axis=0)).tolist()}: no cube "
                                        "of that id there")
            elif min(math.hypot(c[0] - x, c[1] - y) for c in same_id) > scene.cube_size_m:
                stats["side_pose_bad"] += 1
            continue
        # a top face can only be the top cube of a column: match among those, in xy
        nearest = min(tops.values(), key=lambda c: math.hypot(c.x_m - x, c.y_m - y))
        distance = math.hypot(nearest.x_m - x, nearest.y_m - y)
        if distance > MATCH_RADIUS_M or nearest.marker_id != d.marker_id:
            stats["misread"].append(f"{scene.name}: top face id {d.marker_id} at "
                                    f"{np.round(d.position_m, 3).tolist()}: nearest top cube "
                                    f"{nearest.name} id {nearest.marker_id} "
                                    f"{distance * 1000:.1f} mm away")
            continue
        matched.add(id(nearest))
        truth = scene.cube_center(nearest)
        stats["xy"].append(math.hypot(*(d.position_m[:2] - truth[:2])))
        stats["z"].append(abs(d.position_m[2] - truth[2]))
        stats["yaw"].append(yaw_error_deg(d.yaw_rad, nearest.yaw_rad))
        stats["layer_offset"].append(abs(d.layer_offset))
        stats["max_layer"] = max(stats["max_layer"], nearest.layer)
        stats["corners_used_3"] += d.corners_used == 3
        if d.layer != nearest.layer:
            stats["layer_errors"].append(f"{scene.name}: {nearest.name} id {nearest.marker_id}: "
                                         f"layer {d.layer}, truth {nearest.layer}")
        pnp_layer = int(round(d.pnp_position_m[2] / scene.cube_size_m - 1.0))
        stats["pnp_layer_errors"] += pnp_layer != nearest.layer
        stats["pnp_z"].append(abs(d.pnp_position_m[2] - (nearest.layer + 1) * scene.cube_size_m))
    for key, cube in tops.items():
        visible = marker_visibility(scene, cube)
        if visible >= 1.0:
            stats["visible"] += 1
            if key not in matched:
                stats["missed"].append(f"{scene.name}: {cube.name} id {cube.marker_id} layer "
                                       f"{cube.layer} at ({cube.x_m:.3f}, {cube.y_m:.3f})")
        elif visible > 0.0:
            stats["partly_visible"] += 1
            stats["partly_detected"] += key in matched


def percentile(values, q) -> float:
    return float(np.percentile(values, q)) if len(values) else float("nan")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--scenes", type=int, default=20, help="random scenes to render (20)")
    parser.add_argument("--cubes", type=int, default=30, help="cubes per scene (30)")
    parser.add_argument("--layers", type=int, default=12, help="tallest stack (12)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the first scene (0)")
    parser.add_argument("--no-edge-refinement", action="store_true",
                        help="use ArUco's cornerSubPix corners only")
    parser.add_argument("--noise", type=float, default=0.0,
                        help="add Gaussian noise of this many grey levels (a real sensor: 2-5)")
    parser.add_argument("--blur", type=float, default=0.0,
                        help="Gaussian blur of this sigma in pixels before the noise (optics)")
    parser.add_argument("--repeats", type=int, default=5,
                        help="time the detector this many times per frame, the median (5)")
    parser.add_argument("--verbose", action="store_true", help="list every error and rejection")
    args = parser.parse_args(argv)

    from cube_sorter_robot.scene import random_scene

    from cube_sorter_vision.detection import MarkerDetector
    from cube_sorter_vision.sim_camera import SimCamera

    stats = {"time": [], "detect_time": [], "xy": [], "z": [], "yaw": [], "layer_offset": [],
             "layer_errors": [], "pnp_layer_errors": 0, "pnp_z": [], "misread": [], "missed": [],
             "visible": 0, "partly_visible": 0, "partly_detected": 0, "side": 0, "rejected": 0,
             "rejection_reasons": [], "box_xy": [], "box_yaw": [], "max_layer": 0,
             "corners_used_3": 0, "side_pose_bad": 0, "ratio": [], "cpu_ratio": []}
    render_times = []
    rng = np.random.default_rng(args.seed)
    for k in range(args.scenes):
        seed = args.seed + k
        # every other scene has a tower of --layers; the others' tallest stack cycles 2..layers
        layers = args.layers if k % 2 == 0 else min(args.layers,
                                                     2 + (k // 2) % max(1, args.layers - 1))
        scene = random_scene(args.cubes, seed, layers)
        camera = SimCamera(scene)
        t0 = time.perf_counter()
        gray = render(scene, camera)
        render_times.append(time.perf_counter() - t0)
        gray = degrade(gray, args.blur, args.noise, rng)
        detector = MarkerDetector.from_scene(scene, camera.T_base_camera(), camera.intrinsics(),
                                             refine_edges=not args.no_edge_refinement)
        detector.detect_frame(gray)  # warm-up (first call allocates)
        runs, bare_cpu, full_cpu = [], [], []
        for _ in range(max(1, args.repeats)):
            c0 = time.process_time()
            detector._aruco.detectMarkers(gray)
            c1 = time.process_time()
            runs.append(detector.detect_frame(gray))
            bare_cpu.append(c1 - c0)
            full_cpu.append(time.process_time() - c1)
        total = float(np.median([r.total_time_s for r in runs]))
        bare = float(np.median([r.detect_time_s for r in runs]))
        stats["ratio"].append(total / bare)
        stats["cpu_ratio"].append(float(np.median(full_cpu)) / max(float(np.median(bare_cpu)), 1e-9))
        evaluate(scene, replace(runs[0], total_time_s=total, detect_time_s=bare), stats)
        camera.close()

    report(args, stats, render_times)
    ok = (percentile(stats["xy"], 95) <= TARGET_XY_P95_M
          and percentile(stats["yaw"], 95) <= TARGET_YAW_P95_DEG
          and not stats["layer_errors"] and not stats["misread"])
    print("  targets              " + ("all met" if ok else "NOT met"))
    return 0 if ok else 1


def report(args, stats: dict, render_times) -> None:
    ms = 1000.0
    n_top = len(stats["xy"])
    xy, yaw, offset = stats["xy"], stats["yaw"], stats["layer_offset"]
    image = "" if not (args.noise or args.blur) else \
        f", blur {args.blur} px, noise {args.noise} grey levels"
    print(f"bench_vision: {args.scenes} random scenes of {args.cubes} cubes, stacks up to "
          f"{args.layers} layers (seeds {args.seed}..{args.seed + args.scenes - 1}), 1920x1200"
          f"{image}, edge refinement {'off' if args.no_edge_refinement else 'on'}, render "
          f"{np.median(render_times) * ms:.0f} ms/frame")
    print(f"  time per frame       detector median {np.median(stats['time']) * ms:.1f} ms, p95 "
          f"{percentile(stats['time'], 95) * ms:.1f} ms (bare detectMarkers median "
          f"{np.median(stats['detect_time']) * ms:.1f} ms, p95 "
          f"{percentile(stats['detect_time'], 95) * ms:.1f} ms)")
    print(f"  detector / bare      median {np.median(stats['ratio']):.2f}, p95 "
          f"{percentile(stats['ratio'], 95):.2f} (wall, per frame); CPU time median "
          f"{np.median(stats['cpu_ratio']):.2f}, p95 {percentile(stats['cpu_ratio'], 95):.2f}")
    if not n_top:
        print("  no top face matched")
        return
    print(f"  top faces matched    {n_top} (highest layer {stats['max_layer']}); "
          f"{stats['corners_used_3']} on 3 corners (one occluded)")
    print(f"  cube centre xy error mean {np.mean(xy) * ms:.3f} mm, p95 "
          f"{percentile(xy, 95) * ms:.3f} mm, max {np.max(xy) * ms:.3f} mm   "
          f"(target p95 <= {TARGET_XY_P95_M * ms:.1f} mm)")
    print(f"  cube centre z error  mean {np.mean(stats['z']) * ms:.3f} mm, max "
          f"{np.max(stats['z']) * ms:.3f} mm (z is the layer's: exact when the layer is right)")
    print(f"  yaw error            mean {np.mean(yaw):.3f} deg, p95 {percentile(yaw, 95):.3f} deg, "
          f"max {np.max(yaw):.3f} deg   (target p95 <= {TARGET_YAW_P95_DEG} deg)")
    print(f"  layer errors         {len(stats['layer_errors'])} of {n_top}; |size - layer| "
          f"p95 {percentile(offset, 95):.3f}, max {np.max(offset):.3f} layers (0.5: ambiguous)")
    print(f"  PnP depth alone      {stats['pnp_layer_errors']} layer errors of {n_top}; top-face z "
          f"error p95 {percentile(stats['pnp_z'], 95) * ms:.1f} mm, max "
          f"{np.max(stats['pnp_z']) * ms:.1f} mm (the seed's way, for comparison)")
    print(f"  misread ids          {len(stats['misread'])}")
    print(f"  missed cubes         {len(stats['missed'])} of {stats['visible']} top markers the "
          f"camera sees whole; partly hidden: {stats['partly_detected']} of "
          f"{stats['partly_visible']} detected, the rest refused or not found")
    print(f"  side faces           {stats['side']} kept apart (besides those merged into top "
          f"faces), {stats['side_pose_bad']} of them more than a cube off; "
          f"{stats['rejected']} markers refused")
    if stats["box_xy"]:
        print(f"  boxes                {len(stats['box_xy'])}: centre xy error max "
              f"{np.max(stats['box_xy']) * ms:.3f} mm, yaw error max "
              f"{np.max(stats['box_yaw']):.3f} deg")
    for label in ("layer_errors", "misread", "missed"):
        for line in stats[label][: None if args.verbose else 10]:
            print(f"    {label}: {line}")
    if args.verbose:
        for line in stats["rejection_reasons"]:
            print(f"    rejected: {line}")


if __name__ == "__main__":
    raise SystemExit(main())
