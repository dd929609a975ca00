# robot_node (cube_sorter_robot): drives the arm, simulated (MuJoCo) or real (CRS97).
# The values scripts/sort_cubes.sh runs it with:
#   ros2 run cube_sorter_robot robot_node --ros-args --params-file config/params/robot_node.yaml
# Set per run, not here: scene_file (-p scene_file:=config/scenes/<scene>.yaml), checkpoint_file
# (the world's state at each rest, resumed from by a restarted robot_node; sort_cubes.sh gives
# <report>/sim_checkpoint.json); sort_cubes.sh
# --realtime adds -p real_time_factor:=1.0 and --viewer -p viewer:=true. A -p after
# --params-file wins over the file.
robot_node:
  ros__parameters:
    backend: mujoco              # mujoco (the simulated cell) | crs97 (the real arm, ctu_crs)
    real_time_factor: 0.0        # mujoco: simulated seconds per wall second; 0 = as fast as possible
    idle_real_time_factor: 1.0   # mujoco, with real_time_factor 0: pace while nothing moves
                                 # (1 = real time, so waiting for perception costs sim time)
    publish_rate_hz: 25.0        # joint_states, sim/world_state and /clock rate [Hz], 1..500
    status_rate_hz: 5.0          # robot/status heartbeat rate [Hz], 0.1..100
    speed_scale: 1.0             # fraction (0.01..1) of the A465 velocity and acceleration limits
                                 # a trajectory may use
    viewer: false                # mujoco: open the MuJoCo viewer window (needs a display)
    tty_dev: /dev/ttyUSB0        # crs97: serial device of the MARS control unit (a path)
    home_on_start: true          # crs97: hard home and soft home when the node starts
    crs97_time_scale: 1.0        # crs97: how many times faster than real the controller runs
                                 # (1 for the real arm; the MARS emulator's --time-scale in tests)
