"""Judging a run from ground truth: cubes in boxes, ids sharing boxes, reachable cubes, losses."""
import math

from cube_sorter_robot.outcome import judge
from cube_sorter_robot.scene import load_scene


def _final(scene, where):
    """final_state.json content with cube i at where[i] (x, y, z)."""
    return {"scene": scene.name, "sim_time": 10.0,
            "cubes": [{"name": c.name, "marker_id": c.marker_id, "position": list(where[i]),
                       "quaternion_wxyz": [1, 0, 0, 0]} for i, c in enumerate(scene.cubes)],
            "boxes": [{"marker_id": b.marker_id, "position": [b.x_m, b.y_m, 0.0], "yaw": b.yaw_rad,
                       "inner_size": list(scene.box_inner_size_m)} for b in scene.boxes]}


def _in_box(scene, box, k):
    # k-th cube in a box: spread in its inner area, in the box frame
    dx = (-0.03, 0.03, -0.03, 0.03, 0.0)[k % 5]
    dy = (-0.03, -0.03, 0.03, 0.03, 0.0)[k % 5]
    c, s = math.cos(box.yaw_rad), math.sin(box.yaw_rad)
    return (box.x_m + c * dx - s * dy, box.y_m + s * dx + c * dy, 0.025)


def test_all_sorted_is_success_and_a_stray_cube_is_not(repo_root):
    scene = load_scene(repo_root / "config/scenes/small.yaml")
    ids = sorted({c.marker_id for c in scene.cubes})
    box_of = {i: scene.boxes[k % len(scene.boxes)] for k, i in enumerate(ids)}
    where = [_in_box(scene, box_of[c.marker_id], k) for k, c in enumerate(scene.cubes)]
    reach = {c.name: True for c in scene.cubes}
    v = judge(scene, _final(scene, where), reach)
    assert v.success and v.sorted_count == len(scene.cubes) and v.misplaced == 0, v.message
    stray = list(where)
    stray[0] = (0.45, 0.0, 0.02)
    v = judge(scene, _final(scene, stray), reach)
    assert not v.success and scene.cubes[0].name in v.unsorted_reachable
    # the same cube out of reach: not counted against the run
    v = judge(scene, _final(scene, stray), {**reach, scene.cubes[0].name: False})
    assert v.success
    # fallen off the table
    lost = list(where)
    lost[1] = (0.5, 0.0, -0.5)
    assert judge(scene, _final(scene, lost), reach).lost == 1


def test_ids_split_over_boxes_or_sharing_needlessly_fail(repo_root):
    scene = load_scene(repo_root / "config/scenes/small.yaml")
    ids = sorted({c.marker_id for c in scene.cubes})
    reach = {c.name: True for c in scene.cubes}
    # every cube in the first box: two ids share it although there are two boxes
    where = [_in_box(scene, scene.boxes[0], k) for k in range(len(scene.cubes))]
    v = judge(scene, _final(scene, where), reach)
    assert not v.success and "share" in v.message
    # one cube of an id in the other box
    box_of = {i: scene.boxes[k % 2] for k, i in enumerate(ids)}
    where = [_in_box(scene, box_of[c.marker_id], k) for k, c in enumerate(scene.cubes)]
    odd = next(k for k, c in enumerate(scene.cubes) if c.marker_id == ids[0])
    where[odd] = _in_box(scene, scene.boxes[1], 4)
    others = sum(1 for c in scene.cubes if c.marker_id == ids[0])
    v = judge(scene, _final(scene, where), reach)
    if others > 1:
        assert not v.success and v.misplaced == 1


def test_a_cube_on_the_wall_is_not_inside(repo_root):
    scene = load_scene(repo_root / "config/scenes/small.yaml")
    box = scene.boxes[0]
    reach = {c.name: False for c in scene.cubes}
    reach[scene.cubes[0].name] = True
    c, s = math.cos(box.yaw_rad), math.sin(box.yaw_rad)
    off = scene.box_inner_size_m[0] / 2  # centre over the wall
    where = ([(box.x_m + c * off, box.y_m + s * off, 0.07)]
             + [(0.45, 0.0, 0.02)] * (len(scene.cubes) - 1))
    v = judge(scene, _final(scene, where), reach)
    assert v.cubes[0].box is None and not v.success
