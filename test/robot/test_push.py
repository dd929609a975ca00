"""The push planner (cube_sorter_robot.motion.push), pure: which cube it pushes where, that a
grasp fits afterwards by the motion planner's own check, and that the pushed cube's path and the
fingers avoid every other cube."""
import math

import numpy as np
import pytest

from cube_sorter_robot.motion import BoxObstacle, MotionPlanner, Obstacles, PickRequest, Unreachable
from cube_sorter_robot.motion.collision import FINGER_ROOT_Z_M, GRIPPER_CLEARANCE_M
from cube_sorter_robot.motion.push import (CHAIN_MAX_M, FINGER_TIP_Z_M, PUSH_MAX_M, PUSH_OPENING_M,
                                           PUSH_PATH_CLEARANCE_M, PUSH_SHORTFALL_M, PUSH_TIP_ABOVE_BOTTOM_M,
                                           plan_push)

HALF = 0.02
BOXES = (BoxObstacle((0.33, -0.33), -1.5708), BoxObstacle((0.33, 0.33), 1.5708))
#: The dense patch of test_system.py's dense-patch test (its layer 0): three cubes 49-54 mm apart.
PATCH = [((0.4299, -0.0682, HALF), -0.405), ((0.4750, -0.0984, HALF), 0.242), ((0.4792, -0.0497, HALF), 0.100)]


@pytest.fixture(scope="module")
def planner():
    return MotionPlanner()


@pytest.fixture(scope="module")
def q_up(planner):
    return planner.kinematics.ik_tcp(np.array([[1, 0, 0, 0.4], [0, -1, 0, 0], [0, 0, -1, 0.3], [0, 0, 0, 1.0]]))[0]


def _obstacles(cubes):
    return Obstacles(np.array([c for c, _ in cubes]), np.array([y for _, y in cubes]), 0.04, BOXES)


def _pick(planner, center, yaw, q, obstacles):
    """The coordinator's pick of the cube: either face axis; raises Unreachable when neither fits."""
    first = None
    for finger_yaw in (yaw, yaw + 0.5 * math.pi):
        try:
            return planner.plan_pick_and_place(PickRequest(center, finger_yaw, (0.33, -0.33, 0.025), -1.5708, 0.15),
                                               q, obstacles)
        except Unreachable as exc:
            first = first or exc
    raise first


def _footprints_overlap(a, yaw_a, b, yaw_b, graze_m=0.0):
    """Whether two 40 mm squares (centres a, b; yaws) overlap in xy (separating axes) by more than
    ``graze_m`` [m]."""
    axes = [np.array((math.cos(y + k * 0.5 * math.pi), math.sin(y + k * 0.5 * math.pi))) for y in (yaw_a, yaw_b)
            for k in (0, 1)]
    d = np.asarray(b[:2]) - np.asarray(a[:2])
    for n in axes:
        ra = sum(HALF * abs(n @ np.array((math.cos(yaw_a + k * 0.5 * math.pi), math.sin(yaw_a + k * 0.5 * math.pi))))
                 for k in (0, 1))
        rb = sum(HALF * abs(n @ np.array((math.cos(yaw_b + k * 0.5 * math.pi), math.sin(yaw_b + k * 0.5 * math.pi))))
                 for k in (0, 1))
        if abs(n @ d) > ra + rb - graze_m:
            return False
    return True


def test_no_grasp_fits_the_patch_and_a_push_makes_one_fit(planner, q_up):
    obstacles = _obstacles(PATCH)
    for center, yaw in PATCH:
        with pytest.raises(Unreachable) as exc:
            _pick(planner, center, yaw, q_up, obstacles)
        assert exc.value.blocked_by_cube and ("finger" in exc.value.part or exc.value.part == "palm")
    (center, yaw) = PATCH[1]
    plan = plan_push(planner, center, yaw, q_up, obstacles)
    moved = np.array(plan.cube_to_m) - np.array(center)
    assert plan.distance_m == pytest.approx(np.linalg.norm(moved)) and 0.0 < plan.distance_m <= PUSH_MAX_M
    # along a face normal, sideways out of the patch: farther from one neighbour, touching none
    assert min(abs(math.remainder(plan.direction_rad - yaw - k * 0.5 * math.pi, 2 * math.pi)) for k in range(4)) < 1e-9
    assert any(np.linalg.norm(np.array(plan.cube_to_m[:2]) - other[:2]) > np.linalg.norm(np.array(center[:2]) - other[:2])
               for other, _ in (PATCH[0], PATCH[2]))
    assert not any(_footprints_overlap(plan.cube_to_m, yaw, other, y) for other, y in (PATCH[0], PATCH[2]))
    # where it ends (and 3 mm short of it) the motion planner's own check finds a grasp
    for shortfall in (0.0, 0.003):
        end = tuple(np.array(center) + moved * (1.0 - shortfall / plan.distance_m))
        after = _obstacles([PATCH[0], (end, yaw), PATCH[2]])
        assert _pick(planner, end, yaw, q_up, after)


def test_the_push_motion_is_closed_fingers_beside_the_cube_sliding_level(planner, q_up):
    center, yaw = PATCH[1]
    plan = plan_push(planner, center, yaw, q_up, _obstacles(PATCH))
    labels = [s.label for s in plan.segments]
    assert labels == ["approach", "close to push", "descend", "push", "back", "rise"]
    assert plan.segments[1].kind == "gripper" and plan.segments[1].opening_m == PUSH_OPENING_M
    kin = planner.kinematics
    push = plan.segments[3]
    start = kin.fk_tcp(plan.segments[2].q_end)
    tcps = np.array([kin.fk_tcp(p.positions_rad)[:3, 3] for p in push.points])
    z = center[2] - HALF + PUSH_TIP_ABOVE_BOTTOM_M + FINGER_TIP_Z_M
    assert np.allclose(tcps[:, 2], z, atol=1e-4) and abs(start[2, 3] - z) < 1e-4          # level, low on the face
    assert start[2, 2] < -0.999                                                              # pointing down
    d = np.array((math.cos(plan.direction_rad), math.sin(plan.direction_rad)))
    travel = (tcps[-1, :2] - start[:3, 3][:2]) @ d
    assert travel == pytest.approx(plan.distance_m + 0.005, abs=1e-4)                       # standoff + push
    # the fingers start behind the cube, not over it
    assert (start[:3, 3][:2] - np.array(center[:2])) @ d < -HALF
    # slow: the push takes longer than the rise although it is shorter
    assert push.duration_s > plan.segments[5].duration_s


def test_the_pushed_cube_never_slides_into_another(planner, q_up):
    """A cube set in the way of the push found above: the push chosen now does not end on it."""
    center, yaw = PATCH[1]
    free = plan_push(planner, center, yaw, q_up, _obstacles(PATCH))
    d = np.array((math.cos(free.direction_rad), math.sin(free.direction_rad), 0.0))
    # 2 mm beyond where the pushed cube's face would end, turned 30 deg (no face-to-face chain push)
    blocker = (tuple(np.array(free.cube_to_m) + d * 0.048), yaw + math.radians(30.0))
    scene = PATCH + [blocker]
    try:
        plan = plan_push(planner, center, yaw, q_up, _obstacles(scene))
    except Unreachable:
        return
    assert len(plan.moved) == 1
    for c, y in scene:
        if c is not center:
            assert not _footprints_overlap(plan.cube_to_m, yaw, c, y)
    assert abs(math.remainder(plan.direction_rad - free.direction_rad, 2 * math.pi)) > 1e-6 \
        or plan.distance_m < free.distance_m


def test_a_cube_higher_than_the_top_of_a_two_high_stack_is_not_pushed(planner, q_up):
    tower = [((0.45, 0.0, HALF + 0.04 * k), 0.0) for k in range(3)]
    with pytest.raises(Unreachable, match="layer 2"):
        plan_push(planner, tower[2][0], 0.0, q_up, _obstacles(tower))


def test_no_push_when_every_side_is_walled_in(planner, q_up):
    """A cube with neighbours 45 mm away on all four sides: no finger goes down beside it."""
    c = (0.45, 0.0, HALF)
    ring = [(c, 0.0)] + [((0.45 + 0.045 * math.cos(a), 0.045 * math.sin(a), HALF), 0.0)
                         for a in (0.0, 0.5 * math.pi, math.pi, 1.5 * math.pi)]
    with pytest.raises(Unreachable, match="no push fits"):
        plan_push(planner, c, 0.0, q_up, _obstacles(ring))


def test_a_chain_push_pushes_a_lone_neighbour_face_to_face_on(planner, q_up):
    """The triangle left at the end of --random 18 --seed 32 --layers 8: no grasp fits any cube and
    no finger goes down between them, but the two turned alike stand face to face 4.5 mm apart:
    one, pushed from its free side, closes the gap and pushes the other on."""
    tri = [((0.5133, -0.1100, HALF), -1.8), ((0.5566, -0.1201, HALF), -1.8), ((0.5281, -0.1626, HALF), 0.707)]
    obstacles = _obstacles(tri)
    for center, yaw in tri:
        with pytest.raises(Unreachable):
            _pick(planner, center, yaw, q_up, obstacles)
    plan = plan_push(planner, tri[1][0], tri[1][1], q_up, obstacles)
    assert len(plan.moved) == 2 and "closing the" in plan.note
    (a0, a1), (b0, b1) = plan.moved
    assert np.allclose(a0, tri[1][0]) and np.allclose(b0, tri[0][0])
    d = np.array((math.cos(plan.direction_rad), math.sin(plan.direction_rad), 0.0))
    # both along the push, the partner by the push less the gap between them
    assert np.allclose(np.array(a1) - a0, d * plan.distance_m)
    gap = (np.array(b0) - np.array(a0)) @ d - 2 * HALF
    assert np.allclose(np.array(b1) - b0, d * (plan.distance_m - gap))
    # afterwards the motion planner finds a grasp for the one the plan names; nothing overlaps the third
    after = _obstacles([(a1, tri[1][1]), (b1, tri[0][1]), tri[2]])
    for c, y in ((a1, tri[1][1]), (b1, tri[0][1])):      # (a corner may graze by PUSH_PATH_CLEARANCE_M)
        assert not _footprints_overlap(c, y, tri[2][0], tri[2][1], graze_m=-PUSH_PATH_CLEARANCE_M + 1e-6)
    target = (a1, tri[1][1]) if np.allclose(plan.grasp_center_m, a1) else (b1, tri[0][1])
    assert np.allclose(plan.grasp_center_m, target[0])
    assert _pick(planner, target[0], target[1], q_up, after)


def _two_rows(cx, cy, yaw, pitch_a=0.050, pitch_b=0.052, layers=((0, 0), (0, 0))):
    """A 2x2 patch of a dense patch's kind: centres ``pitch_a`` apart along the patch's x (row 0, row 1),
    ``pitch_b`` along its y, turned alike within 0.01 rad; ``layers[i][j]``: the highest layer of the
    stack in row i, column j (0: one table cube). [(centre, yaw)], the bottom cubes first."""
    c, s = math.cos(yaw), math.sin(yaw)
    out, tops = [], []
    for i, la in enumerate((-0.5 * pitch_a, 0.5 * pitch_a)):
        for j, lb in enumerate((-0.5 * pitch_b, 0.5 * pitch_b)):
            x, y = cx + c * la - s * lb, cy + s * la + c * lb
            for k in range(layers[i][j] + 1):
                (out if k == 0 else tops).append(((x, y, HALF + 0.04 * k), yaw + 0.01 * (i - j)))
    return out + tops


def test_a_two_row_patch_is_opened_by_a_chain_push_across_the_rows(planner, q_up):
    """2x2 single cubes 10 and 12 mm apart: every cube has two adjacent free faces, so no grasp fits
    any and every plain push goes into the patch. A corner cube pushed from its outer face towards
    the other row closes the gap and pushes its neighbour there out of that row, farther than a plain
    push goes, until a grasp fits that one; once it is picked, a grasp fits the pushed cube too."""
    patch = _two_rows(0.45, 0.05, 0.35)
    obstacles = _obstacles(patch)
    for center, yaw in patch:
        with pytest.raises(Unreachable):
            _pick(planner, center, yaw, q_up, obstacles)
    center, yaw = patch[0]
    plan = plan_push(planner, center, yaw, q_up, obstacles)
    assert len(plan.moved) == 2 and "closing the" in plan.note
    assert PUSH_MAX_M < plan.distance_m <= CHAIN_MAX_M              # no plain push frees it
    (a0, a1), (b0, b1) = plan.moved
    partner = next((c, y) for c, y in patch if np.allclose(c, b0))
    d = np.array((math.cos(plan.direction_rad), math.sin(plan.direction_rad), 0.0))
    gap = (np.array(b0) - np.array(a0)) @ d - 2 * HALF
    assert 0.0 < gap < 0.02 and np.allclose(np.array(b1) - b0, d * (plan.distance_m - gap))
    # across the rows (the partner is the cube of the other row, not the one beside it in its row)
    assert abs(math.remainder(plan.direction_rad - 0.35, math.pi)) < 1e-9
    rest = [(c, y) for c, y in patch if c is not center and c is not partner[0]]
    for c, y in rest:
        assert not _footprints_overlap(a1, yaw, c, y) and not _footprints_overlap(b1, partner[1], c, y)
    assert np.allclose(plan.grasp_center_m, b1)
    # the motion planner's own check: a grasp fits the partner where it ends (and 3 mm short of it) ...
    for shortfall in (0.0, 0.003):
        a, b = np.array(a1) - d * shortfall, np.array(b1) - d * shortfall
        after = _obstacles(rest + [(tuple(a), yaw), (tuple(b), partner[1])])
        assert _pick(planner, tuple(b), partner[1], q_up, after)
    # ... and once it is gone, one fits the cube that pushed it
    assert _pick(planner, a1, yaw, q_up, _obstacles(rest + [(a1, yaw)]))


def test_a_chain_push_leaves_every_cube_it_moves_in_reach(planner, q_up):
    """The same patch near the far edge of the reach (its outer row 0.605 m from the base): the
    push across the rows from the inner row would take the outer cube out of reach (0.64 m); the one
    chosen leaves both cubes where a grasp reaches them."""
    patch = _two_rows(0.58, 0.0, 0.0)
    obstacles = _obstacles(patch)
    for center, yaw in patch[:2]:                 # the inner row
        plan = plan_push(planner, center, yaw, q_up, obstacles)
        assert len(plan.moved) == 2
        moved = {tuple(np.round(a, 6)): b for a, b in plan.moved}
        after = [(moved.get(tuple(np.round(c, 6)), c), y) for c, y in patch]
        assert all(math.hypot(*now[:2]) < 0.62 for _, now in plan.moved)
        # the one the plan names is picked first, then the other
        first = next(p for p in after if np.allclose(p[0], plan.grasp_center_m))
        assert _pick(planner, first[0], first[1], q_up, _obstacles(after))
        after.remove(first)
        second = next(p for p in after if any(np.allclose(p[0], now) for _, now in plan.moved))
        assert _pick(planner, second[0], second[1], q_up, _obstacles(after))


def test_a_chain_push_does_not_push_a_stack(planner, q_up):
    """The other row's stacks 2 high: the partner would carry a cube on it (a push tips it): no
    chain push; the cubes of the near row have no other push either."""
    patch = _two_rows(0.45, 0.05, 0.35, layers=((0, 0), (1, 1)))
    obstacles = _obstacles(patch)
    for center, yaw in patch[:2]:
        with pytest.raises(Unreachable, match="no push fits"):
            plan_push(planner, center, yaw, q_up, obstacles)


def test_the_photo_move_after_a_push_is_free(planner, q_up):
    """A 6-high tower 0.2 m from the pushed cube (farther than the cubes the push's approach height
    clears): from the top of the usual rise the photo move (what the coordinator runs next) would
    sweep the arm into the tower; the push rises above every cube instead."""
    tower = [((0.375, -0.2716, HALF + 0.04 * k), 0.0) for k in range(6)]
    obstacles = _obstacles(PATCH + tower)
    center, yaw = PATCH[1]
    plan = plan_push(planner, center, yaw, q_up, obstacles)
    saved, planner.obstacles = planner.obstacles, obstacles
    try:
        assert planner.plan_photo(plan.segments[-1].q_end).label == "photo"
    finally:
        planner.obstacles = saved
    assert planner.kinematics.fk_tcp(plan.segments[-1].q_end)[2, 3] > 6 * 0.04


def test_a_block_of_two_high_stacks_is_opened_by_a_column_push(planner, q_up):
    """A 2x2 block of 2-high stacks 10 and 12 mm apart: no grasp fits any top (two adjacent free
    faces each), no push of a top alone opens room (it may only move outwards). The column under a
    corner top is pushed from its outer face, the top riding on its bottom, closing the gap to the
    column of the other row and pushing it on out of its row until a grasp fits that one's top;
    then one fits the pushed top, by the motion planner's own checks (the block unravels from there,
    the top layer first: test_system.py's column test)."""
    patch = _two_rows(0.45, 0.05, 0.35, layers=((1, 1), (1, 1)))
    obstacles = _obstacles(patch)
    for center, yaw in patch[4:]:
        with pytest.raises(Unreachable):
            _pick(planner, center, yaw, q_up, obstacles)
    center, yaw = patch[4]
    plan = plan_push(planner, center, yaw, q_up, obstacles)
    assert "column under it" in plan.note and len(plan.moved) == 4
    d = np.array((math.cos(plan.direction_rad), math.sin(plan.direction_rad), 0.0))
    (top0, top1), (pb0, pb1), (pt0, pt1), (b0, b1) = (tuple(map(np.array, m)) for m in plan.moved)
    # the pushed column (the top and the cube under it) moves the push distance, the partner column
    # (its bottom and its top, the cube of the other row) the push less the gap
    assert np.allclose(top0, center) and np.allclose(b0, np.array(center) - (0, 0, 0.04))
    assert np.allclose(top1 - top0, d * plan.distance_m) and np.allclose(b1 - b0, d * plan.distance_m)
    gap = (pb0 - b0) @ d - 2 * HALF
    assert 0.0 < gap < 0.02 and np.allclose(pt0, pb0 + (0, 0, 0.04))
    assert np.allclose(pb1 - pb0, d * (plan.distance_m - gap)) and np.allclose(pt1 - pt0, d * (plan.distance_m - gap))
    assert PUSH_MAX_M < plan.distance_m <= CHAIN_MAX_M
    assert abs(math.remainder(plan.direction_rad - 0.35, math.pi)) < 0.03        # across the rows
    yaws = {tuple(np.round(c, 6)): y for c, y in patch}
    moved = {tuple(np.round(a, 6)): b for a, b in plan.moved}
    rest = [(c, y) for c, y in patch if tuple(np.round(c, 6)) not in moved]
    assert len(rest) == 4
    for a, b in plan.moved:
        for c, y in rest:
            if abs(c[2] - b[2]) < 0.01:
                assert not _footprints_overlap(b, yaws[tuple(np.round(a, 6))], c, y)
    assert np.allclose(plan.grasp_center_m, pt1)
    after = [(tuple(moved.get(tuple(np.round(c, 6)), c)), y) for c, y in patch]
    # the motion planner's own check: a grasp fits the partner's top where it ends (and 3 mm short) ...
    for shortfall in (0.0, PUSH_SHORTFALL_M):
        short = [(tuple(np.array(c) - d * shortfall) if tuple(np.round(o, 6)) in moved else c, y)
                 for (c, y), (o, _) in zip(after, patch)]
        target = next(p for p, (o, _) in zip(short, patch) if np.allclose(o, pt0))
        assert _pick(planner, target[0], target[1], q_up, _obstacles(short))
    # ... and, once it is gone, one fits the pushed top (standing where the partner stood, its old place free)
    after = [p for p in after if not np.allclose(p[0], pt1)]
    pushed_top = next(p for p in after if np.allclose(p[0], top1))
    assert _pick(planner, pushed_top[0], pushed_top[1], q_up, _obstacles(after))


def test_a_column_pushes_on_a_column_turned_9_deg_but_not_14(planner, q_up):
    """A photo sees only the tops: a hidden bottom takes its top's yaw, so columns whose bottoms stand
    square to each other can look turned by as much as their tops are (8.5 deg in `--random 25 --seed
    13 --layers 6`). The column push pushes on a column turned 9 deg from it (COLUMN_YAW_TOL_RAD),
    not on one turned 14 deg."""
    def turned(deg):
        patch = _two_rows(0.45, 0.05, 0.35, layers=((1, 1), (1, 1)))
        # every column but the pushed one (both its cubes, as the photo model has them) turned
        return [(c, y + (0.0 if i in (0, 4) else math.radians(deg))) for i, (c, y) in enumerate(patch)]

    nine = turned(9.0)
    plan = plan_push(planner, nine[4][0], nine[4][1], q_up, _obstacles(nine))
    assert "column under it" in plan.note and "closing the" in plan.note and len(plan.moved) == 4
    fourteen = turned(14.0)
    try:
        other = plan_push(planner, fourteen[4][0], fourteen[4][1], q_up, _obstacles(fourteen))
    except Unreachable:
        return
    assert "closing the" not in other.note                  # pushes on no column


def test_a_column_push_pushes_the_bottom_low_with_the_palm_over_the_top(planner, q_up):
    """The fingertips push low on the bottom cube, and the palm passes over the top riding on it."""
    patch = _two_rows(0.45, 0.05, 0.35, layers=((1, 1), (1, 1)))
    plan = plan_push(planner, patch[4][0], patch[4][1], q_up, _obstacles(patch))
    kin = planner.kinematics
    push = next(s for s in plan.segments if s.label == "push on")
    tcps = np.array([kin.fk_tcp(p.positions_rad)[:3, 3] for p in push.points])
    tips = tcps[:, 2] - FINGER_TIP_Z_M
    assert np.all(tips < HALF) and np.all(tips > 0.008)                     # on the bottom cube's face
    palm_bottom = tcps[:, 2] - FINGER_ROOT_Z_M - GRIPPER_CLEARANCE_M
    assert np.all(palm_bottom > 4 * HALF)                                   # above the top (80 mm)


def test_the_column_push_keeps_the_tops_paths_clear(planner, q_up):
    """A cube at the height of the tops only (the overhanging top of another stack) just beyond where
    the partner's top would end: the bottoms' paths stay clear of it, the tops' would not; the push
    chosen then keeps every moved top off it (or there is none)."""
    patch = _two_rows(0.45, 0.05, 0.35, layers=((1, 1), (1, 1)))
    free = plan_push(planner, patch[4][0], patch[4][1], q_up, _obstacles(patch))
    d = np.array((math.cos(free.direction_rad), math.sin(free.direction_rad), 0.0))
    pt1 = np.array(free.moved[2][1])
    overhang = (tuple(pt1 + d * 0.037), 0.35)               # 3 mm into the partner top's front face
    assert overhang[0][2] == pytest.approx(0.06)
    try:
        plan = plan_push(planner, patch[4][0], patch[4][1], q_up, _obstacles(patch + [overhang]))
    except Unreachable:
        return
    assert abs(math.remainder(plan.direction_rad - free.direction_rad, 2 * math.pi)) > 1e-6 \
        or plan.distance_m < free.distance_m
    yaws = {tuple(np.round(c, 6)): y for c, y in patch}
    for a, b in plan.moved:
        if abs(b[2] - 0.06) < 0.01:
            assert not _footprints_overlap(b, yaws[tuple(np.round(a, 6))], overhang[0], overhang[1])


def test_a_column_push_does_not_push_a_taller_column(planner, q_up):
    """The other row 3 high: a column pushed on would carry two cubes (a push tips it). The same
    block 2 high is opened by a column push across the rows (above); this one has no push at all
    (along its row the corner top's column would only go out of the block, with no grasp after)."""
    patch = _two_rows(0.45, 0.05, 0.35, layers=((1, 1), (2, 2)))
    center, yaw = next((c, y) for c, y in patch if c[2] == pytest.approx(0.06)
                       and np.linalg.norm(np.array(c[:2]) - patch[0][0][:2]) < 1e-6)
    with pytest.raises(Unreachable, match="no push fits"):
        plan_push(planner, center, yaw, q_up, _obstacles(patch))
