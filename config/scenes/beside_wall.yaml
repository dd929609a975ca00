# A cube 8 mm outside a box wall, square to it, near the wall's end; a second cube 12 mm from it
# along the wall, just past the box's corner. The fingers fit neither between the first cube and
# the wall nor between it and its neighbour: it is blocked (not ungraspable) until the neighbour
# has gone, then taken with the fingers closing along the wall (issue 11, item 2). The far cube
# comes first in the seed's order, then the one beside the wall, then its neighbour.
name: beside_wall
dictionary: DICT_4X4_50
cube: {size: 0.04, marker_size: 0.03}
box: {inner_size: [0.14, 0.14], wall_height: 0.05, wall_thickness: 0.005, marker_size: 0.05}
box_marker_ids: [0, 1, 2, 3]
boxes:
  - {marker_id: 0, x: 0.45, y: 0.15, yaw: 1.893}
  - {marker_id: 1, x: 0.40, y: -0.30, yaw: -1.893}
cubes:
  - {marker_id: 10, x: 0.3365, y: 0.1648, yaw: 1.893}    # 8 mm outside box 0's local +y wall
  - {marker_id: 11, x: 0.32, y: 0.2141, yaw: 1.893}      # 12 mm from it, past the box's corner
  - {marker_id: 10, x: 0.40, y: 0.38, yaw: 0.4}
