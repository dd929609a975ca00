"""Slot occupancy from footprints (issue 11, item 5): with ``use_slots`` a slot is taken by any cube
whose turned square reaches into it, not only by a cube whose centre is within one cube size.

The planner's free slots are read from its picks: with many cubes to sort and one level, the picks
take the free slots of the box in index order. Where a placed cube would stand is checked against
the cubes already in the box with the scene package's own footprint test (an implementation apart
from the planner's).
"""
import math

import numpy as np
import pytest

from cube_sorter_planner.planning import BoxDetection, CubeDetection, PlannerConfig, plan
from cube_sorter_robot.scene import Footprint, _rects_overlap

SIZE_M = 0.04
BOX_XY = (0.30, -0.40)


def _cube(marker_id, x, y, yaw=0.0, layer=0):
    return CubeDetection(marker_id, (x, y, (layer + 0.5) * SIZE_M), yaw)


def _to_sort(n):
    """n cubes of id 10 far from the box, free of each other: each becomes a pick."""
    return [_cube(10, 0.40 + 0.08 * (k % 5), 0.10 * (k // 5)) for k in range(n)]


def _slot_xy(config, box_yaw, slot):
    c, s = math.cos(box_yaw), math.sin(box_yaw)
    dx, dy = config.slot_offsets_m()[slot]
    return BOX_XY[0] + c * dx - s * dy, BOX_XY[1] + s * dx + c * dy


def _offered(in_box, box_yaw, config=None):
    config = config or PlannerConfig(use_slots=True)
    box = BoxDetection(0, (*BOX_XY, 0.0), box_yaw)
    result = plan(in_box + _to_sort(12), [box], config)
    return result, [p.slot_index for p in result.picks]


def _placed_footprints(result, box_yaw):
    return [Footprint(p.place_position_m[0], p.place_position_m[1], SIZE_M / 2, SIZE_M / 2, box_yaw)
            for p in result.picks]


@pytest.mark.parametrize("turn_deg", [40.0, 45.0])
@pytest.mark.parametrize("distance_mm", [41.0, 45.0, 48.0])
@pytest.mark.parametrize("box_yaw", [0.0, 0.37])
def test_a_turned_cube_beside_a_slot_takes_it(turn_deg, distance_mm, box_yaw):
    """A cube turned 40-45 deg to the box whose centre is 41-48 mm from slot 5's centre (along the
    box x axis, towards slot 4) reaches into slot 5: the old rule (centre within 40 mm) offered it,
    and a cube placed there would overlap the turned one."""
    config = PlannerConfig(use_slots=True)
    c, s = math.cos(box_yaw), math.sin(box_yaw)
    sx, sy = _slot_xy(config, box_yaw, 5)
    d = distance_mm / 1000.0
    turned = _cube(11, sx - c * d, sy - s * d, yaw=box_yaw + math.radians(turn_deg))
    assert math.hypot(turned.position_m[0] - sx, turned.position_m[1] - sy) > SIZE_M  # old rule: free
    result, slots = _offered([turned], box_yaw, config)
    assert 5 not in slots
    assert len(slots) >= 3          # the slots it does not reach are still offered
    cube_print = Footprint(turned.position_m[0], turned.position_m[1], SIZE_M / 2, SIZE_M / 2,
                           turned.yaw_rad)
    for placed in _placed_footprints(result, box_yaw):
        assert not _rects_overlap(placed, cube_print)


def test_a_cube_turned_45_deg_in_the_middle_slot_takes_its_four_side_neighbours():
    """Turned 45 deg in slot 4 (the middle), the cube's corners reach 28 mm: into slots 1, 3, 5, 7
    (45 mm away), not into the corner slots 0, 2, 6, 8 (64 mm away diagonally, face first)."""
    config = PlannerConfig(use_slots=True)
    x, y = _slot_xy(config, 0.0, 4)
    result, slots = _offered([_cube(11, x, y, yaw=math.pi / 4)], 0.0, config)
    assert slots == [0, 2, 6, 8]
    assert result.full_boxes == (0,)           # the four corners were all it had


def test_a_cube_clear_of_a_slot_leaves_it_free():
    """Not every neighbour takes a slot: a cube turned 45 deg 52 mm from slot 5's centre clears it
    by 2 mm, and a cube square to the box 46 mm away (its own slot, 1 mm off) leaves it free."""
    config = PlannerConfig(use_slots=True)
    sx, sy = _slot_xy(config, 0.0, 5)
    _, slots = _offered([_cube(11, sx - 0.052, sy, yaw=math.pi / 4)], 0.0, config)
    assert 5 in slots
    _, slots = _offered([_cube(11, sx - 0.046, sy, yaw=0.0)], 0.0, config)
    assert 5 in slots and 4 not in slots


def test_the_level_above_stands_only_on_the_cube_of_its_own_slot():
    """Two levels: a cube square to the box stands half way between slots 4 and 5. It takes both
    at level 0, but stands in one only, so only one level-1 place is offered on it (the old rule
    offered slot 4 and slot 5 of level 1 both on this one cube's xy: two cubes onto one)."""
    config = PlannerConfig(use_slots=True, slot_layers=2)
    x4, y4 = _slot_xy(config, 0.0, 4)
    x5, y5 = _slot_xy(config, 0.0, 5)
    between = _cube(11, (x4 + x5) / 2, (y4 + y5) / 2)
    result = plan([between] + _to_sort(20), [BoxDetection(0, (*BOX_XY, 0.0), 0.0)], config)
    floor = [p for p in result.picks if p.place_position_m[2] < SIZE_M]
    level_1 = [p for p in result.picks if p.place_position_m[2] > SIZE_M]
    assert sorted(p.slot_index for p in floor) == [0, 1, 2, 3, 6, 7, 8]
    on_it = [p for p in level_1 if math.hypot(p.place_position_m[0] - between.position_m[0],
                                              p.place_position_m[1] - between.position_m[1]) < 1e-9]
    assert len(on_it) == 1
    place_xy = [tuple(np.round(p.place_position_m[:2], 6)) for p in level_1]
    assert len(place_xy) == len(set(place_xy)), "two places on one cube"


def test_squares_overlap_agrees_with_the_scene_footprint_test():
    """The planner's vectorised overlap test against the scene package's separating-axis test on
    random squares of two sizes (near misses included)."""
    from cube_sorter_planner.geometry import squares_overlap_xy

    rng = np.random.default_rng(7)
    a_xy, a_yaw = rng.uniform(-0.05, 0.05, (40, 2)), rng.uniform(-np.pi, np.pi, 40)
    b_xy, b_yaw = rng.uniform(-0.05, 0.05, (30, 2)), rng.uniform(-np.pi, np.pi, 30)
    got = squares_overlap_xy(a_xy, a_yaw, 0.0215, b_xy, b_yaw, 0.02)
    want = np.array([[_rects_overlap(Footprint(*a, 0.0215, 0.0215, ya), Footprint(*b, 0.02, 0.02, yb))
                      for b, yb in zip(b_xy, b_yaw)] for a, ya in zip(a_xy, a_yaw)])
    assert got.shape == (40, 30)
    assert 0 < want.sum() < want.size
    assert np.array_equal(got, want)
