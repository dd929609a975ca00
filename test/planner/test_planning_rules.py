"""Hand-built layouts that pin the seed's rules (report III and IV) in the planning library.

Cubes are 0.04 m; a cube of layer k has its centre at z = (k + 0.5) * 0.04. Unless a test says
otherwise the one box (marker 0) stands far from every cube, so no cube is sorted, and the wrist
yaw is 0.
"""
import math

import numpy as np
import pytest

from cube_sorter_planner.planning import (
    GRASP_AXIS_X,
    GRASP_AXIS_Y,
    REASON_BOX_FULL,
    REASON_COVERED,
    REASON_MIXED_NEIGHBOURS,
    REASON_MOTION_BLOCKED,
    BoxDetection,
    CubeDetection,
    PlannerConfig,
    PlannerState,
    layer_from_z,
    plan,
)

SIZE_M = 0.04
BOX_0 = BoxDetection(0, (0.30, -0.40, 0.0), 0.0)
THREE_BOXES = [BoxDetection(2, (0.10, -0.55, 0.0)), BoxDetection(0, (0.30, -0.40, 0.0)),
               BoxDetection(1, (0.30, 0.40, 0.0))]


def cube(marker_id, x, y, layer=0, yaw=0.0):
    return CubeDetection(marker_id, (x, y, (layer + 0.5) * SIZE_M), yaw)


def run(cubes, boxes=(BOX_0,), config=None, state=None, **kwargs):
    return plan(cubes, list(boxes), config, state, **kwargs)


def picks_by_index(result):
    return {p.detection_index: p for p in result.picks}


def same_direction(a_rad, b_rad):
    """Two finger yaws are one grasp when they differ by a multiple of pi."""
    d = (a_rad - b_rad) % math.pi
    return min(d, math.pi - d) < 1e-9


# ------------------------------------------------------------------------------------------
# The neighbour rule and the finger direction
# ------------------------------------------------------------------------------------------
def test_two_cubes_side_by_side_along_marker_x_close_along_marker_y():
    result = run([cube(10, 0.45, 0.0), cube(11, 0.49, 0.0)])
    picks = picks_by_index(result)
    assert set(picks) == {0, 1}
    for p in picks.values():
        assert p.grasp_axis == GRASP_AXIS_Y
        assert same_direction(p.finger_yaw_rad, math.pi / 2)


def test_two_cubes_side_by_side_along_marker_y_close_along_marker_x():
    result = run([cube(10, 0.45, 0.0), cube(11, 0.45, 0.04)])
    picks = picks_by_index(result)
    assert set(picks) == {0, 1}
    for p in picks.values():
        assert p.grasp_axis == GRASP_AXIS_X
        assert same_direction(p.finger_yaw_rad, 0.0)


def test_rotated_markers_use_their_own_axes():
    # Marker x along base y: a neighbour along base x lies along the marker's y axis.
    result = run([cube(10, 0.45, 0.0, yaw=math.pi / 2), cube(11, 0.49, 0.0, yaw=math.pi / 2)])
    for p in result.picks:
        assert p.grasp_axis == GRASP_AXIS_X
        assert same_direction(p.finger_yaw_rad, math.pi / 2)
    # A pair along a 0.3 rad marker x axis: the fingers close across it.
    yaw = 0.3
    result = run([cube(10, 0.45, 0.0, yaw=yaw),
                  cube(11, 0.45 + 0.045 * math.cos(yaw), 0.045 * math.sin(yaw), yaw=yaw)])
    assert [p.grasp_axis for p in result.picks] == [GRASP_AXIS_Y, GRASP_AXIS_Y]
    for p in result.picks:
        assert same_direction(p.finger_yaw_rad, yaw + math.pi / 2)


def test_neighbour_behind_the_marker_counts_like_one_in_front():
    # |dot|: a neighbour along -x is "along" as well.
    result = run([cube(10, 0.45, 0.0, yaw=math.pi), cube(11, 0.49, 0.0, yaw=0.0)])
    assert [p.grasp_axis for p in result.picks] == [GRASP_AXIS_Y, GRASP_AXIS_Y]


def test_l_shaped_cluster_middle_cube_is_ungraspable():
    corner = cube(12, 0.45, 0.0)
    arm_x = cube(10, 0.50, 0.0)     # 50 mm along x from the corner
    arm_y = cube(11, 0.45, 0.05)    # 50 mm along y; the arms are 70.7 mm apart: no neighbours
    result = run([corner, arm_x, arm_y])
    assert result.working_layer == 0
    assert [p.detection_index for p in result.picks] == [1, 2]
    picks = picks_by_index(result)
    assert picks[1].grasp_axis == GRASP_AXIS_Y
    assert picks[2].grasp_axis == GRASP_AXIS_X
    assert [(u.detection_index, u.reason) for u in result.unsolvable] == [
        (0, REASON_MIXED_NEIGHBOURS)]
    assert "1 neighbour(s) along and 1 across" in result.unsolvable[0].detail
    assert result.virtual_cubes == ()


@pytest.mark.parametrize("gap_m, expected_axis", [
    (0.069, GRASP_AXIS_Y),   # a neighbour along x: close along y
    (0.0699, GRASP_AXIS_Y),
    (0.0701, GRASP_AXIS_X),  # no neighbour: the least wrist rotation from yaw 0 is along x
    (0.071, GRASP_AXIS_X),
    (0.075, GRASP_AXIS_X),
])
def test_neighbour_distance_is_70_mm(gap_m, expected_axis):
    result = run([cube(10, 0.45, 0.0), cube(11, 0.45 + gap_m, 0.0)])
    assert [p.grasp_axis for p in result.picks] == [expected_axis, expected_axis]


def test_neighbour_distance_is_measured_in_xy_only():
    # 69 mm in xy but 1 cm apart in z (same layer): still a neighbour.
    a = CubeDetection(10, (0.45, 0.0, 0.020), 0.0)
    b = CubeDetection(11, (0.519, 0.0, 0.030), 0.0)
    assert [p.grasp_axis for p in run([a, b]).picks] == [GRASP_AXIS_Y, GRASP_AXIS_Y]


@pytest.mark.parametrize("dot, expected_axis", [
    (0.75, GRASP_AXIS_Y),
    (0.71, GRASP_AXIS_Y),
    (0.701, GRASP_AXIS_Y),
    (0.699, GRASP_AXIS_X),
    (0.69, GRASP_AXIS_X),
    (0.65, GRASP_AXIS_X),
])
def test_dot_threshold_is_0_70(dot, expected_axis):
    # The neighbour 60 mm away at an angle whose cosine to cube 0's marker x (yaw 0) is `dot`.
    # The no-neighbour answer for yaw 0 and wrist 0 would be x, so y can only come from the rule.
    angle = math.acos(dot)
    a = cube(10, 0.45, 0.0)
    b = cube(11, 0.45 + 0.06 * math.cos(angle), 0.06 * math.sin(angle))
    picks = picks_by_index(run([a, b]))
    assert picks[0].grasp_axis == expected_axis


def test_one_neighbour_each_side_of_the_threshold_is_mixed():
    a = cube(10, 0.45, 0.0)
    along = cube(11, 0.45 + 0.06 * 0.71, 0.06 * math.sin(math.acos(0.71)))
    across = cube(12, 0.45 + 0.06 * 0.69, -0.06 * math.sin(math.acos(0.69)))
    result = run([a, along, across])
    assert 0 not in picks_by_index(result)
    assert (0, REASON_MIXED_NEIGHBOURS) in [(u.detection_index, u.reason)
                                            for u in result.unsolvable]


@pytest.mark.parametrize("yaw_rad, wrist_rad, expected_axis, expected_finger_rad", [
    (0.3, 0.0, GRASP_AXIS_X, 0.3),
    (1.2, 0.0, GRASP_AXIS_Y, 1.2 + math.pi / 2 - math.pi),
    (-1.2, 0.0, GRASP_AXIS_Y, -1.2 + math.pi / 2),
    (1.2, 1.2, GRASP_AXIS_X, 1.2),
    (0.78, 0.0, GRASP_AXIS_X, 0.78),                       # just under 45 degrees
    (0.79, 0.0, GRASP_AXIS_Y, 0.79 - math.pi / 2),         # just over
    (math.pi, 0.0, GRASP_AXIS_X, 0.0),                      # the 180-degree equivalent
    (0.2, 3.0, GRASP_AXIS_X, 0.2 + math.pi),                # within pi/2 of the wrist
])
def test_a_cube_without_neighbours_needs_the_least_wrist_rotation(
        yaw_rad, wrist_rad, expected_axis, expected_finger_rad):
    result = run([cube(10, 0.45, 0.0, yaw=yaw_rad)], current_wrist_yaw_rad=wrist_rad)
    (p,) = result.picks
    assert p.grasp_axis == expected_axis
    assert p.finger_yaw_rad == pytest.approx(expected_finger_rad, abs=1e-9)
    assert abs(p.finger_yaw_rad - wrist_rad) <= math.pi / 2 + 1e-12


def test_a_constrained_finger_yaw_is_reported_nearest_the_wrist():
    result = run([cube(10, 0.45, 0.0), cube(11, 0.49, 0.0)], current_wrist_yaw_rad=3.0)
    for p in result.picks:
        assert p.grasp_axis == GRASP_AXIS_Y
        assert p.finger_yaw_rad == pytest.approx(math.pi / 2)


def test_cubes_of_another_layer_are_not_neighbours():
    # Cube 11 stands on a cube that the camera does not see, one layer up, 45 mm away.
    result = run([cube(10, 0.45, 0.0), cube(11, 0.495, 0.0, layer=1)])
    assert result.working_layer == 1
    assert [p.grasp_axis for p in result.picks] == [GRASP_AXIS_X]


# ------------------------------------------------------------------------------------------
# Order
# ------------------------------------------------------------------------------------------
FOUR_XY = [(0.40, 0.0), (0.50, 0.10), (0.55, -0.12), (0.70, 0.02)]


def test_order_is_by_row_sums_of_the_distance_matrix_largest_first():
    # Row sums (m): 0.6342, 0.5824, 0.6229, 0.7213 -> 3, 0, 2, 1. No two are neighbours.
    cubes = [cube(10 + i, x, y) for i, (x, y) in enumerate(FOUR_XY)]
    sums = [sum(math.dist(p, q) for q in FOUR_XY) for p in FOUR_XY]
    assert sorted(range(4), key=lambda i: -sums[i]) == [3, 0, 2, 1]
    result = run(cubes)
    assert [p.detection_index for p in result.picks] == [3, 0, 2, 1]


def test_row_sum_ties_go_to_the_lower_marker_id_then_the_lower_index():
    result = run([cube(12, 0.40, 0.0), cube(11, 0.60, 0.0)])
    assert [p.marker_id for p in result.picks] == [11, 12]
    result = run([cube(11, 0.40, 0.0), cube(11, 0.60, 0.0)])
    assert [p.detection_index for p in result.picks] == [0, 1]


def test_sorted_cubes_count_in_the_row_sums_unless_order_unsorted_only():
    sorted_cube = cube(10, 0.30, -0.40)            # in box 0
    a = cube(10, 0.45, 0.0)
    b = cube(10, 0.60, 0.20)                       # farther from the sorted cube than a
    cubes = [sorted_cube, a, b]
    seed = run(cubes)
    assert seed.sorted_cubes == (0,)
    assert [p.detection_index for p in seed.picks] == [2, 1]
    improved = run(cubes, config=PlannerConfig(order_unsorted_only=True))
    assert [p.detection_index for p in improved.picks] == [1, 2]   # a tie: the lower index


def test_nearest_to_robot_orders_greedily_from_where_the_robot_is():
    cubes = [cube(10, 0.50, 0.0), cube(10, 0.40, 0.10), cube(10, 0.42, -0.40)]
    config = PlannerConfig(order_metric="nearest_to_robot")
    result = run(cubes, config=config, robot_xy_m=(0.0, 0.0))
    # From the base: cube 1 (0.41 m); from box 0 after it: cube 2 (0.12 m), then cube 0.
    assert [p.detection_index for p in result.picks] == [1, 2, 0]
    from_elsewhere = run(cubes, config=config, robot_xy_m=(0.5, 0.05))
    assert [p.detection_index for p in from_elsewhere.picks] == [0, 2, 1]


# ------------------------------------------------------------------------------------------
# Boxes, assignment, sorted cubes
# ------------------------------------------------------------------------------------------
def test_new_ids_go_to_the_box_with_fewest_kinds_ties_to_the_lowest_box_id():
    cubes = [cube(13, 0.45, 0.0), cube(11, 0.55, 0.0), cube(12, 0.45, 0.10), cube(10, 0.55, 0.1)]
    result = run(cubes, boxes=THREE_BOXES)
    assert result.assignment == {10: 0, 11: 1, 12: 2, 13: 0}


def test_a_box_gets_a_second_kind_only_when_all_boxes_have_one():
    first = run([cube(10, 0.45, 0.0), cube(11, 0.55, 0.0)], boxes=THREE_BOXES)
    assert first.assignment == {10: 0, 11: 1}
    second = run([cube(11, 0.55, 0.0), cube(12, 0.45, 0.1)], boxes=[], state=first.state)
    assert second.assignment == {10: 0, 11: 1, 12: 2}
    third = run([cube(14, 0.45, 0.0), cube(13, 0.55, 0.0)], boxes=[], state=second.state)
    assert third.assignment == {10: 0, 11: 1, 12: 2, 13: 0, 14: 1}
    assert [(p.marker_id, p.box_marker_id) for p in third.picks] == [(13, 0), (14, 1)]


def test_boxes_come_from_the_first_photo_only():
    first = run([cube(10, 0.45, 0.0)], boxes=THREE_BOXES)
    assert [b.marker_id for b in first.state.boxes] == [0, 1, 2]
    moved = [BoxDetection(0, (0.45, 0.0, 0.0))]   # a later box detection is ignored
    second = run([cube(10, 0.45, 0.0)], boxes=moved, state=first.state)
    assert second.state.boxes == first.state.boxes
    assert second.sorted_cubes == ()
    assert second.picks[0].place_position_m[:2] == (0.30, -0.40)


def test_plan_returns_a_new_state_and_leaves_the_old_one_alone():
    first = run([cube(10, 0.45, 0.0)])
    before = dict(first.state.assignment)
    second = run([cube(11, 0.45, 0.0)], state=first.state)
    assert first.state.assignment == before == {10: 0}
    assert second.state.assignment == {10: 0, 11: 0}
    assert second.state.photo_count == 2
    assert first.state.photo_count == 1


@pytest.mark.parametrize("distance_m, is_sorted", [(0.099, True), (0.101, False)])
def test_a_cube_within_100_mm_of_its_box_is_sorted(distance_m, is_sorted):
    result = run([cube(10, 0.30 + distance_m, -0.40), cube(10, 0.60, 0.20)])
    assert (0 in result.sorted_cubes) is is_sorted
    assert (0 in picks_by_index(result)) is (not is_sorted)
    assert 0 not in [u.detection_index for u in result.unsolvable]


def test_the_sorted_distance_is_measured_to_the_assigned_box():
    # Cube 11 goes to box 1; lying in box 0 it is not sorted.
    result = run([cube(10, 0.60, 0.0), cube(11, 0.30, -0.40)], boxes=THREE_BOXES)
    assert result.assignment[11] == 1
    assert result.sorted_cubes == ()
    assert picks_by_index(result)[1].box_marker_id == 1


# ------------------------------------------------------------------------------------------
# Layers and virtual cubes
# ------------------------------------------------------------------------------------------
def test_layers_from_the_centre_z():
    assert layer_from_z(0.02, SIZE_M) == 0
    assert layer_from_z(0.06, SIZE_M) == 1
    assert layer_from_z(0.039, SIZE_M) == 0
    assert layer_from_z(0.041, SIZE_M) == 1   # bottom face 21 mm up: above the half-way mark
    noise = [0.015, -0.015, 0.01, -0.01, 0.019, -0.019, 0.0, 0.005, -0.005, 0.012]
    z = np.array([(k + 0.5) * SIZE_M + noise[k] for k in range(10)])
    assert layer_from_z(z, SIZE_M).tolist() == list(range(10))


def test_a_tower_of_ten_has_ten_layers_and_its_top_is_the_working_layer():
    tower = [CubeDetection(10, (0.45, 0.0, (k + 0.5) * SIZE_M + (0.009 if k % 2 else -0.009)),
                           0.0) for k in range(10)]
    result = run(tower)
    assert result.layers == tuple(range(10))
    assert result.working_layer == 9
    assert [p.detection_index for p in result.picks] == [9]
    assert result.unsolvable == ()


def test_a_given_layer_wins_over_z():
    result = run([CubeDetection(10, (0.45, 0.0, 0.02), 0.0, layer=3)])
    assert result.layers == (3,)
    assert result.working_layer == 3


def block_2x2(first_id, x0, y0, layer):
    return [cube(first_id + k, x0 + dx, y0 + dy, layer=layer)
            for k, (dx, dy) in enumerate([(0.0, 0.0), (0.04, 0.0), (0.0, 0.04), (0.04, 0.04)])]


def test_an_ungraspable_top_puts_virtual_cubes_below_that_take_part_in_the_rule():
    # Layer 1: a 2x2 block, every cube mixed (along x, across y, diagonal 0.707 > 0.70).
    # Layer 0: the block's hidden supports (not detected), cube 4 50 mm to the right of the
    # block, cube 5 alone far away.
    block = block_2x2(10, 0.45, 0.0, layer=1)
    beside = cube(20, 0.54, 0.0)
    alone = cube(21, 0.45, 0.30)
    result = run(block + [beside, alone])
    assert result.working_layer == 0
    assert [(u.detection_index, u.reason) for u in result.unsolvable] == [
        (k, REASON_MIXED_NEIGHBOURS) for k in range(4)]
    assert [(v.position_m[:2], v.layer, v.source_index) for v in result.virtual_cubes] == [
        (block[k].position_m[:2], 0, k) for k in range(4)]
    assert all(v.position_m[2] == pytest.approx(0.02) for v in result.virtual_cubes)
    picks = picks_by_index(result)
    assert set(picks) == {4, 5}
    # Without the virtual cubes cube 4 would have no neighbour and be grasped along x.
    assert picks[4].grasp_axis == GRASP_AXIS_Y
    assert picks[5].grasp_axis == GRASP_AXIS_X
    assert run([beside, alone]).picks[0].grasp_axis == GRASP_AXIS_X


def test_virtual_cubes_fill_every_layer_down_to_the_working_one():
    block = block_2x2(10, 0.45, 0.0, layer=2)
    alone = cube(21, 0.45, 0.30)
    result = run(block + [alone])
    assert result.working_layer == 0
    assert sorted((v.layer, v.source_index) for v in result.virtual_cubes) == sorted(
        [(1, k) for k in range(4)] + [(0, k) for k in range(4)])
    assert [p.detection_index for p in result.picks] == [4]


def test_a_layer_of_virtual_cubes_only_is_skipped_even_if_one_would_be_free():
    # One mixed cube on top of a hidden tower: the virtual cube under it is never picked.
    block = block_2x2(10, 0.45, 0.0, layer=1)
    result = run(block)
    assert result.working_layer is None
    assert result.picks == ()
    assert len(result.virtual_cubes) == 4


def test_a_detected_cube_under_an_unsolvable_one_is_covered_not_doubled():
    block = block_2x2(10, 0.45, 0.0, layer=1)
    seen_below = cube(30, 0.45, 0.0, layer=0)     # its side marker was seen
    alone = cube(21, 0.45, 0.30)
    result = run(block + [seen_below, alone])
    assert result.working_layer == 0
    reasons = {u.detection_index: u.reason for u in result.unsolvable}
    assert reasons[4] == REASON_COVERED
    assert sorted(v.source_index for v in result.virtual_cubes) == [1, 2, 3]
    assert [p.detection_index for p in result.picks] == [5]


def test_lower_layers_are_left_alone_while_a_higher_layer_has_a_graspable_cube():
    top = cube(10, 0.45, 0.0, layer=1)
    lower = [cube(11, 0.60, 0.0), cube(12, 0.60, 0.10)]
    result = run([top] + lower)
    assert result.working_layer == 1
    assert [p.detection_index for p in result.picks] == [0]
    assert result.unsolvable == () and result.virtual_cubes == ()


# ------------------------------------------------------------------------------------------
# Transfer height and placement
# ------------------------------------------------------------------------------------------
def test_seed_transfer_height_is_above_the_highest_initial_layer():
    tower = [cube(10, 0.45, 0.0, layer=k) for k in range(3)]
    first = run(tower)
    expected_m = 3 * SIZE_M + 0.03 + SIZE_M / 2    # bottom face 30 mm above the top of layer 2
    assert first.state.highest_initial_layer == 2
    assert first.picks[0].transfer_height_m == pytest.approx(expected_m)
    later = run([cube(10, 0.45, 0.0)], state=first.state)
    assert later.picks[0].transfer_height_m == pytest.approx(expected_m)


def test_collision_aware_transfer_clears_only_what_stands_in_the_corridor():
    # A lone cube on the table goes to box 0; a 2x2 block of towers five layers high (only its
    # mixed top is seen, the rest becomes virtual cubes) stands either aside or right on the way.
    config = PlannerConfig(collision_aware_transfer=True)
    lone = cube(10, 0.45, 0.0)
    block_aside = block_2x2(30, 0.60, 0.30, layer=4)
    block_between = block_2x2(30, 0.375, -0.20, layer=4)   # the segment crosses x = 0.375 here
    seed = run([lone] + block_aside)
    assert seed.working_layer == 0 and [p.detection_index for p in seed.picks] == [0]
    assert seed.picks[0].transfer_height_m == pytest.approx(5 * SIZE_M + 0.03 + 0.02)
    aside = run([lone] + block_aside, config=config)
    # Nothing in the way but the box walls (0.05 m): the bottom face 0.03 m above them.
    assert aside.picks[0].transfer_height_m == pytest.approx(0.05 + 0.03 + 0.02)
    between = run([lone] + block_between, config=config)
    assert between.picks[0].transfer_height_m == pytest.approx(5 * SIZE_M + 0.03 + 0.02)


def test_collision_aware_transfer_counts_virtual_cubes_and_its_own_layer():
    config = PlannerConfig(collision_aware_transfer=True)
    # A free cube of layer 1 (on a detected support) clears its own height and the box walls.
    lone_high = cube(10, 0.45, 0.0, layer=1)
    support = cube(11, 0.45, 0.0, layer=0)
    block = block_2x2(30, 0.60, 0.30, layer=1)
    result = run([lone_high, support] + block, config=config)
    assert [p.detection_index for p in result.picks] == [0]
    assert result.picks[0].transfer_height_m == pytest.approx(2 * SIZE_M + 0.03 + 0.02)
    # A block whose mixed top sits at layer 2 over virtual supports, right on the path of a
    # layer-0 cube to box 0: the virtual cubes are not what it must clear, the block's top is.
    high_block = block_2x2(30, 0.375, -0.20, layer=2)
    result = run([cube(10, 0.45, 0.0)] + high_block, config=config)
    assert result.working_layer == 0
    assert len(result.virtual_cubes) == 8
    assert result.picks[0].transfer_height_m == pytest.approx(3 * SIZE_M + 0.03 + 0.02)


def test_seed_mode_places_at_the_box_centre_on_the_pile():
    result = run([cube(10, 0.45, 0.0), cube(10, 0.60, 0.2), cube(10, 0.30, -0.40)])
    assert result.sorted_cubes == (2,)
    for k, p in enumerate(result.picks):
        assert p.slot_index is None
        assert p.place_position_m[:2] == (0.30, -0.40)
        # One cube already lies in the box: the first placed rests on it, the next on that.
        assert p.place_position_m[2] == pytest.approx((k + 1.5) * SIZE_M)
        assert p.place_finger_yaw_rad == p.finger_yaw_rad


def test_slots_fill_the_grid_in_order_and_a_full_box_is_reported():
    config = PlannerConfig(use_slots=True)
    assert len(config.slot_offsets_m()) == 9     # 3 x 3 in 0.14 m with 5 mm gaps
    cubes = [cube(10, 0.40 + 0.08 * (k % 5), 0.10 * (k // 5)) for k in range(10)]
    result = run(cubes, config=config)
    assert [p.slot_index for p in result.picks] == list(range(9))
    place_xy = np.array([p.place_position_m[:2] for p in result.picks])
    gaps = np.hypot(*(place_xy[:, None, :] - place_xy[None, :, :]).transpose(2, 0, 1))
    assert gaps[~np.eye(9, dtype=bool)].min() == pytest.approx(0.045)
    assert np.all(np.abs(place_xy - (0.30, -0.40)) <= 0.07 - 0.02 - 0.005 + 1e-12)
    assert [(u.reason, u.marker_id) for u in result.unsolvable] == [(REASON_BOX_FULL, 10)]
    assert result.full_boxes == (0,)


def test_a_slot_taken_by_a_cube_already_in_the_box_is_skipped():
    config = PlannerConfig(use_slots=True)
    slot_0 = BOX_0.position_m[0] - 0.045, BOX_0.position_m[1] - 0.045
    result = run([cube(10, *slot_0), cube(10, 0.45, 0.0)], config=config)
    assert result.sorted_cubes == (0,)
    assert [p.slot_index for p in result.picks] == [1]
    assert result.full_boxes == ()


def test_two_slot_layers_fill_the_floor_then_the_level_above():
    config = PlannerConfig(use_slots=True, slot_layers=2)
    cubes = [cube(10, 0.40 + 0.08 * (k % 5), 0.10 * (k // 5)) for k in range(20)]
    result = run(cubes, config=config)
    assert len(result.picks) == 18
    floor, above = result.picks[:9], result.picks[9:]
    assert [p.slot_index for p in floor] == list(range(9))
    assert all(p.place_position_m[2] == pytest.approx(0.5 * SIZE_M) for p in floor)
    assert sorted(p.slot_index for p in above) == list(range(9))
    assert all(p.place_position_m[2] == pytest.approx(1.5 * SIZE_M) for p in above)
    below = {p.slot_index: p.place_position_m[:2] for p in floor}
    for p in above:                                   # each stands on the one placed before
        assert p.place_position_m[:2] == pytest.approx(below[p.slot_index])
    assert [u.reason for u in result.unsolvable] == [REASON_BOX_FULL] * 2
    assert result.full_boxes == (0,)


def test_three_slot_layers_fill_each_level_before_the_next():
    """The main job's planner (config/params/planner_node.yaml: slot_layers 3): 27 places per box,
    level by level, each place on the one below it."""
    config = PlannerConfig(use_slots=True, slot_layers=3)
    cubes = [cube(10, 0.40 + 0.08 * (k % 5), 0.10 * (k // 5) - 0.1) for k in range(28)]
    result = run(cubes, config=config)
    assert len(result.picks) == 27
    for level in range(3):
        picks = result.picks[9 * level: 9 * (level + 1)]
        assert sorted(p.slot_index for p in picks) == list(range(9))
        assert all(p.place_position_m[2] == pytest.approx((level + 0.5) * SIZE_M) for p in picks)
    assert [u.reason for u in result.unsolvable] == [REASON_BOX_FULL]


def test_a_second_level_place_stands_on_the_cube_found_below_it():
    config = PlannerConfig(use_slots=True, slot_layers=2)
    offsets = config.slot_offsets_m()
    in_box = [cube(10, 0.30 + dx + 0.003, -0.40 + dy - 0.002) for dx, dy in offsets]   # level 0, a bit off
    in_box.append(cube(10, 0.30 + offsets[0][0], -0.40 + offsets[0][1], layer=1))     # slot 0 of level 1 taken
    result = run(in_box + [cube(10, 0.45, 0.0)], config=config)
    (p,) = result.picks
    assert p.slot_index == 1
    assert p.place_position_m == pytest.approx((0.30 + offsets[1][0] + 0.003, -0.40 + offsets[1][1] - 0.002,
                                                1.5 * SIZE_M))
    # with one level the same box is full
    one = run(in_box + [cube(10, 0.45, 0.0)], config=PlannerConfig(use_slots=True))
    assert one.picks == () and one.full_boxes == (0,)


def test_a_floor_slot_between_2_high_piles_along_both_axes_is_not_offered():
    """Slot 0 (a corner) is empty, slots 1 (beside it along the box x) and 3 (along y) hold 2-high
    piles: the fingers, closing along either axis, would come down beside a cube above the one
    they put down (stress seed 4100: a cube parked ten times). The next free floor slot is
    offered instead; with a pile along one axis only, slot 0 is."""
    config = PlannerConfig(use_slots=True, slot_layers=2)
    offsets = config.slot_offsets_m()

    def pile(slot, high=True):
        x, y = 0.30 + offsets[slot][0], -0.40 + offsets[slot][1]
        return [cube(10, x, y)] + ([cube(10, x, y, layer=1)] if high else [])

    both = pile(1) + pile(3)
    (p,) = run(both + [cube(10, 0.45, 0.0)], config=config).picks
    assert p.slot_index == 2 and p.place_position_m[2] == pytest.approx(0.5 * SIZE_M)
    one_axis = pile(1) + pile(3, high=False)
    (p,) = run(one_axis + [cube(10, 0.45, 0.0)], config=config).picks
    assert p.slot_index == 0 and p.place_position_m[2] == pytest.approx(0.5 * SIZE_M)


def test_slot_placement_turns_the_cube_square_to_the_box():
    config = PlannerConfig(use_slots=True)
    box = BoxDetection(0, (0.30, -0.40, 0.0), 0.2)
    (p,) = run([cube(10, 0.45, 0.0, yaw=0.5)], boxes=[box], config=config).picks
    assert p.place_finger_yaw_rad - p.finger_yaw_rad == pytest.approx(-0.3)
    # The slot grid turns with the box.
    offset = np.array(p.place_position_m[:2]) - (0.30, -0.40)
    c, s = math.cos(0.2), math.sin(0.2)
    local = (c * offset[0] + s * offset[1], -s * offset[0] + c * offset[1])
    assert local == pytest.approx((-0.045, -0.045))


# ------------------------------------------------------------------------------------------
# Errors
# ------------------------------------------------------------------------------------------
@pytest.mark.parametrize("bad_cube, message", [
    (CubeDetection(11, (0.5, float("nan"), 0.02), 0.0), r"cubes\[1\] \(marker 11\)\.position_m"),
    (CubeDetection(11, (0.5, 0.1, float("inf")), 0.0), r"cubes\[1\] \(marker 11\)\.position_m"),
    (CubeDetection(11, (0.5, 0.1, 0.02), float("nan")), r"cubes\[1\] \(marker 11\)\.yaw_rad"),
    (CubeDetection(11, (0.5, 0.1), 0.0), r"cubes\[1\] \(marker 11\)\.position_m must be three"),
    (CubeDetection(11, (0.5, 0.1, 0.02), 0.0, layer=-1), r"cubes\[1\] \(marker 11\)\.layer"),
    (CubeDetection(2, (0.5, 0.1, 0.02), 0.0), r"cubes\[1\] \(marker 2\).*box marker id"),
    (CubeDetection(11, (0.5, 0.1, 0.005), 0.0), r"cubes\[1\] \(marker 11\) is under the table"),
    (CubeDetection("11", (0.5, 0.1, 0.02), 0.0), r"cubes\[1\]\.marker_id must be an int"),
])
def test_invalid_cubes_raise_naming_the_entry(bad_cube, message):
    with pytest.raises(ValueError, match=message):
        run([cube(10, 0.45, 0.0), bad_cube])


def test_a_cube_just_above_the_under_table_limit_is_accepted():
    result = run([CubeDetection(10, (0.45, 0.0, 0.0101), 0.0)])
    assert result.layers == (0,)


def test_two_detections_of_one_cube_raise():
    with pytest.raises(ValueError, match=r"cubes\[0\] \(marker 10\) and cubes\[2\] \(marker 10\)"
                                          r" are one physical cube detected twice"):
        run([cube(10, 0.45, 0.0), cube(11, 0.60, 0.0), CubeDetection(10, (0.46, 0.005, 0.025),
                                                                       0.0)])
    # Same xy, 28 mm apart in z but in one layer: also one cube.
    with pytest.raises(ValueError, match=r"cubes\[0\] .* and cubes\[1\] .* layers 0 and 0"):
        run([CubeDetection(10, (0.45, 0.0, 0.011), 0.0), CubeDetection(10, (0.45, 0.0, 0.039),
                                                                       0.0)])
    # A cube on top of another (40 mm apart) is not a duplicate.
    assert len(run([cube(10, 0.45, 0.0), cube(10, 0.45, 0.0, layer=1)]).picks) == 1


def test_no_boxes_at_the_first_photo_raise():
    with pytest.raises(ValueError, match="no boxes at the first photo"):
        run([cube(10, 0.45, 0.0)], boxes=[])
    first = run([cube(10, 0.45, 0.0)])
    assert run([cube(10, 0.45, 0.0)], boxes=[], state=first.state).picks


def test_more_kinds_than_boxes_raise_when_sharing_is_forbidden():
    config = PlannerConfig(allow_box_sharing=False)
    boxes = [BoxDetection(0, (0.30, -0.40, 0.0)), BoxDetection(1, (0.30, 0.40, 0.0))]
    ok = run([cube(10, 0.45, 0.0), cube(11, 0.55, 0.0)], boxes=boxes, config=config)
    assert ok.assignment == {10: 0, 11: 1}
    with pytest.raises(ValueError, match=r"cube marker id 12 is kind number 3 .* only 2 boxes"
                                         r".*allow_box_sharing is False"):
        run([cube(12, 0.45, 0.1)], boxes=[], config=config, state=ok.state)
    shared = run([cube(12, 0.45, 0.1)], boxes=[], state=ok.state)
    assert shared.assignment[12] == 0


@pytest.mark.parametrize("boxes, message", [
    ([BoxDetection(7, (0.3, -0.4, 0.0))], r"boxes\[0\] \(marker 7\): 7 is not a box marker id"),
    ([BoxDetection(0, (0.3, -0.4, 0.0)), BoxDetection(0, (0.3, 0.4, 0.0))],
     r"boxes\[1\] \(marker 0\): box marker 0 detected twice"),
    ([BoxDetection(0, (0.3, float("nan"), 0.0))], r"boxes\[0\] \(marker 0\)\.position_m"),
    ([BoxDetection(0, (0.3, -0.4, 0.0), float("inf"))], r"boxes\[0\] \(marker 0\)\.yaw_rad"),
])
def test_invalid_boxes_raise_naming_the_entry(boxes, message):
    with pytest.raises(ValueError, match=message):
        run([cube(10, 0.45, 0.0)], boxes=boxes)


@pytest.mark.parametrize("kwargs, message", [
    ({"dot_threshold": 1.5}, r"dot_threshold must be in \[0, 1\]"),
    ({"neighbour_distance_m": 0.0}, r"neighbour_distance_m must be a finite number > 0"),
    ({"cube_size_m": float("nan")}, r"cube_size_m must be a finite number > 0"),
    ({"order_metric": "farthest"},
     r"order_metric must be one of \('row_sum', 'nearest_to_robot'\)"),
    ({"allow_box_sharing": "no"}, r"allow_box_sharing must be True or False"),
    ({"box_marker_ids": (0, 1, 1)}, r"box_marker_ids has a repeated id"),
    ({"box_marker_ids": (0, 1.5)}, r"box_marker_ids must hold ints"),
    ({"use_slots": True, "box_inner_size_m": (0.03, 0.14)}, r"use_slots needs at least one slot"),
    ({"under_table_tolerance_m": 0.02}, r"under_table_tolerance_m must be below"),
    ({"box_inner_size_m": (0.14,)}, r"box_inner_size_m must be two finite numbers"),
    ({"slot_layers": 0}, r"slot_layers must be a whole number >= 1"),
    ({"slot_layers": 1.5}, r"slot_layers must be a whole number >= 1"),
    ({"relax_when_stuck": "yes"}, r"relax_when_stuck must be True or False"),
])
def test_invalid_config_raises_naming_the_field(kwargs, message):
    with pytest.raises(ValueError, match=message):
        PlannerConfig(**kwargs)


def test_invalid_call_arguments_raise():
    with pytest.raises(ValueError, match="current_wrist_yaw_rad must be a finite number"):
        run([cube(10, 0.45, 0.0)], current_wrist_yaw_rad=float("nan"))
    with pytest.raises(ValueError, match="robot_xy_m must be two finite numbers"):
        run([cube(10, 0.45, 0.0)], robot_xy_m=(0.0,))
    bad_state = PlannerState(boxes=(BOX_0,), assignment={10: 5})
    with pytest.raises(ValueError, match="maps cube id 10 to box 5"):
        run([cube(10, 0.45, 0.0)], state=bad_state)


# ------------------------------------------------------------------------------------------
# Determinism
# ------------------------------------------------------------------------------------------
def test_the_same_input_gives_the_same_plan_and_input_order_does_not_matter():
    cubes = block_2x2(10, 0.45, 0.0, layer=1) + [cube(20, 0.54, 0.0), cube(21, 0.45, 0.30)] + [
        cube(22 + i, x, y + 0.35) for i, (x, y) in enumerate(FOUR_XY)]
    first = run(cubes, boxes=THREE_BOXES)
    assert run(cubes, boxes=THREE_BOXES) == first
    reversed_plan = run(cubes[::-1], boxes=THREE_BOXES[::-1])

    def key(result):
        return [(p.marker_id, p.position_m, p.grasp_axis, p.finger_yaw_rad, p.box_marker_id)
                for p in result.picks]

    assert key(reversed_plan) == key(first)
    assert reversed_plan.assignment == first.assignment


def test_a_motion_blocked_cube_is_unsolvable_and_the_plan_goes_a_layer_down():
    # two towers: A (3 high) and B (2 high); the coordinator found no motion for A's top
    a_top, b_top = cube(10, 0.45, 0.10, layer=2), cube(11, 0.45, -0.10, layer=1)
    cubes = [cube(10, 0.45, 0.10), cube(10, 0.45, 0.10, layer=1), a_top, cube(11, 0.45, -0.10), b_top]
    free = run(cubes)
    assert free.working_layer == 2 and [p.position_m for p in free.picks] == [a_top.position_m]
    blocked = run(cubes, motion_blocked_m=[(a_top.position_m[0] + 0.004, a_top.position_m[1], a_top.position_m[2])])
    assert blocked.working_layer == 1
    assert [p.position_m for p in blocked.picks] == [b_top.position_m]      # A's layer 1 is covered
    reasons = {u.position_m: u.reason for u in blocked.unsolvable}
    assert reasons[a_top.position_m] == REASON_MOTION_BLOCKED
    assert reasons[cubes[1].position_m] == REASON_COVERED
    # a blocked position that matches no cube changes nothing
    assert run(cubes, motion_blocked_m=[(0.2, 0.2, 0.02)]).picks == free.picks


def test_motion_blocked_positions_are_validated():
    with pytest.raises(ValueError, match="motion_blocked_m"):
        run([cube(10, 0.45, 0.0)], motion_blocked_m=[(0.1, 0.2)])
    with pytest.raises(ValueError, match="not finite"):
        run([cube(10, 0.45, 0.0)], motion_blocked_m=[(0.1, float("nan"), 0.02)])


def test_a_slot_with_something_tilted_in_it_is_taken_at_every_level():
    config = PlannerConfig(use_slots=True, slot_layers=2)
    offsets = config.slot_offsets_m()
    tilted = (0.30 + offsets[0][0] + 0.004, -0.40 + offsets[0][1], 0.05)     # leaning in slot 0
    free = run([cube(10, 0.45, 0.0)], config=config)
    assert [p.slot_index for p in free.picks] == [0]
    (p,) = run([cube(10, 0.45, 0.0)], config=config, occupied_m=[tilted]).picks
    assert p.slot_index == 1 and p.place_position_m[2] == pytest.approx(0.5 * SIZE_M)
    # the floor full but for slot 0, which holds the tilted cube: the next level, never slot 0
    in_box = [cube(10, 0.30 + dx, -0.40 + dy) for dx, dy in offsets[1:]]
    result = run(in_box + [cube(10, 0.45, 0.0)], config=config, occupied_m=[tilted])
    (p,) = result.picks
    assert p.slot_index == 1 and p.place_position_m[2] == pytest.approx(1.5 * SIZE_M)
    with pytest.raises(ValueError, match="occupied_m"):
        run([cube(10, 0.45, 0.0)], config=config, occupied_m=[(0.1, 0.2)])


def test_relax_when_stuck_plans_a_cluster_the_neighbour_rule_leaves():
    # an L of three cubes: the corner has a neighbour along its marker x (45 mm) and one across
    # (60 mm), so the seed's rule refuses it; the two ends are graspable. With both ends blocked
    # (the coordinator found no motion for them) nothing is left to pick: the run would end.
    corner = cube(10, 0.45, 0.0)
    along = cube(11, 0.495, 0.0, yaw=0.3)      # 45 mm along the corner's marker x
    across = cube(11, 0.45, 0.06, yaw=0.3)     # 60 mm across it
    seed = run([corner, along, across], config=PlannerConfig())
    assert all(p.position_m != corner.position_m for p in seed.picks)
    stuck = run([corner, along, across], config=PlannerConfig(),
                motion_blocked_m=[along.position_m, across.position_m])
    assert stuck.picks == () and stuck.relaxed is False
    relaxed = run([corner, along, across], config=PlannerConfig(relax_when_stuck=True),
                  motion_blocked_m=[along.position_m, across.position_m])
    assert relaxed.relaxed is True
    (p,) = relaxed.picks
    assert p.position_m == corner.position_m
    # the neighbour along x is nearer (45 mm) than the one across (60 mm): fingers close along y,
    # i.e. they sit on the corner's +-y sides, towards the farther neighbour
    assert p.grasp_axis == GRASP_AXIS_Y
    # nothing stuck: relaxing changes nothing
    free = [cube(10, 0.45, 0.0), cube(11, 0.45, 0.2)]
    assert run(free, config=PlannerConfig(relax_when_stuck=True)).picks == run(free).picks
    assert run(free, config=PlannerConfig(relax_when_stuck=True)).relaxed is False


def test_per_stack_plans_the_top_of_every_stack_highest_layer_first():
    # a tower of three and, apart, a stack of two and a lone cube: the seed's rule plans the
    # tower's top only; per stack, the three tops, layer 2 first, then layer 1, then layer 0
    tower = [cube(10, 0.45, 0.0, layer=k) for k in range(3)]
    pair = [cube(11, 0.45, 0.20, layer=k) for k in range(2)]
    lone = cube(12, 0.50, -0.20)
    seed = run(tower + pair + [lone])
    assert [p.layer for p in seed.picks] == [2] and seed.working_layer == 2
    stacked = run(tower + pair + [lone], config=PlannerConfig(per_stack=True))
    assert [(p.marker_id, p.layer) for p in stacked.picks] == [(10, 2), (11, 1), (12, 0)]
    assert stacked.working_layer == 2
    # what stands under a picked top is left for the next photo, reported as covered
    covered = {(u.marker_id, u.layer) for u in stacked.unsolvable}
    assert (10, 1) in covered and (11, 0) in covered and (10, 0) in covered
    # the tower's top without a motion (the coordinator says so): the other stacks go on
    blocked = run(tower + pair + [lone], config=PlannerConfig(per_stack=True),
                  motion_blocked_m=[tower[2].position_m])
    assert [(p.marker_id, p.layer) for p in blocked.picks] == [(11, 1), (12, 0)]


def test_per_stack_shares_the_boxes_free_slots_between_layers():
    config = PlannerConfig(per_stack=True, use_slots=True)
    stacks = [cube(10, 0.45, 0.0, layer=1), cube(10, 0.45, 0.0), cube(10, 0.50, 0.15)]
    result = run(stacks, config=config)
    slots = [(p.box_marker_id, p.slot_index) for p in result.picks]
    assert len(result.picks) == 2 and len(set(slots)) == 2, slots
