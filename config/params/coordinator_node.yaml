# coordinator_node (cube_sorter_planner): photo, plan, pick and place until every cube is sorted.
# The values scripts/sort_cubes.sh runs it with:
#   ros2 run cube_sorter_planner coordinator_node --ros-args \
#       --params-file config/params/coordinator_node.yaml
# Set per run, not here: cell_file (the cell's sizes, no positions: sort_cubes.sh writes the run's
# into the report directory; default config/cell.yaml), report_dir (run_report.json, images,
# timeline), run_name ('' = the cell's name) and use_sim_time:=true. The boxes it avoids are the
# ones the photos show.
coordinator_node:
  ros__parameters:
    speed_scale: 0.95            # fraction (0.05..1) of the A465 velocity and acceleration limits planned with
    photo_timeout_s: 30.0        # wall seconds to wait for a photo's pick list [s]
    move_timeout_s: 60.0         # seconds (node clock) a move may take beyond its planned duration [s]
    exit_when_done: true         # end the process after DONE (exit 0) or ERROR (exit 2), report written
    max_photos: 200              # stop (DONE with a warning) after this many photos (1..100000)
    robot_silence_s: 1.5         # wall seconds without robot/status before robot_node counts as gone [s] (0: never)
    recover_timeout_s: 60.0      # wall seconds to wait in ERROR for the robot to come back (robot/reset after
                                 # an e-stop, a restarted robot_node), then soft home and a fresh photo [s]
    max_photo_retakes: 3         # a photo the planner refused, or one that shows nothing, is taken again
    join_moves: true             # a job's consecutive moves (approach and descent; lift, transfer, lower) go
                                 # to robot_node as one trajectory: the arm stops between them, but waits for no command
    plan_ahead: true             # the order's next pick is planned in a thread while the last one runs (used
                                 # when nothing it depends on changed: the same photo, start and request)
    release_dwell_s: 0.1         # the retreat waits this long [s, node clock] while the fingers open on a cube
                                 # put down, then rises (0: it waits for the gripper to settle first)
    photo_where_clear: true      # after a place: the photo where the arm stands, or after a short turn of joint 1,
                                 # when from there it hides nothing the next plan needs (the arm, projected with
                                 # the cell's camera model); otherwise, and with false, at the photo pose
    blend_carry: true            # the lift, the transfer and the lower as one move that does not stop at their
                                 # corners (each rounded in joint space, collision-checked with the carried cube;
                                 # where that collides or is no faster, the three as planned)
