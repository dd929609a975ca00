# State of the robot node.
uint8 STATE_IDLE = 0
uint8 STATE_MOVING = 1
uint8 STATE_ERROR = 2
uint8 STATE_ESTOP = 3

std_msgs/Header header              # stamp: robot node clock (sim time under the mujoco backend)
uint8 state                         # one of STATE_*
string state_name                   # "idle", "moving", "error", "estop"
string backend                      # "mujoco" or "crs97"
string last_error                   # message of the last refused command or controller error, "" if none
string active_trajectory            # id of the running trajectory ("" when idle): the header stamp of the
                                    # JointTrajectory as "sec.nanosec", or its frame_id when that is set
string last_finished_trajectory     # id of the last trajectory that ran to its end
uint32 trajectories_finished        # count since start
uint32 trajectories_refused         # count since start
float64 gripper_opening_m           # m, measured distance between the finger pads
float64 gripper_target_m            # m, the last commanded opening
