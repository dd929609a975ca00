# One 12-layer tower (layers 0..11, its top face 0.48 m above the table) 0.43 m from the base
# axis, two ids, two boxes beside it (none behind it), one of them 0.62 m out: the small system
# test of issue 11, item 3 (test/test_system_towers.py). The seed's carry height above the
# highest layer (the cube's centre at 0.53 m) is beyond what the arm reaches pointing down
# anywhere, and tilted it does not reach the far box that high.
# Schema: shared/spec.md, "Scene files". Everything in base_link: metres, radians.
name: tower12_one
dictionary: DICT_4X4_50
cube: {size: 0.04, marker_size: 0.03}
box: {inner_size: [0.14, 0.14], wall_height: 0.05, marker_size: 0.05}
box_marker_ids: [0, 1, 2, 3]
boxes:
  - {marker_id: 0, x: 0.45, y: -0.42, yaw: -0.75}
  - {marker_id: 1, x: 0.33, y: 0.33, yaw: 1.5708}
cubes:
  - {marker_id: 10, x: 0.42, y: 0.08, yaw: 0.384, layer: 0}
  - {marker_id: 10, x: 0.42, y: 0.08, yaw: 0.390, layer: 1}
  - {marker_id: 10, x: 0.42, y: 0.08, yaw: 0.338, layer: 2}
  - {marker_id: 10, x: 0.42, y: 0.08, yaw: 0.341, layer: 3}
  - {marker_id: 11, x: 0.42, y: 0.08, yaw: 0.316, layer: 4}
  - {marker_id: 11, x: 0.42, y: 0.08, yaw: 0.313, layer: 5}
  - {marker_id: 10, x: 0.42, y: 0.08, yaw: 0.377, layer: 6}
  - {marker_id: 10, x: 0.42, y: 0.08, yaw: 0.329, layer: 7}
  - {marker_id: 10, x: 0.42, y: 0.08, yaw: 0.318, layer: 8}
  - {marker_id: 11, x: 0.42, y: 0.08, yaw: 0.330, layer: 9}
  - {marker_id: 10, x: 0.42, y: 0.08, yaw: 0.326, layer: 10}
  - {marker_id: 10, x: 0.42, y: 0.08, yaw: 0.360, layer: 11}
