# A 9-cube tower right in front of box 0 (seen from the robot's base), its top cube of the id
# that goes into box 0: lowering it there would bring the forearm through the tower, so the
# coordinator parks it on the table first and sorts it once the tower is down.
name: tower_in_front
dictionary: DICT_4X4_50
cube: {size: 0.04, marker_size: 0.03}
box: {inner_size: [0.14, 0.14], wall_height: 0.05, marker_size: 0.05}
box_marker_ids: [0, 1, 2, 3]
boxes:
  - {marker_id: 0, x: 0.4635, y: -0.2667, yaw: -1.707}
  - {marker_id: 1, x: 0.33, y: 0.33, yaw: 1.5708}
cubes:
  - {marker_id: 11, x: 0.305, y: -0.213, yaw: 1.46, layer: 0}
  - {marker_id: 11, x: 0.305, y: -0.213, yaw: 1.46, layer: 1}
  - {marker_id: 11, x: 0.305, y: -0.213, yaw: 1.46, layer: 2}
  - {marker_id: 11, x: 0.305, y: -0.213, yaw: 1.46, layer: 3}
  - {marker_id: 11, x: 0.305, y: -0.213, yaw: 1.46, layer: 4}
  - {marker_id: 11, x: 0.305, y: -0.213, yaw: 1.46, layer: 5}
  - {marker_id: 11, x: 0.305, y: -0.213, yaw: 1.46, layer: 6}
  - {marker_id: 11, x: 0.305, y: -0.213, yaw: 1.46, layer: 7}
  - {marker_id: 10, x: 0.305, y: -0.213, yaw: 1.46, layer: 8}
