# camera_node (cube_sorter_vision): publishes camera frames and the camera's intrinsics.
# The values scripts/sort_cubes.sh runs it with (the simulated camera, one frame per trigger):
#   ros2 run cube_sorter_vision camera_node --ros-args --params-file config/params/camera_node.yaml
# Set per run, not here: scene_file (the scene YAML the robot node simulates: the sim backend
# renders it; the only other node that reads a scene), camera_info_file
# (the run's calibration, written by scripts/write_sim_ground_truth.py), truth_log (a file in the
# report directory) and use_sim_time:=true (the robot node publishes /clock).
camera_node:
  ros__parameters:
    backend: sim                 # frame source: files | device | basler | sim (MuJoCo render)
    rate_hz: 0.0                 # frames per second [Hz], 0..60; 0 = only when camera/trigger is called
    encoding: mono8              # image encoding: bgr8 | mono8
    reliable: true               # publish RELIABLE instead of best effort (a full frame is ~7 MB;
                                 # on best effort, under load, frames get lost)
    frame_id: camera_optical_frame  # frame_id of the images (REP 103 optical frame)
    files: ""                    # files backend: a folder of images or a glob ("" = none)
    loop: true                   # files backend: start over after the last image
    device: "0"                  # device backend: cv2.VideoCapture index (a string) or URL
    basler_name: ""              # basler backend: the camera's user-defined name ("" = use basler_ip)
    basler_ip: ""                # basler backend: the camera's IP address ("" = use basler_name)
    exposure_us: 0.0             # basler backend: exposure time [us]; 0 = auto
    gain: 0.0                    # basler backend: gain; 0 = auto
