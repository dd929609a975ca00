"""The coordinator's rules that need no ROS: where it opens the fingers over a place in a box
(release_height_m) and where it sets a blocked cube down for later (park_spots)."""
import math

import pytest

from cube_sorter_planner.workspace import (BOX_POSE_MARGIN_M, PARK_BOX_CLEARANCE_M, PARK_CLEARANCE_M,
                                          RELEASE_ABOVE_WALL_M, park_spots, release_height_m)

SIZE, WALL, FLOOR = 0.04, 0.05, 0.005


def test_a_floor_place_is_released_above_the_walls():
    place_z = FLOOR + SIZE / 2
    z = release_height_m(place_z, SIZE, WALL, FLOOR)
    assert z - SIZE / 2 == pytest.approx(FLOOR + WALL + RELEASE_ABOVE_WALL_M)   # bottom just over the walls


def test_a_second_level_place_is_released_above_its_neighbours():
    place_z = FLOOR + 1.5 * SIZE            # standing on a floor cube
    z = release_height_m(place_z, SIZE, WALL, FLOOR)
    # the bottom clears the top of cubes on its own level (as high as this one will stand)
    assert z - SIZE / 2 == pytest.approx(place_z + SIZE / 2 + RELEASE_ABOVE_WALL_M)
    assert z - SIZE / 2 > FLOOR + WALL + RELEASE_ABOVE_WALL_M


def test_a_place_higher_than_the_release_is_kept():
    assert release_height_m(0.5, SIZE, WALL, FLOOR) >= 0.5


def test_park_spots_keep_clear_of_cubes_and_boxes_nearest_first():
    cubes = [(0.40, 0.0), (0.45, 0.05), (0.48, -0.20)]
    boxes = [(0.33, -0.33), (0.33, 0.33)]
    spots = park_spots(cubes, boxes, from_xy_m=(0.45, 0.0))
    assert len(spots) > 10
    for x, y in spots:
        assert min(math.hypot(x - cx, y - cy) for cx, cy in cubes) >= PARK_CLEARANCE_M
        assert min(math.hypot(x - bx, y - by) for bx, by in boxes) >= PARK_BOX_CLEARANCE_M + BOX_POSE_MARGIN_M
        assert 0.39 < math.hypot(x, y) < 0.53 and abs(math.atan2(y, x)) <= math.radians(50) + 1e-9
    distances = [math.hypot(x - 0.45, y) for x, y in spots]
    assert distances == sorted(distances)
    # a table covered with cubes has no spot
    crowded = [(r * math.cos(a), r * math.sin(a)) for r in (0.40, 0.44, 0.48, 0.52)
               for a in [math.radians(d) for d in range(-50, 51, 5)]]
    assert park_spots(crowded, boxes, (0.45, 0.0)) == []


def test_where_the_park_grid_is_covered_the_wide_grid_has_spots_of_its_own():
    """Stress seed 1031: four boxes and nine stacks left no spot of the park grid; the wide grid
    (nearer the base, further round) is tried then, and holds none of the park grid's points."""
    boxes = [(0.33, -0.33), (0.33, 0.33)]
    crowded = [(r * math.cos(a), r * math.sin(a)) for r in (0.40, 0.44, 0.48, 0.52)
               for a in [math.radians(d) for d in range(-50, 51, 5)]]
    assert park_spots(crowded, boxes, (0.45, 0.0)) == []
    wide = park_spots(crowded, boxes, (0.45, 0.0), wide=True)
    assert len(wide) > 10
    narrow = park_spots([], [], (0.45, 0.0))
    for x, y in wide:
        assert min(math.hypot(x - cx, y - cy) for cx, cy in crowded) >= PARK_CLEARANCE_M
        assert min(math.hypot(x - bx, y - by) for bx, by in boxes) >= PARK_BOX_CLEARANCE_M + BOX_POSE_MARGIN_M
        assert min(math.hypot(x - nx, y - ny) for nx, ny in narrow) > 1e-6          # not a park-grid point
        assert 0.29 < math.hypot(x, y) < 0.49 and abs(math.atan2(y, x)) <= math.radians(85) + 1e-9
    distances = [math.hypot(x - 0.45, y) for x, y in wide]
    assert distances == sorted(distances)


def test_a_box_is_found_from_its_marker_as_the_scene_puts_the_marker(repo_root):
    # the inverse of where the simulator puts a box's marker tab, with the cell's sizes only
    from cube_sorter_planner.workspace import CellGeometry
    from cube_sorter_robot.cell import load_cell
    from cube_sorter_robot.scene import box_marker_pose, load_scene

    scene = load_scene(repo_root / "config/scenes/default.yaml")
    geometry = CellGeometry.of_cell(load_cell(repo_root / "config/cell.yaml"))
    for box in scene.boxes:
        position, rotation = box_marker_pose(scene, box)
        found = geometry.box_of_marker(box.marker_id, position, math.atan2(rotation[1, 0], rotation[0, 0]))
        assert (found.x_m, found.y_m) == pytest.approx((box.x_m, box.y_m), abs=1e-9)
        assert found.yaw_rad == pytest.approx(box.yaw_rad) and found.marker_id == box.marker_id


def test_seen_boxes_follow_each_photo_and_keep_a_missed_box():
    from cube_sorter_planner.workspace import BoxPlace, SeenBoxes

    boxes = SeenBoxes()
    assert boxes.update([BoxPlace(0.3, -0.3, 0.0, 0), BoxPlace(0.3, 0.3, 0.0, 1)]) == []
    assert boxes.update([BoxPlace(0.31, 0.29, 0.1, 1)]) == [0]           # box 0 missed: kept
    assert boxes.places() == (BoxPlace(0.3, -0.3, 0.0, 0), BoxPlace(0.31, 0.29, 0.1, 1))


def test_the_coordinator_reads_a_photos_boxes_from_their_markers_and_refuses_a_broken_photo(repo_root):
    from cube_sorter_interfaces.msg import Marker, MarkerArray
    from cube_sorter_planner.coordinator_io import markers_event
    from cube_sorter_planner.workspace import CellGeometry
    from cube_sorter_robot.cell import load_cell
    from cube_sorter_robot.scene import BoxSpec, box_marker_pose, load_scene
    from cube_sorter_robot.transforms import quat_wxyz_of_yaw

    scene = load_scene(repo_root / "config/scenes/default.yaml")
    geometry = CellGeometry.of_cell(load_cell(repo_root / "config/cell.yaml"))
    box = BoxSpec(marker_id=2, x_m=0.5, y_m=0.1, yaw_rad=0.4)
    position, _ = box_marker_pose(scene, box)
    good, broken = Marker(marker_id=2, kind=Marker.KIND_BOX), Marker(marker_id=1, kind=Marker.KIND_BOX)
    good.pose.position.x, good.pose.position.y, good.pose.position.z = (float(v) for v in position)
    good.pose.orientation.w, _, _, good.pose.orientation.z = quat_wxyz_of_yaw(0.4)
    broken.pose.position.x, broken.pose.orientation.w = float("nan"), 1.0
    photo = MarkerArray(markers=[good])
    photo.header.frame_id = "base_link"
    event = markers_event(photo, geometry)
    assert len(event.boxes) == 1 and event.cubes == ()
    seen = event.boxes[0]
    assert (seen.marker_id, seen.x_m, seen.y_m, seen.yaw_rad) == pytest.approx((2, 0.5, 0.1, 0.4))
    # a photo with a box pose that cannot be true, or not in base_link, is refused as a whole (the
    # node drops it with a warning: coordinator_io.checked); the planner refuses that photo too
    photo.markers.append(broken)
    with pytest.raises(ValueError, match=r"markers\[1\] is not finite"):
        markers_event(photo, geometry)
    photo.markers.pop()
    photo.header.frame_id = "camera_optical_frame"
    with pytest.raises(ValueError, match="not base_link"):
        markers_event(photo, geometry)
