# twin_world_node (cube_sorter_robot): the digital twin's world, the MARS emulator driving MuJoCo.
# The values scripts/sort_cubes.sh --twin runs it with:
#   ros2 run cube_sorter_robot twin_world_node --ros-args --params-file config/params/twin_world_node.yaml
# Set per run, not here: scene_file and tty_link (sort_cubes.sh: <report>/mars_tty, robot_node's tty_dev).
twin_world_node:
  ros__parameters:
    time_scale: 4.0              # sim (= emulated) seconds per wall second while the unit is busy
                                 # (homing, moves, gripper); at most what physics keeps up with
    idle_time_scale: 1.0         # sim seconds per wall second while nothing moves (1 = real time,
                                 # so waiting for perception costs sim time, as on the real cell)
    publish_rate_hz: 25.0        # /clock and sim/world_state rate [Hz], 1..500
    viewer: false                # open the MuJoCo viewer window (needs a display)
