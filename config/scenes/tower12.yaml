# Two 12-layer towers (layers 0..11, top faces 0.48 m above the table) at 0.40 and 0.47 m from
# the base axis, within the reach of tool-down picks (issue 11, item 3): the top cube's centre
# (0.46 m) is at the edge of what the arm reaches pointing down, the seed's carry height above
# the highest layer (0.53 m) is beyond it everywhere. Three ids, three boxes.
# Schema: shared/spec.md, "Scene files". Everything in base_link: metres, radians.
name: tower12
dictionary: DICT_4X4_50
cube: {size: 0.04, marker_size: 0.03}
box: {inner_size: [0.14, 0.14], wall_height: 0.05, marker_size: 0.05}
box_marker_ids: [0, 1, 2, 3]
boxes:
  - {marker_id: 0, x: 0.45, y: -0.33, yaw: -1.5708}
  - {marker_id: 1, x: 0.33, y: 0.33, yaw: 1.5708}
  - {marker_id: 2, x: 0.60, y: -0.10, yaw: 0.0}
cubes:
  - {marker_id: 11, x: 0.3849, y: -0.1098, yaw: 0.292, layer: 0}
  - {marker_id: 12, x: 0.3849, y: -0.1089, yaw: 0.219, layer: 1}
  - {marker_id: 11, x: 0.3849, y: -0.1097, yaw: 0.219, layer: 2}
  - {marker_id: 12, x: 0.3844, y: -0.1112, yaw: 0.281, layer: 3}
  - {marker_id: 11, x: 0.3854, y: -0.1097, yaw: 0.240, layer: 4}
  - {marker_id: 10, x: 0.3855, y: -0.1097, yaw: 0.216, layer: 5}
  - {marker_id: 10, x: 0.3860, y: -0.1113, yaw: 0.204, layer: 6}
  - {marker_id: 12, x: 0.3853, y: -0.1092, yaw: 0.233, layer: 7}
  - {marker_id: 11, x: 0.3860, y: -0.1099, yaw: 0.264, layer: 8}
  - {marker_id: 11, x: 0.3835, y: -0.1112, yaw: 0.265, layer: 9}
  - {marker_id: 12, x: 0.3865, y: -0.1085, yaw: 0.284, layer: 10}
  - {marker_id: 10, x: 0.3843, y: -0.1092, yaw: 0.251, layer: 11}
  - {marker_id: 11, x: 0.4487, y: 0.1358, yaw: -0.410, layer: 0}
  - {marker_id: 10, x: 0.4497, y: 0.1364, yaw: -0.365, layer: 1}
  - {marker_id: 11, x: 0.4491, y: 0.1363, yaw: -0.445, layer: 2}
  - {marker_id: 12, x: 0.4514, y: 0.1347, yaw: -0.443, layer: 3}
  - {marker_id: 11, x: 0.4491, y: 0.1355, yaw: -0.416, layer: 4}
  - {marker_id: 10, x: 0.4495, y: 0.1364, yaw: -0.374, layer: 5}
  - {marker_id: 11, x: 0.4489, y: 0.1356, yaw: -0.449, layer: 6}
  - {marker_id: 11, x: 0.4509, y: 0.1340, yaw: -0.394, layer: 7}
  - {marker_id: 11, x: 0.4500, y: 0.1365, yaw: -0.373, layer: 8}
  - {marker_id: 10, x: 0.4504, y: 0.1338, yaw: -0.408, layer: 9}
  - {marker_id: 12, x: 0.4485, y: 0.1361, yaw: -0.353, layer: 10}
  - {marker_id: 11, x: 0.4494, y: 0.1362, yaw: -0.429, layer: 11}
