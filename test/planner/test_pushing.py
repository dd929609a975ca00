"""When the coordinator pushes (cube_sorter_planner.pushing): only for want of room beside the cube."""
from cube_sorter_planner.cube_ledger import MAX_PUSHES, CubeRecord
from cube_sorter_planner.pushing import lacks_finger_room, should_push
from cube_sorter_robot.motion import OBSTACLE_BOX, OBSTACLE_CUBE, Unreachable


def _exc(phase, part, kind):
    return Unreachable("x", phase, part, "the cube at (0.4, 0.0, 0.02)", kind)


def test_a_finger_or_the_palm_beside_the_cube_asks_for_a_push():
    assert lacks_finger_room(_exc("descend", "finger on TCP +x", OBSTACLE_CUBE))
    assert lacks_finger_room(_exc("descend", "palm", OBSTACLE_CUBE))


def test_other_failures_do_not():
    assert not lacks_finger_room(_exc("descend", "finger on TCP +x", OBSTACLE_BOX))     # a box wall
    assert not lacks_finger_room(_exc("transfer", "carried cube", OBSTACLE_CUBE))       # the way to the box
    assert not lacks_finger_room(_exc("lower", "finger on TCP -x", OBSTACLE_CUBE))      # the place
    assert not lacks_finger_room(_exc("descend", "forearm", OBSTACLE_CUBE))             # a tower under the arm
    assert not lacks_finger_room(ValueError("bad request"))


def test_pushes_per_cube_are_bounded():
    rec = CubeRecord(10, (0.4, 0.0))
    exc = _exc("descend", "finger on TCP +x", OBSTACLE_CUBE)
    assert should_push(exc, rec)
    rec.pushes = MAX_PUSHES
    assert not should_push(exc, rec)
