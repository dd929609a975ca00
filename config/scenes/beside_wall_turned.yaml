# A cube 7 mm outside a box wall, turned 44 deg to it (a corner toward the wall): across either
# axis of its faces, at every opening and tilt, one finger's outer corner comes within the wall.
# The pads closing 9 mm off the middle of the faces move that corner along the wall and clear
# of it (issue 11, item 2: every grasp tried). A second cube stands in the open.
name: beside_wall_turned
dictionary: DICT_4X4_50
cube: {size: 0.04, marker_size: 0.03}
box: {inner_size: [0.14, 0.14], wall_height: 0.05, wall_thickness: 0.005, marker_size: 0.05}
box_marker_ids: [0, 1, 2, 3]
boxes:
  - {marker_id: 0, x: 0.45, y: 0.15, yaw: 1.893}
  - {marker_id: 1, x: 0.40, y: -0.30, yaw: -1.893}
cubes:
  - {marker_id: 11, x: 0.3454, y: 0.1151, yaw: 2.661}    # 7 mm outside box 0's local +y wall, turned 44 deg
  - {marker_id: 10, x: 0.40, y: 0.38, yaw: 0.4}
