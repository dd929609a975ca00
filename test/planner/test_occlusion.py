"""What the arm hides from the cage camera (occlusion) and where a photo can be taken (photo_spot).

The arm model is checked against the simulator's own render (MuJoCo's segmentation image of the
robot's geoms), and what it says is hidden against the project's detector on rendered frames.
"""
from __future__ import annotations

import math
import os

import cv2
import numpy as np
import pytest

from cube_sorter_planner import photo_spot
from cube_sorter_planner.occlusion import (ARM_PARTS, OCCLUSION_MARGIN_PX, CameraModel, Watched, _convex_within,
                                          arm_boxes, hidden)
from cube_sorter_planner.photo_spot import Put, choose, watched
from cube_sorter_planner.workspace import BoxPlace, CellGeometry, SeenCube
from cube_sorter_robot.files import config_path
from cube_sorter_robot.kinematics import CrsKinematics
from cube_sorter_robot.motion import MotionConfig, MotionPlanner
from cube_sorter_robot.scene import load_scene
from cube_sorter_robot.transforms import quat_wxyz_of_yaw

SIZE = 0.04
GEOMETRY = CellGeometry(cube_size_m=SIZE, box_inner_size_m=(0.14, 0.14), box_wall_thickness_m=0.005,
                        box_wall_height_m=0.05, box_marker_offset_m=0.11)
BOX0 = BoxPlace(0.33, -0.33, -1.5708, 0)          # small.yaml's boxes
BOX1 = BoxPlace(0.33, 0.33, 1.5708, 1)
LONE_CUBE = (0.40, 0.10, 0.02)                     # small.yaml's cube id 11 on the table


@pytest.fixture(scope="module")
def kinematics():
    return CrsKinematics()


@pytest.fixture(scope="module")
def camera():
    """The cell's camera model, from the files config/cell.yaml names (not the simulator)."""
    return CameraModel.of_files(config_path("camera_info", "sim_default.yaml"), config_path("hand_eye", "sim_default.yaml"))


@pytest.fixture(scope="module")
def sim():
    os.environ.setdefault("MUJOCO_GL", "egl")
    from cube_sorter_vision.sim_camera import SimCamera

    scene = load_scene(config_path("scenes", "small.yaml"))
    cam = SimCamera(scene)
    cubes = [(c.name, scene.cube_center(c), quat_wxyz_of_yaw(c.yaw_rad)) for c in scene.cubes]
    yield scene, cam, cubes
    cam.close()


def _over(kinematics, x, y, z=0.15):
    """Joint positions with the TCP at (x, y, z), tool down (where a retreat ends)."""
    return kinematics.ik_down(x, y, z, 0.0)[0]


def _lone_cube() -> Watched:
    x, y, z = LONE_CUBE
    return Watched((x, y), 0.4, SIZE, 0.0, z + 0.5 * SIZE, "cube id 11")


def test_the_arm_model_covers_every_pixel_of_the_rendered_arm(kinematics, camera, sim):
    import mujoco

    scene, cam, _ = sim
    model = cam.model
    bodies = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, model.geom_bodyid[g]) or "" for g in range(model.ngeom)]
    robot = np.array([b.startswith("link_") or b in ("base_link", "gripper") or "finger" in b for b in bodies])
    renderer = mujoco.Renderer(model, height=cam.height, width=cam.width)
    renderer.enable_segmentation_rendering()
    rng = np.random.default_rng(3)
    poses = [kinematics.q_default_seed, _over(kinematics, *LONE_CUBE[:2]), _over(kinematics, BOX0.x_m, BOX0.y_m),
             _over(kinematics, 0.55, 0.0, 0.35)] + [rng.uniform(0.8 * kinematics.q_min, 0.8 * kinematics.q_max)
                                                    for _ in range(4)]
    try:
        for q in poses:
            cam.set_state(q, 0.08)
            renderer.update_scene(cam.data, camera=cam.camera_id)
            seg = renderer.render()
            ids = seg[:, :, 0]
            arm = (seg[:, :, 1] == int(mujoco.mjtObj.mjOBJ_GEOM)) & (ids >= 0) & robot[np.clip(ids, 0, model.ngeom - 1)]
            mask = np.zeros(arm.shape, np.uint8)
            for _, corners in arm_boxes(kinematics, q):
                hull = cv2.convexHull(camera.project(corners).astype(np.float32)).reshape(-1, 2)
                cv2.fillConvexPoly(mask, np.round(hull).astype(np.int32), 1)
            assert arm.sum() > 1000, "the arm is in view in every pose tried"
            assert not np.any(arm & (mask == 0)), f"pixels of the rendered arm outside the model at q = {q}"
            assert mask.sum() < 2.0 * arm.sum(), "the model is not much larger than the arm"
    finally:
        renderer.close()


def test_the_arm_over_a_cube_hides_it_and_the_detector_misses_it_there(kinematics, camera, sim):
    from cube_sorter_vision.detection import MarkerDetector

    scene, cam, cubes = sim
    detector = MarkerDetector.from_scene(scene, cam.T_base_camera(), cam.intrinsics())

    def seen_at(q) -> bool:
        cam.set_state(q, 0.065, cubes)
        found = detector.detect(cv2.cvtColor(cam.render(), cv2.COLOR_BGR2GRAY))
        return any(d.marker_id == 11 and math.dist(d.position_m[:2], LONE_CUBE[:2]) < 0.01 for d in found)

    over_cube = _over(kinematics, *LONE_CUBE[:2])
    [h] = hidden(camera, kinematics, over_cube, [_lone_cube()])
    assert h.what == "cube id 11" and h.part in [n for n, *_ in ARM_PARTS]
    assert not seen_at(over_cube)
    over_box = _over(kinematics, BOX0.x_m, BOX0.y_m)
    assert hidden(camera, kinematics, over_box, [_lone_cube()]) == []
    assert seen_at(over_box)


def test_a_carried_cube_and_the_margin_count(kinematics, camera):
    # the cube hangs below the fingertips' box: carried, it covers more of the table under it
    q = _over(kinematics, 0.45, 0.0, 0.30)
    names = [n for n, _ in arm_boxes(kinematics, q, carried_cube_m=SIZE)]
    assert names[-1] == "carried cube" and "carried cube" not in [n for n, _ in arm_boxes(kinematics, q)]
    # how near the gripper's silhouette comes to a cube beside it decides, with the margin
    beside = Watched((0.45, 0.16), 0.0, SIZE, 0.0, SIZE, "beside")
    gaps = [m for m in range(0, 400, 2) if hidden(camera, kinematics, q, [beside], margin_px=m)]
    assert gaps, "a margin as wide as the image hides it"
    first = gaps[0]
    assert first > 0 and not hidden(camera, kinematics, q, [beside], margin_px=first - 2)
    # polygons: 10 px apart along x
    a = np.array([[0, 0], [10, 0], [10, 10], [0, 10]], float)
    assert _convex_within(a, a + [20, 0], 11) and not _convex_within(a, a + [20, 0], 9)
    assert _convex_within(a, a + [5, 5], 0)


def test_what_the_next_plan_needs_to_see():
    in_box0 = SeenCube((0.33, -0.33, 0.025), 0.0, 0)
    on_table = SeenCube((0.45, 0.0, 0.06), 0.2, 1)
    seen = [in_box0, on_table]
    boxes = [BOX0, BOX1]
    # no cube left for box 0: its cubes are not watched; the table's cube is, with its column
    [w] = watched(GEOMETRY, seen, boxes, {10: 0, 11: 1}, {11}, [])
    assert w.xy_m == (0.45, 0.0) and w.bottom_z_m == 0.0 and w.top_z_m == pytest.approx(0.08)
    # a cube of id 10 still to sort: box 0's cubes are
    assert len(watched(GEOMETRY, seen, boxes, {10: 0, 11: 1}, {10, 11}, [])) == 2
    # an id the assignment does not know yet may go to any box
    assert len(watched(GEOMETRY, seen, boxes, {10: 0}, {12}, [])) == 2
    # the table's cube was picked since (from layer 1): its column stays; what comes to light
    # there may be of any id, so every box is watched, and where it was put
    put = Put((0.33, 0.33, 0.025), (0.45, 0.0, 0.06), 1)
    items = watched(GEOMETRY, seen, boxes, {10: 0, 11: 1}, set(), [put])
    column = next(w for w in items if w.xy_m == (0.45, 0.0))
    assert column.top_z_m == pytest.approx(0.04)
    assert {w.xy_m for w in items} == {(0.33, -0.33), (0.45, 0.0), (0.33, 0.33)}
    # picked from the table itself, into box 1 which takes no more: nothing left to watch but box 0's
    flat = SeenCube((0.45, 0.0, 0.02), 0.2, 0)
    put = Put((0.33, 0.33, 0.025), (0.45, 0.0, 0.02), 1)
    items = watched(GEOMETRY, [in_box0, flat], boxes, {10: 0, 11: 1}, {10}, [put])
    assert [w.xy_m for w in items] == [(0.33, -0.33)]


def test_the_photo_is_taken_in_place_after_a_turn_or_not_at_all(kinematics, camera):
    motion = MotionPlanner(kinematics, MotionConfig(speed_scale=0.95))
    q = _over(kinematics, BOX0.x_m, BOX0.y_m)
    far = Watched((0.33, 0.33), 0.0, SIZE, 0.0, SIZE, "far")
    here = choose(motion, kinematics, camera, q, [far])
    assert here.segment is None and here.where == "in place" and not here.hidden_here
    under = Watched((BOX0.x_m, BOX0.y_m), 0.0, SIZE, 0.005, 0.045, "in box 0")
    turned = choose(motion, kinematics, camera, q, [under, far])
    assert turned.hidden_here and turned.segment is not None and turned.segment.label == "photo"
    assert abs(turned.turn_rad) <= photo_spot.MAX_TURN_RAD + 1e-9 and turned.turn_rad != 0.0
    assert np.allclose(turned.segment.q_end, turned.q_rad)
    assert not hidden(camera, kinematics, turned.q_rad, [under, far])
    assert choose(motion, kinematics, camera, q, [under, far], candidates=[0.0]) is None
    assert OCCLUSION_MARGIN_PX > 0


def test_the_turn_is_clear_from_clear_from_s_to_its_end_and_not_just_before(kinematics, camera):
    """clear_from: from that time into the photo turn the arm hides nothing to the turn's end
    (a frame may be taken while it still turns); a step earlier it hides something."""
    from cube_sorter_planner.photo_spot import CLEAR_STEP_S, clear_from

    motion = MotionPlanner(kinematics, MotionConfig(speed_scale=0.95))
    q = _over(kinematics, BOX0.x_m, BOX0.y_m)
    under = Watched((BOX0.x_m, BOX0.y_m), 0.0, SIZE, 0.005, 0.045, "in box 0")
    far = Watched((0.33, 0.33), 0.0, SIZE, 0.0, SIZE, "far")
    turned = choose(motion, kinematics, camera, q, [under, far])
    seg = turned.segment
    assert 0.0 < turned.clear_from_s < seg.duration_s
    assert turned.clear_from_s == pytest.approx(clear_from(camera, kinematics, q, seg, [under, far]))
    t = np.array([0.0] + [p.time_s for p in seg.points])
    qs = np.vstack([q] + [p.positions_rad for p in seg.points])

    def at(ts):
        return np.array([np.interp(ts, t, qs[:, j]) for j in range(6)])
    for ts in np.linspace(turned.clear_from_s, seg.duration_s, 15):
        assert not hidden(camera, kinematics, at(ts), [under, far]), ts
    assert hidden(camera, kinematics, at(turned.clear_from_s - CLEAR_STEP_S), [under, far])
    # a move along which the arm hides something up to its end: clear only at the end
    back = motion.plan_joint_move(turned.q_rad, q, "photo")
    assert clear_from(camera, kinematics, turned.q_rad, back, [under]) == pytest.approx(back.duration_s)
