# marker_detector_node (cube_sorter_vision): ArUco markers of camera/image_raw as poses in base_link.
# The values scripts/sort_cubes.sh runs it with:
#   ros2 run cube_sorter_vision marker_detector_node --ros-args \
#       --params-file config/params/marker_detector_node.yaml
# Set per run, not here: cell_file (dictionary, cube and marker sizes, box ids, the run's hand-eye
# file; sort_cubes.sh writes it into the report directory; default config/cell.yaml), hand_eye_file
# ('' = the cell's; a path to use another T_base_camera), frame_log (a file in the report directory)
# and use_sim_time:=true.
marker_detector_node:
  ros__parameters:
    max_layers: 16               # cubes are looked for in layers 0 .. max_layers - 1 (1..64)
    frames_to_average: 1         # frames of a static scene averaged into one vision/markers message (1..100)
    reliable_images: true        # subscribe camera/image_raw RELIABLE (needs camera_node reliable: true)
    publish_debug_image: true    # publish vision/debug_image (markers, axes, ids and layers drawn)
    debug_image_scale: 0.5       # debug image size relative to the camera frame (0.1..1)
