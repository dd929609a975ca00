"""When the coordinator pushes a cube instead of waiting for room around it (no rclpy).

A pick whose every motion has a finger or the palm hit another cube on the way down (the
neighbours stand too close on both face axes) is a cube no grasp fits *where it stands*: a
push (``cube_sorter_robot.motion.push.plan_push``) may make room. Other failures are not a
matter of room beside the cube (the arm's links over a tower, a box wall, out of reach, a
place that is blocked), and a push does not help them.
"""
from __future__ import annotations

import numpy as np

from cube_sorter_robot.motion import Obstacles, Unreachable
from cube_sorter_robot.motion.grasps import gripper_in_the_way
from cube_sorter_robot.motion.obstacles import without_cube

from .cube_ledger import MAX_PUSHES, CubeRecord

#: The phases of a pick in which a finger or the palm goes down beside the cube.
PICK_PHASES = ("approach", "descend", "grasp")


def lacks_finger_room(exc: Exception) -> bool:
    """The pick failed because a finger or the palm would hit another cube beside it."""
    return (isinstance(exc, Unreachable) and exc.blocked_by_cube and exc.phase in PICK_PHASES
            and gripper_in_the_way(exc))


def should_push(exc: Exception, rec: CubeRecord) -> bool:
    """Push this cube now: no finger fits beside it, and it was pushed fewer than MAX_PUSHES times."""
    return lacks_finger_room(exc) and rec.pushes < MAX_PUSHES


def without_cubes(obstacles: Obstacles, places_m, within_m: float) -> Obstacles:
    """The obstacles without any cube whose centre lies within ``within_m`` [m] of one of ``places_m``
    ((x, y, z) each): the photo's cubes less the ones taken away since it was taken."""
    for xyz in places_m:
        obstacles = without_cube(obstacles, np.asarray(xyz, dtype=float), within_m)
    return obstacles
