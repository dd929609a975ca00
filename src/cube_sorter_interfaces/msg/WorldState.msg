# Ground truth of the simulated world (mujoco backend only).
std_msgs/Header header              # stamp: sim time; frame_id: base_link
string[] joint_names
float64[] joint_positions           # rad, same order as joint_names
geometry_msgs/Pose flange_pose      # the flange frame (ctu_crs CRS97.fk), base_link
float64 gripper_opening_m           # m
CubeState[] cubes
BoxState[] boxes
