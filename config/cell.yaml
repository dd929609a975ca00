# The cell: what the nodes know of the cell before they look (schema: README, "The cell file").
# No cube or box position: those are only ever seen. This one matches the simulated cell of
# config/scenes/default.yaml (its cell part: scripts/make_cell.py --scene ...). Metres.
name: default
dictionary: DICT_4X4_50                       # cv2.aruco predefined dictionary of every marker
cube: {size: 0.04, marker_size: 0.03}         # cube edge; black square of its marker (every face)
box: {inner_size: [0.14, 0.14], wall_height: 0.05, wall_thickness: 0.005, marker_size: 0.05}
                                              # marker on a tab outside the box's -x wall, tab
                                              # side = marker_size * 1.4
box_marker_ids: [0, 1, 2, 3]                  # ids that mark boxes (never a cube's)
camera_info_file: camera_info/sim_default.yaml   # intrinsics (relative: to this file's folder)
hand_eye_file: hand_eye/sim_default.yaml         # T_base_camera (calibrate_hand_eye's output)
workspace: {radius: 0.8, azimuth_deg: [-60.0, 60.0]}   # cubes and boxes stand within this sector
gripper: {stroke: 0.08}                       # full opening of the fingers
