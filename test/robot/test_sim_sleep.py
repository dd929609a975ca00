"""The simulation lets cubes at rest sleep (MuJoCo's sleeping, mujoco_backend.MujocoSim): they cost
nothing while nothing touches them, and the arm still picks, carries and places them by contact and
friction. Real physics throughout (MujocoSim stepped here, no ROS).
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from cube_sorter_robot.motion import BoxObstacle, MotionPlanner, Obstacles, PickRequest
from cube_sorter_robot.mujoco_backend import MujocoSim
from cube_sorter_robot.scene import load_scene
from cube_sorter_robot.trajectory import JointLimits

ROOT = Path(__file__).resolve().parents[2]
SMALL = ROOT / "config" / "scenes" / "small.yaml"   # a stack of 3 at (0.45, -0.05), two cubes apart


def _settle(sim: MujocoSim, seconds: float) -> None:
    sim.step(int(round(seconds / sim.timestep_s)))


def _cube_trees_awake(sim: MujocoSim) -> int:
    trees = {int(sim.model.body_treeid[body]) for _, body in sim.cube_bodies}
    return sum(int(sim.data.tree_awake[t]) for t in trees)


@pytest.fixture()
def scene():
    return load_scene(SMALL)


def test_cubes_at_rest_sleep_and_the_arm_stays_awake(scene):
    sim = MujocoSim(scene)
    assert _cube_trees_awake(sim) == len(scene.cubes)       # everything starts awake
    _settle(sim, 1.0)
    assert _cube_trees_awake(sim) == 0
    arm_tree = int(sim.model.body_treeid[sim.model.body("link_1").id])
    assert sim.data.tree_awake[arm_tree]
    awake = MujocoSim(scene, sleep=False)
    _settle(awake, 1.0)
    assert _cube_trees_awake(awake) == len(scene.cubes)


def test_the_top_of_a_sleeping_stack_is_picked_carried_and_placed(scene):
    sim = MujocoSim(scene)
    _settle(sim, 1.0)
    assert _cube_trees_awake(sim) == 0
    poses = {p.name: np.array(p.position_m) for p in sim.cube_poses()}
    top = max(poses, key=lambda n: poses[n][2])
    below = [n for n in poses if n != top and np.linalg.norm((poses[n] - poses[top])[:2]) < 0.01]
    assert len(below) == 2                                   # the stack of three
    size = scene.cube_size_m
    box = scene.boxes[0]
    boxes = tuple(BoxObstacle((b.x_m, b.y_m), b.yaw_rad) for b in scene.boxes)
    centers = np.array(list(poses.values()))
    obstacles = Obstacles(centers, np.full(len(centers), 0.3), size, boxes)
    floor_z = float(scene.box_wall_thickness_m) + 0.5 * size   # resting on the box floor
    request = PickRequest(tuple(poses[top]), 0.3, (box.x_m, box.y_m, floor_z), box.yaw_rad,
                          transfer_center_z_m=float(poses[top][2]) + size)
    planner = MotionPlanner()
    segments = planner.plan_pick_and_place(request, sim.index.arm_q(sim.data), obstacles)
    carried_awake = []
    sim.play(segments, JointLimits.a465(),
             watch=lambda seg: carried_awake.append(_cube_trees_awake(sim)) if seg.label == "transfer" else None)
    _settle(sim, 1.0)
    after = {p.name: np.array(p.position_m) for p in sim.cube_poses()}
    assert carried_awake and min(carried_awake) >= 1         # woken by the fingers, carried awake
    assert math.hypot(after[top][0] - box.x_m, after[top][1] - box.y_m) < 0.01
    assert after[top][2] == pytest.approx(floor_z, abs=0.003)   # down on the box floor
    for n in below:                                           # the rest of the stack stayed put
        assert np.linalg.norm(after[n] - poses[n]) < 0.002, n
    _settle(sim, 1.0)
    assert _cube_trees_awake(sim) == 0                        # and everything sleeps again


def test_a_restored_world_is_awake_and_where_the_checkpoint_says(scene):
    sim = MujocoSim(scene)
    _settle(sim, 1.0)
    assert _cube_trees_awake(sim) == 0
    doc = sim.checkpoint()
    name, body = sim.cube_bodies[3][0].name, sim.cube_bodies[3][1]   # a lone cube on the table
    adr = int(sim.model.jnt_qposadr[sim.model.body_jntadr[body]])
    doc["qpos"][adr] += 0.05                                  # the checkpoint has it 5 cm further in x
    was = np.array(sim.data.xpos[body])
    sim.restore(doc)
    assert _cube_trees_awake(sim) == len(scene.cubes)
    now = {p.name: np.array(p.position_m) for p in sim.cube_poses()}
    assert now[name][0] == pytest.approx(was[0] + 0.05, abs=1e-6)
    _settle(sim, 0.5)
    assert sim.cube_poses()[3].position_m[0] == pytest.approx(was[0] + 0.05, abs=1e-3)
