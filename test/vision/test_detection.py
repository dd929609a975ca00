"""MarkerDetector (no ROS) on rendered scenes against ground truth, and its error paths.

Accuracy is checked at the camera's full 1920x1200 on the default scene, the 10-layer
tall_stack scene and a 12-layer tower; the other tests render at 960x600 (same field of view).
"""
import math
from dataclasses import replace

import cv2
import numpy as np
import pytest

from cube_sorter_robot.scene import (CubeSpec, box_from_marker_pose, load_scene, random_scene,
                                     validate_scene)
from cube_sorter_robot.transforms import quat_wxyz_of_yaw, rot_z
from cube_sorter_vision.camera_info import pinhole_intrinsics
from cube_sorter_vision.detection import (FACE_SIDE, FACE_TOP, KIND_BOX, KIND_CUBE, Detection,
                                          MarkerDetector, MultiFrameAverager,
                                          choose_plane_solution, draw_detections, fit_square)
from cube_sorter_vision.sim_camera import SimCamera

ARM_OUT_OF_VIEW_RAD = [1.2, 0.0, 0.0, 0.0, 0.0, 0.0]
HALF_RES = (960, 600)


def render(scene, size=None, cubes=None):
    """Grey image of ``scene`` (cubes where the scene puts them unless ``cubes`` is given as
    (name, xyz, wxyz) triples), the detector's camera model and ground truth pose."""
    camera = SimCamera(scene, *(size or (None, None)))
    try:
        if cubes is None:
            cubes = [(c.name, scene.cube_center(c), quat_wxyz_of_yaw(c.yaw_rad)) for c in scene.cubes]
        camera.set_state(ARM_OUT_OF_VIEW_RAD, 0.05, cubes)
        gray = cv2.cvtColor(camera.render(), cv2.COLOR_BGR2GRAY)
        return gray, camera.intrinsics(), camera.T_base_camera()
    finally:
        camera.close()


def top_cubes(scene):
    """The cubes nothing stands on: the only ones whose top marker the camera can see."""
    near = 0.75 * scene.cube_size_m  # a cube stands on another when its centre is over it
    return [c for c in scene.cubes
            if not any(o.layer == c.layer + 1 and math.hypot(o.x_m - c.x_m, o.y_m - c.y_m) < near
                       for o in scene.cubes)]


def yaw_error_deg(a, b):
    return abs(math.degrees(math.atan2(math.sin(a - b), math.cos(a - b))))


def check_against_truth(scene, detections, xy_tol_m=0.0015, yaw_tol_deg=1.0, must_see=None):
    """Every top face and box right; returns the matched top cubes."""
    tops = [d for d in detections if d.kind == KIND_CUBE and d.face == FACE_TOP]
    candidates = top_cubes(scene)
    matched = []
    for d in tops:
        # a top face can only be that of a cube nothing stands on: match among those, in xy
        nearest = min(candidates, key=lambda c: math.hypot(c.x_m - d.position_m[0],
                                                           c.y_m - d.position_m[1]))
        truth = scene.cube_center(nearest)
        assert nearest.marker_id == d.marker_id, f"misread: id {d.marker_id} on {nearest}"
        assert d.layer == nearest.layer, f"{nearest.name}: layer {d.layer}, truth {nearest.layer}"
        xy_error = math.hypot(*(d.position_m[:2] - truth[:2]))
        assert xy_error < xy_tol_m, f"{nearest.name}: xy error {xy_error * 1000:.2f} mm"
        assert abs(d.position_m[2] - truth[2]) < 1e-9
        assert yaw_error_deg(d.yaw_rad, nearest.yaw_rad) < yaw_tol_deg, nearest.name
        assert d.views == 1 and d.corners_px.shape == (4, 2)
        assert d.reprojection_error_px < 1.0
        matched.append(nearest)
    assert len({c.name for c in matched}) == len(matched), "a cube was reported twice"
    for name in must_see or ():
        assert name in {c.name for c in matched}, f"{name} was not detected"
    boxes = {d.marker_id: d for d in detections if d.kind == KIND_BOX}
    assert set(boxes) == {b.marker_id for b in scene.boxes}
    for box in scene.boxes:
        d = boxes[box.marker_id]
        assert d.layer == -1 and d.face == FACE_TOP
        assert abs(d.position_m[2] - 0.002) < 1e-9
        assert d.T_base_marker[2, 2] == pytest.approx(1.0)
        x, y, yaw = box_from_marker_pose(scene, d.position_m, d.T_base_marker[:3, :3])
        assert math.hypot(x - box.x_m, y - box.y_m) < 0.002
        assert yaw_error_deg(yaw, box.yaw_rad) < 0.5
    for d in detections:
        if d.face == FACE_SIDE:  # never trusted for a pose, but its id must be right
            assert any(c.marker_id == d.marker_id and math.hypot(c.x_m - d.position_m[0],
                                                                 c.y_m - d.position_m[1]) < 0.08
                       for c in scene.cubes), f"side face id {d.marker_id} misread"
    return matched


@pytest.fixture(scope="module")
def default_scene(repo_root_module):
    return load_scene(repo_root_module / "config" / "scenes" / "default.yaml")


@pytest.fixture(scope="module")
def repo_root_module():
    from pathlib import Path

    return Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def default_half_res(default_scene):
    return render(default_scene, HALF_RES)


def detector_for(scene, intrinsics, T_base_camera, **options):
    return MarkerDetector.from_scene(scene, T_base_camera, intrinsics, **options)


# ---------------------------------------------------------------------------------- accuracy
def test_default_scene_full_resolution(default_scene):
    gray, intrinsics, T = render(default_scene)
    detector = detector_for(default_scene, intrinsics, T)
    frame = detector.detect_frame(gray)
    tops = top_cubes(default_scene)
    matched = check_against_truth(default_scene, frame.detections)
    # every cube nothing stands on is seen, but cube_14 (id 10, layer 0), whose marker's edge
    # next to the taller 2-layer stack at y = 0.20 is hidden by it (a 2 mm strip): refused
    assert {c.name for c in matched} == {c.name for c in tops} - {"cube_14"}
    [rejected] = frame.rejected
    assert rejected.marker_id == 10 and "partly hidden" in rejected.reason


def test_ten_layer_tower_full_resolution(repo_root_module):
    scene = load_scene(repo_root_module / "config" / "scenes" / "tall_stack.yaml")
    gray, intrinsics, T = render(scene)
    detections = detector_for(scene, intrinsics, T).detect(gray)
    tower_top = max(scene.cubes, key=lambda c: c.layer)
    assert tower_top.layer == 9
    check_against_truth(scene, detections, must_see=[c.name for c in top_cubes(scene)])
    [d] = [d for d in detections if d.face == FACE_TOP and d.layer == 9]
    assert d.position_m[2] == pytest.approx(9.5 * scene.cube_size_m)
    assert abs(d.layer_offset) < 0.2


def test_twelve_layer_tower_full_resolution(repo_root_module):
    """tall_stack plus a second tower of 12 layers on its loose cube at (0.37, 0.02)."""
    base = load_scene(repo_root_module / "config" / "scenes" / "tall_stack.yaml")
    [foot] = [c for c in base.cubes if (c.x_m, c.y_m) == (0.37, 0.02)]
    tower = tuple(CubeSpec(f"tower12_{k:02d}", (10, 11, 12)[k % 3], foot.x_m + 0.001 * (k % 3 - 1),
                           foot.y_m + 0.001 * (k % 2), 0.05 * k, k) for k in range(1, 12))
    scene = replace(base, name="twelve_layers", cubes=base.cubes + tower)
    validate_scene(scene)
    gray, intrinsics, T = render(scene)
    detections = detector_for(scene, intrinsics, T).detect(gray)
    check_against_truth(scene, detections, must_see=[c.name for c in top_cubes(scene)])
    [d] = [d for d in detections if d.face == FACE_TOP and d.layer == 11]
    assert d.marker_id == tower[-1].marker_id
    assert d.position_m[2] == pytest.approx(11.5 * scene.cube_size_m)


def test_random_scenes_half_resolution():
    """Ids and layers stay right at half resolution (markers ~16 px), stacks up to 12."""
    seen_layers = set()
    for seed in (3, 8):
        scene = random_scene(26, seed, 12)
        gray, intrinsics, T = render(scene, HALF_RES)
        frame = detector_for(scene, intrinsics, T).detect_frame(gray)
        matched = check_against_truth(scene, frame.detections, yaw_tol_deg=2.0)
        seen_layers |= {c.layer for c in matched}
        for r in frame.rejected:  # refused: partly hidden tops, or side faces seen edge-on
            assert any(why in r.reason for why in ("layer", "square", "tilted", "side face"))
    assert max(seen_layers) == 11


def test_cube_in_a_box_is_measured_from_the_box_floor(default_scene, default_half_res):
    box = default_scene.box(2)
    first = default_scene.cubes[0]
    z = default_scene.box_wall_thickness_m + default_scene.cube_size_m / 2.0
    cubes = [(c.name, default_scene.cube_center(c), quat_wxyz_of_yaw(c.yaw_rad)) for c in default_scene.cubes]
    cubes[0] = (first.name, (box.x_m + 0.02, box.y_m - 0.01, z), quat_wxyz_of_yaw(0.4))
    gray, intrinsics, T = render(default_scene, HALF_RES, cubes=cubes)
    detections = detector_for(default_scene, intrinsics, T).detect(gray)
    [d] = [d for d in detections if d.face == FACE_TOP and d.marker_id == first.marker_id
           and math.hypot(d.position_m[0] - box.x_m, d.position_m[1] - box.y_m) < 0.05]
    assert d.layer == 0
    assert d.position_m[2] == pytest.approx(z)
    assert math.hypot(d.position_m[0] - box.x_m - 0.02, d.position_m[1] - box.y_m + 0.01) < 0.0015
    assert yaw_error_deg(d.yaw_rad, 0.4) < 2.0


def test_a_partly_hidden_marker_is_refused_or_right(default_scene, default_half_res):
    """Paint over an edge of each cube marker in turn (an occluding neighbour): the marker may
    be lost or refused, but it never comes back with a wrong layer or position."""
    gray, intrinsics, T = default_half_res
    detector = detector_for(default_scene, intrinsics, T)
    clean = {(d.marker_id, round(d.position_m[0], 2), round(d.position_m[1], 2)): d
             for d in detector.detect(gray) if d.face == FACE_TOP and d.kind == KIND_CUBE}
    assert len(clean) >= 6
    for d in clean.values():
        damaged = gray.copy()
        a, b = d.corners_px[0], d.corners_px[3]      # the marker's left edge
        inward = (d.corners_px[1] - d.corners_px[0]) * 0.12
        polygon = np.array([a - inward, b - inward, b + inward, a + inward]).astype(np.int32)
        cv2.fillConvexPoly(damaged, polygon, 255)
        for other in detector.detect(damaged):
            if other.face == FACE_TOP and other.marker_id == d.marker_id \
                    and np.linalg.norm(other.position_m[:2] - d.position_m[:2]) < 0.02:
                assert other.layer == d.layer
                assert np.linalg.norm(other.position_m[:2] - d.position_m[:2]) < 0.004


# ------------------------------------------------------------------------------- geometry
def test_ippe_ambiguity_of_a_flat_marker_is_resolved(default_scene):
    """A flat marker seen obliquely: IPPE gives two poses; the one with its normal up wins."""
    camera = default_scene.camera
    K = camera.camera_matrix()
    T_base_camera = camera.T_base_optical()
    size = 0.05
    truth_xyz, truth_yaw = np.array([0.2, 0.6, 0.002]), 0.7
    R = rot_z(truth_yaw)
    corners_base = np.array([truth_xyz + R @ [sx * size / 2, sy * size / 2, 0.0]
                             for sx, sy in ((-1, 1), (1, 1), (1, -1), (-1, -1))])
    uv, _ = camera.project(corners_base)
    rng = np.random.default_rng(1)
    uv = uv + rng.normal(0.0, 0.3, uv.shape)     # noise makes the mirror pose plausible
    half = size / 2
    obj = np.array([[-half, half, 0], [half, half, 0], [half, -half, 0], [-half, -half, 0]], float)
    n, rvecs, tvecs, errors = cv2.solvePnPGeneric(obj, uv.reshape(4, 1, 2), K, np.zeros(5),
                                                  flags=cv2.SOLVEPNP_IPPE_SQUARE)
    assert n == 2
    index, face, deviation = choose_plane_solution(T_base_camera[:3, :3], rvecs)
    assert face == FACE_TOP and deviation < 3.0
    other = 1 - index
    _, _, other_deviation = choose_plane_solution(T_base_camera[:3, :3], [rvecs[other]])
    R_other, _ = cv2.Rodrigues(rvecs[other])
    assert math.degrees(math.acos((T_base_camera[:3, :3] @ R_other[:, 2])[2])) > 8.0
    assert other_deviation > deviation
    # and the full detector (which then puts it on the tab plane) gets the pose exactly
    intrinsics = pinhole_intrinsics(camera.width_px, camera.height_px, camera.fovy_deg)
    detector = MarkerDetector("DICT_4X4_50", 0.03, size, [0], 0.04, T_base_camera, intrinsics)
    image = np.full((camera.height_px, camera.width_px), 200, np.uint8)
    marker = cv2.aruco.generateImageMarker(detector.dictionary, 0, 240)
    src = np.array([[0, 0], [239, 0], [239, 239], [0, 239]], np.float32)
    H = cv2.getPerspectiveTransform(src, camera.project(corners_base)[0].astype(np.float32))
    warped = cv2.warpPerspective(marker, H, (camera.width_px, camera.height_px), borderValue=200)
    mask = cv2.warpPerspective(np.full_like(marker, 255), H, (camera.width_px, camera.height_px))
    image[mask > 128] = warped[mask > 128]
    [d] = detector.detect(image)
    assert d.kind == KIND_BOX and d.layer == -1
    assert np.linalg.norm(d.position_m - truth_xyz) < 0.001
    assert yaw_error_deg(d.yaw_rad, truth_yaw) < 0.5


def test_side_face_normal_is_horizontal():
    R_base_camera = rot_z(0.0) @ np.diag([1.0, -1.0, -1.0])  # looking straight down
    # a marker whose normal points along base +x (a side face), seen from above at an angle
    R_base_marker = np.column_stack([[0, 1, 0], [0, 0, 1], [1, 0, 0]]).astype(float)
    rvec, _ = cv2.Rodrigues(R_base_camera.T @ R_base_marker)
    index, face, deviation = choose_plane_solution(R_base_camera, [rvec])
    assert (index, face) == (0, FACE_SIDE) and deviation < 1e-6


def test_fit_square_recovers_a_similarity():
    model = np.array([[-0.5, 0.5], [0.5, 0.5], [0.5, -0.5], [-0.5, -0.5]])
    theta, scale, offset = 2.5, 0.031, np.array([0.4, -0.2])
    c, s = math.cos(theta), math.sin(theta)
    points = offset + scale * model @ np.array([[c, -s], [s, c]]).T
    got_offset, got_scale, got_theta, rms = fit_square(points, model)
    assert np.allclose(got_offset, offset) and got_scale == pytest.approx(scale)
    assert got_theta == pytest.approx(theta) and rms < 1e-12
    # three corners are enough
    got = fit_square(points[[0, 1, 3]], model[[0, 1, 3]])
    assert np.allclose(got[0], offset) and got[1] == pytest.approx(scale)


# ------------------------------------------------------------------------------ bad input
def test_bad_images_are_refused_with_a_message(default_scene, default_half_res):
    gray, intrinsics, T = default_half_res
    detector = detector_for(default_scene, intrinsics, T)
    with pytest.raises(ValueError, match="empty"):
        detector.detect(np.zeros((0, 0), np.uint8))
    with pytest.raises(ValueError, match="uint8"):
        detector.detect(gray.astype(np.float32))
    with pytest.raises(ValueError, match="grey"):
        detector.detect(cv2.cvtColor(gray, cv2.COLOR_GRAY2BGR))
    with pytest.raises(ValueError, match="960x600"):
        detector.detect(np.zeros((480, 640), np.uint8))
    with pytest.raises(ValueError, match="numpy"):
        detector.detect([[0, 1], [2, 3]])
    assert detector.detect(np.zeros_like(gray)) == []          # no markers: no detections
    assert detector.detect(np.full_like(gray, 255)) == []


def test_bad_arguments_are_refused(default_scene, default_half_res):
    _, intrinsics, T = default_half_res
    args = dict(dictionary_name="DICT_4X4_50", cube_marker_size_m=0.03, box_marker_size_m=0.05,
                box_marker_ids=[0, 1], cube_size_m=0.04, T_base_camera=T, intrinsics=intrinsics)
    MarkerDetector(**args)
    for change, message in ((dict(dictionary_name="DICT_NOPE"), "dictionary"),
                            (dict(cube_marker_size_m=0.05), "smaller"),
                            (dict(box_marker_size_m=-1.0), "positive"),
                            (dict(box_marker_ids=[99]), "not in DICT_4X4_50"),
                            (dict(T_base_camera=np.eye(3)), "4x4"),
                            (dict(T_base_camera=np.diag([1.0, 1.0, -1.0, 1.0])), "rotation")):
        with pytest.raises(ValueError, match=message):
            MarkerDetector(**{**args, **change})


def test_unknown_id_and_box_id_on_a_cube_are_refused(default_scene, default_half_res):
    gray, intrinsics, T = default_half_res
    # id 12 is declared unknown: its cubes are refused, the others still detected
    detector = detector_for(default_scene, intrinsics, T, cube_marker_ids=[10, 11])
    frame = detector.detect_frame(gray)
    assert {d.marker_id for d in frame.detections if d.kind == KIND_CUBE} == {10, 11}
    assert any(r.marker_id == 12 and "unknown id 12" in r.reason for r in frame.rejected)
    # a cube marker with an id the detector takes for a box: its size puts it off the table
    detector = MarkerDetector("DICT_4X4_50", default_scene.cube_marker_size_m,
                              default_scene.box_marker_size_m, [0, 1, 2, 12],
                              default_scene.cube_size_m, T, intrinsics)
    frame = detector.detect_frame(gray)
    assert not any(d.marker_id == 12 for d in frame.detections)
    reasons = [r.reason for r in frame.rejected if r.marker_id == 12]
    assert reasons and all("box id 12" in r for r in reasons)


# ----------------------------------------------------------------------- averaging, drawing
def _detection(marker_id, x, y, yaw, layer=0, face=FACE_TOP):
    T = np.eye(4)
    T[:3, :3] = rot_z(yaw)
    T[:3, 3] = [x, y, (layer + 1) * 0.04]
    return Detection(marker_id=marker_id, kind=KIND_CUBE, face=face,
                     position_m=np.array([x, y, (layer + 0.5) * 0.04]), yaw_rad=yaw,
                     T_base_marker=T, layer=layer, corners_px=np.zeros((4, 2)),
                     reprojection_error_px=0.1)


def test_multi_frame_averager_clusters_by_id_and_position():
    averager = MultiFrameAverager(radius_m=0.02)
    # two cubes of id 10 far apart, one of id 11; yaws straddling +-pi
    averager.add([_detection(10, 0.400, 0.0, math.pi - 0.01), _detection(10, 0.5, 0.1, 0.2),
                  _detection(11, 0.4005, 0.0, 0.0, layer=1)])
    averager.add([_detection(10, 0.402, 0.0, -math.pi + 0.01), _detection(10, 0.5, 0.1, 0.3)])
    averager.add([_detection(10, 0.401, 0.0, math.pi), _detection(10, 0.5, 0.1, 0.25, layer=1),
                  _detection(10, 0.5, 0.1, 0.25)])
    result = {(d.marker_id, round(d.position_m[0], 1)): d for d in averager.result()}
    assert len(result) == 3 and averager.frames == 3
    first = result[(10, 0.4)]
    assert first.views == 3 and first.position_m[0] == pytest.approx(0.401)
    assert abs(abs(first.yaw_rad) - math.pi) < 1e-6
    second = result[(10, 0.5)]
    assert second.views == 4 and second.layer == 0 and second.yaw_rad == pytest.approx(0.25)
    assert result[(11, 0.4)].views == 1
    assert len(MultiFrameAverager(min_views=2).result()) == 0
    averager.min_views = 2
    assert {d.marker_id for d in averager.result()} == {10}
    averager.reset()
    assert averager.result() == [] and averager.frames == 0
    with pytest.raises(ValueError):
        MultiFrameAverager(radius_m=0.0)


def test_draw_detections(default_scene, default_half_res):
    gray, intrinsics, T = default_half_res
    detector = detector_for(default_scene, intrinsics, T)
    frame = detector.detect_frame(gray)
    drawn = draw_detections(gray, frame, detector, scale=0.5)
    assert drawn.shape == (300, 480, 3) and drawn.dtype == np.uint8
    full = draw_detections(cv2.cvtColor(gray, cv2.COLOR_GRAY2BGR), frame, detector)
    # the box outlines are orange: some pixels must be (255, 140, 0)-ish
    assert np.any((full[..., 0] > 200) & (full[..., 1] > 100) & (full[..., 1] < 180)
                  & (full[..., 2] < 60))
    with pytest.raises(ValueError):
        draw_detections(gray, frame, detector, scale=0.0)


def test_a_tilted_cube_is_refused_with_where_it_stands(default_scene):
    """A cube leaning 35 deg (on the edge of another, in a box) is no pick, but the refusal
    says roughly where it is, and the node publishes it as KIND_REFUSED_CUBE."""
    from builtin_interfaces.msg import Time
    from std_msgs.msg import Header

    from cube_sorter_interfaces.msg import Marker
    from cube_sorter_vision.marker_detector_node import detections_to_msg

    lone = next(c for c in default_scene.cubes if c.layer == 0 and not any(
        o.layer == 1 and math.hypot(o.x_m - c.x_m, o.y_m - c.y_m) < 0.01 for o in default_scene.cubes))
    tilt = math.radians(35.0)
    centre = np.array(default_scene.cube_center(lone)) + (0.0, 0.0, 0.012)
    q_tilt = (math.cos(tilt / 2), math.sin(tilt / 2), 0.0, 0.0)          # about base x
    cubes = [(c.name, default_scene.cube_center(c), quat_wxyz_of_yaw(c.yaw_rad)) for c in default_scene.cubes
             if c.name != lone.name] + [(lone.name, tuple(centre), q_tilt)]
    gray, intrinsics, T = render(default_scene, cubes=cubes)
    frame = detector_for(default_scene, intrinsics, T).detect_frame(gray)
    assert not [d for d in frame.detections
                if math.hypot(d.position_m[0] - lone.x_m, d.position_m[1] - lone.y_m) < 0.03]
    tilted = [r for r in frame.rejected if r.marker_id == lone.marker_id and "tilted" in r.reason
              and r.position_m is not None
              and math.hypot(r.position_m[0] - lone.x_m, r.position_m[1] - lone.y_m) < 0.03]
    assert tilted, [r.reason for r in frame.rejected]
    msg = detections_to_msg(frame.detections, Header(stamp=Time(sec=1)), frame.rejected)
    refused = [m for m in msg.markers if m.kind == Marker.KIND_REFUSED_CUBE]
    assert any(math.hypot(m.pose.position.x - lone.x_m, m.pose.position.y - lone.y_m) < 0.03 for m in refused)
    assert all(m.layer == -1 for m in refused)


# ------------------------------------------------------------------------------ batched steps
def test_batched_edge_refinement_and_square_fits_match_marker_by_marker(default_scene,
                                                                        default_half_res):
    """refine_many_corners_by_edges refines every marker of a frame as refine_corners_by_edges
    does one by one (the same corners to 1e-9 px, the same failures, here also from corners
    pushed off by noise), and fit_squares fits as fit_square does."""
    from cube_sorter_vision.marker_corners import (refine_corners_by_edges,
                                                   refine_many_corners_by_edges)
    from cube_sorter_vision.detection import fit_squares

    gray, intrinsics, T_base_camera = default_half_res
    detector = detector_for(default_scene, intrinsics, T_base_camera)
    found, _, _ = detector._aruco.detectMarkers(gray)
    corners = np.array([np.asarray(c, float).reshape(4, 2) for c in found])
    noisy = corners + np.random.default_rng(5).normal(0.0, 1.5, corners.shape)
    corners = np.concatenate([corners, noisy, corners[:1]])
    corners[-1, 1] = corners[-1, 0] + 1.0                     # a side under 4 px: fails
    widths = detector._search_px_many(corners)
    batch, ok = refine_many_corners_by_edges(gray, corners, widths)
    for k, (c, w) in enumerate(zip(corners, widths)):
        single, single_ok = refine_corners_by_edges(gray, c, search_px=w)
        assert single_ok == ok[k]
        assert np.max(np.abs(single - batch[k])) < 1e-9
    assert ok.sum() >= 8 and (~ok).sum() >= 3
    rng = np.random.default_rng(6)
    model = np.array([[-0.5, 0.5], [0.5, 0.5], [0.5, -0.5], [-0.5, -0.5]])
    points = rng.normal(0.0, 0.3, (50, 4, 2))
    offset, scale, theta, rms = fit_squares(points, model)
    for k in range(50):
        one = fit_square(points[k], model)
        assert np.allclose(offset[k], one[0], atol=1e-12) and scale[k] == pytest.approx(one[1])
        assert math.isclose(math.cos(theta[k] - one[2]), 1.0, abs_tol=1e-12)
        assert rms[k] == pytest.approx(one[3], abs=1e-12)


def test_batched_plane_choice_and_unit_depth_match_marker_by_marker(default_scene,
                                                                     default_half_res):
    """choose_plane_solutions chooses as choose_plane_solution does solution by solution (a
    missing solution never chosen), unit_depth_points_many gives unit_depth_points' points,
    and every detection of a frame carries the PnP centre and the reprojection error its own
    corners give marker by marker."""
    from cube_sorter_vision.detection import choose_plane_solutions
    from cube_sorter_vision.marker_corners import (marker_corners_m, solve_marker_pnp,
                                                   unit_depth_points, unit_depth_points_many)

    R_base_camera = default_scene.camera.T_base_optical()[:3, :3]
    rng = np.random.default_rng(7)
    rvecs = rng.normal(0.0, 1.5, (200, 2, 3))
    rvecs[0] = 0.0                                              # the identity: theta = 0
    valid = rng.random((200, 2)) < 0.8
    valid[:, 0] |= ~valid[:, 1]                                 # at least one solution each
    index, side, deviation = choose_plane_solutions(R_base_camera, rvecs, valid)
    for k in range(200):
        kept = [j for j in range(2) if valid[k, j]]
        one_index, one_face, one_deviation = choose_plane_solution(R_base_camera,
                                                                   [rvecs[k, j] for j in kept])
        assert kept[one_index] == index[k] and one_face == (FACE_SIDE if side[k] else FACE_TOP)
        assert deviation[k] == pytest.approx(one_deviation, abs=1e-9)

    gray, intrinsics, T_base_camera = default_half_res
    detector = detector_for(default_scene, intrinsics, T_base_camera)
    found, _, _ = detector._aruco.detectMarkers(gray)
    corners = np.array([np.asarray(c, float).reshape(4, 2) for c in found])
    points, down = unit_depth_points_many(corners, detector.K, detector.D, R_base_camera)
    assert down.all() and points.shape == corners.shape
    for c, q in zip(corners, points):
        assert np.max(np.abs(unit_depth_points(c, detector.K, detector.D, R_base_camera) - q)) < 1e-12
    _, down = unit_depth_points_many(corners, detector.K, detector.D, -R_base_camera)
    assert not down.any()                                       # every ray turned up

    frame = detector.detect_frame(gray)
    assert len(frame.detections) >= 10
    for d in frame.detections:
        size = detector.marker_size_m(d.marker_id)
        rvecs_one, tvecs_one, _ = solve_marker_pnp(d.corners_px, size, detector.K, detector.D)
        chosen, _, _ = choose_plane_solution(R_base_camera, rvecs_one)
        centre = R_base_camera @ tvecs_one[chosen].reshape(3) + T_base_camera[:3, 3]
        assert np.max(np.abs(d.pnp_position_m - centre)) < 1e-9
        model = marker_corners_m(size) @ d.T_base_marker[:3, :3].T + d.T_base_marker[:3, 3]
        in_camera = model @ np.linalg.inv(T_base_camera)[:3, :3].T + np.linalg.inv(
            T_base_camera)[:3, 3]
        uv, _ = cv2.projectPoints(in_camera.reshape(-1, 1, 3), np.zeros(3), np.zeros(3),
                                  detector.K, detector.D)
        rms = math.sqrt(np.mean(np.sum((uv.reshape(4, 2) - d.corners_px) ** 2, axis=1)))
        assert d.reprojection_error_px == pytest.approx(rms, abs=1e-9)
