# A 2x2 block of 2-high stacks (issue 11, "dense patches"), turned -0.5 rad, centres 52 mm apart
# along the block's x and 47 mm along its y (gaps of 12 and 7 mm: no finger fits between them), the
# tops up to 1.5 mm off their bottoms; and one free cube. Each top has two adjacent free faces (an
# outer corner): no grasp fits any and no push of a top alone opens room. A column push does
# (cube_sorter_robot.motion.push, "Columns"): a corner column, its bottom pushed low with the top
# riding, pushes the column of the other row on, out of its row, until a grasp fits that one's top.
name: stack_block
dictionary: DICT_4X4_50
cube: {size: 0.04, marker_size: 0.03}
box: {inner_size: [0.14, 0.14], wall_height: 0.05, marker_size: 0.05}
box_marker_ids: [0, 1, 2, 3]
boxes:
  - {marker_id: 0, x: 0.36, y: -0.30, yaw: -1.3}
  - {marker_id: 1, x: 0.34, y: 0.32, yaw: 1.7}
cubes:
  - {marker_id: 10, x: 0.4259, y: 0.0118, yaw: -0.500}
  - {marker_id: 11, x: 0.4271, y: 0.0110, yaw: -0.488, layer: 1}
  - {marker_id: 12, x: 0.4484, y: 0.0531, yaw: -0.510}
  - {marker_id: 10, x: 0.4474, y: 0.0537, yaw: -0.508, layer: 1}
  - {marker_id: 11, x: 0.4716, y: -0.0131, yaw: -0.490}
  - {marker_id: 12, x: 0.4721, y: -0.0120, yaw: -0.494, layer: 1}
  - {marker_id: 10, x: 0.4941, y: 0.0282, yaw: -0.500}
  - {marker_id: 11, x: 0.4932, y: 0.0270, yaw: -0.511, layer: 1}
  - {marker_id: 12, x: 0.52, y: -0.14, yaw: 0.2}
