"""The random scene generator's options for hard scenes and the stress profile (issue 11, item 6).

Every scene must be valid by validate_scene and have the property its option asks for, measured
here from the scene's cubes and boxes with geometry written in this file. Fast, no ROS.
"""
import math

import numpy as np
import pytest

from cube_sorter_robot.scene import (
    DENSE_MAX_LAYERS, ODD_BOX_YAW_DEG, STRESS_BOX_LOAD, SceneError, box_footprints,
    cube_footprint, cube_nominally_reachable, random_scene, stress_arguments, stress_scene,
    validate_scene)


def _segment_distance(p, a, b) -> float:
    t = min(max(float((p - a) @ (b - a)) / float((b - a) @ (b - a)), 0.0), 1.0)
    return float(np.linalg.norm(p - (a + t * (b - a))))


def _gap(first: np.ndarray, second: np.ndarray) -> float:
    """Distance between two disjoint convex polygons given by their corners."""
    return min(_segment_distance(p, poly[i], poly[(i + 1) % len(poly)])
               for points, poly in ((first, second), (second, first))
               for p in points for i in range(len(poly)))


def _inside(point, corners) -> bool:
    """Whether a point lies inside a convex polygon given counter-clockwise."""
    def cross(u, v):
        return u[0] * v[1] - u[1] * v[0]
    return all(cross(corners[(i + 1) % 4] - corners[i], point - corners[i]) > 0 for i in range(4))


def _wall_gaps_mm(scene, cube) -> list[float]:
    """Gaps from the cube's footprint to each box's walls rectangle, when the cube is outside it."""
    corners = cube_footprint(scene, cube).corners()
    gaps = []
    for box in scene.boxes:
        walls = box_footprints(scene, box)[0].corners()
        if not _inside(np.array([cube.x_m, cube.y_m]), walls):
            gaps.append(1000.0 * _gap(corners, walls))
    return gaps


def _check_common(scene, n_cubes):
    validate_scene(scene)
    assert len(scene.cubes) == n_cubes
    assert all(cube_nominally_reachable(scene, c) for c in scene.cubes)


@pytest.mark.parametrize("seed, near", [(1, 1), (2, 2), (3, 3)])
def test_near_walls_puts_that_many_stacks_5_to_15_mm_outside_a_box_wall(seed, near):
    scene = random_scene(18, seed, 3, near_walls=near)
    _check_common(scene, 18)
    beside = [c for c in scene.cubes if c.layer == 0
              and any(5.0 - 0.01 <= g <= 15.0 + 0.01 for g in _wall_gaps_mm(scene, c))]
    assert len(beside) >= near
    plain = random_scene(18, seed, 3)       # without the option every cube keeps 30 mm away
    assert all(g >= 29.9 for c in plain.cubes for g in _wall_gaps_mm(plain, c))


def _patches(scene) -> list[list]:
    """Groups (3 or more) of layer-0 cubes joined by neighbours 45..60 mm apart and turned alike."""
    feet = [c for c in scene.cubes if c.layer == 0]
    links = {i: set() for i in range(len(feet))}
    for i, a in enumerate(feet):
        for j, b in enumerate(feet[:i]):
            turn = (a.yaw_rad - b.yaw_rad) % (math.pi / 2)
            aligned = min(turn, math.pi / 2 - turn) < 0.07
            if aligned and 0.045 - 1e-4 <= math.hypot(a.x_m - b.x_m, a.y_m - b.y_m) <= 0.060 + 1e-4:
                links[i].add(j)
                links[j].add(i)
    seen, groups = set(), []
    for start in links:
        if start in seen:
            continue
        group, todo = [], [start]
        while todo:
            k = todo.pop()
            if k not in seen:
                seen.add(k)
                group.append(feet[k])
                todo.extend(links[k])
        if len(group) >= 3:
            groups.append(group)
    return groups


@pytest.mark.parametrize("seed, dense", [(4, 1), (5, 2)])
def test_dense_makes_patches_of_short_stacks_45_to_60_mm_apart(seed, dense):
    scene = random_scene(24, seed, 5, dense=dense)
    _check_common(scene, 24)
    good = 0
    for group in _patches(scene):
        heights = [sum(1 for c in scene.cubes if math.hypot(c.x_m - f.x_m, c.y_m - f.y_m) < 0.01)
                   for f in group]
        # neighbours leave gaps of a few mm up to 20 mm: too narrow for a finger
        gaps = [1000 * _gap(cube_footprint(scene, a).corners(), cube_footprint(scene, b).corners())
                for i, a in enumerate(group) for b in group[:i]
                if math.hypot(a.x_m - b.x_m, a.y_m - b.y_m) <= 0.0601]
        if max(heights) <= DENSE_MAX_LAYERS and min(gaps) >= 0.5 and max(gaps) <= 20.1:
            good += 1
    assert good >= dense


def test_max_layers_12_makes_a_12_layer_tower_within_tall_reach():
    scene = random_scene(20, 8, 12)
    _check_common(scene, 20)
    top = max(scene.cubes, key=lambda c: c.layer)
    assert top.layer == 11
    tower = [c for c in scene.cubes if math.hypot(c.x_m - top.x_m, c.y_m - top.y_m) < 0.01]
    assert sorted(c.layer for c in tower) == list(range(12))
    assert math.hypot(top.x_m, top.y_m) <= 0.50


def test_odd_box_yaws_turn_every_box_away_from_facing_the_camera():
    for seed in (6, 7):
        scene = random_scene(10, seed, 2, odd_box_yaws=True)
        _check_common(scene, 10)
        cam_x, cam_y = scene.camera.position_m[:2]
        for box in scene.boxes:
            facing = math.atan2(box.y_m - cam_y, box.x_m - cam_x)
            off = abs((box.yaw_rad - facing + math.pi) % (2 * math.pi) - math.pi)
            assert ODD_BOX_YAW_DEG[0] - 0.2 <= math.degrees(off) <= ODD_BOX_YAW_DEG[1] + 0.2


def test_all_options_together_are_valid_and_deterministic():
    args = dict(n_cubes=30, seed=3, max_layers=12, n_ids=6, near_walls=2, dense=1, odd_box_yaws=True)
    scene = random_scene(**args)
    _check_common(scene, 30)
    assert scene == random_scene(**args)
    assert scene != random_scene(**dict(args, seed=4))
    assert scene.name == "random_n30_s3_l12_w2_d1_y"


def test_options_that_need_more_cubes_than_given_are_refused():
    with pytest.raises(SceneError, match="too few for a 10-layer tower"):
        random_scene(12, 1, 10, dense=1)
    with pytest.raises(SceneError, match="near_walls must be"):
        random_scene(12, 1, 3, near_walls=-1)


def test_the_stress_profile_draws_wide_valid_scenes_deterministically():
    drawn = []
    for seed in range(1000, 1006):
        args = stress_arguments(seed)
        assert args == stress_arguments(seed)
        scene = stress_scene(seed)
        _check_common(scene, args["n_cubes"])
        assert scene.name == f"stress_s{seed}"
        assert 5 <= args["n_cubes"] <= 40 and 2 <= args["n_ids"] <= 6
        assert 1 <= args["max_layers"] <= 12 and 2 <= args["n_boxes"] <= 4
        assert max(c.layer for c in scene.cubes) == args["max_layers"] - 1
        assert len({c.marker_id for c in scene.cubes}) == args["n_ids"]
        # no box is asked for more than its slots hold: ids go to boxes in turn
        per_id = {}
        for c in scene.cubes:
            per_id[c.marker_id] = per_id.get(c.marker_id, 0) + 1
        loads = [0] * args["n_boxes"]
        for k, marker_id in enumerate(sorted(per_id)):
            loads[k % args["n_boxes"]] += per_id[marker_id]
        assert max(loads) <= STRESS_BOX_LOAD
        drawn.append(args)
    assert len({(a["n_cubes"], a["max_layers"]) for a in drawn}) == len(drawn)
    assert any(a["near_walls"] for a in drawn) and any(a["dense"] for a in drawn)
    assert any(a["odd_box_yaws"] for a in drawn) and any(a["max_layers"] > 6 for a in drawn)


def test_make_scene_takes_the_options_and_the_stress_seed(tmp_path):
    import subprocess
    import sys
    from pathlib import Path

    from cube_sorter_robot.scene import load_scene

    script = Path(__file__).resolve().parents[2] / "scripts" / "make_scene.py"
    out = tmp_path / "s.yaml"
    made = subprocess.run([sys.executable, str(script), "--random", "20", "--seed", "3",
                           "--max-layers", "12", "--near-walls", "--dense", "--odd-box-yaws",
                           "--out", str(out)], capture_output=True, text=True, timeout=120)
    assert made.returncode == 0, made.stderr
    assert load_scene(out) == random_scene(20, 3, 12, near_walls=2, dense=1, odd_box_yaws=True)
    made = subprocess.run([sys.executable, str(script), "--stress", "1003", "--out", str(out)],
                          capture_output=True, text=True, timeout=120)
    assert made.returncode == 0, made.stderr
    assert load_scene(out) == stress_scene(1003)
    refused = subprocess.run([sys.executable, str(script), "--stress", "1003", "--layers", "2"],
                             capture_output=True, text=True, timeout=120)
    assert refused.returncode == 2 and "does not go with --stress" in refused.stderr
