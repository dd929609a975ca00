# One cube to move: where it is, how to grasp it, where it goes.
int32 cube_marker_id
int32 layer                         # the cube's layer (0 = on the table)
geometry_msgs/Pose cube_pose        # cube centre and orientation (yaw of its top marker's x axis), base_link, m
string grasp_axis                   # "x" or "y": the marker axis along which the fingers close
float64 finger_yaw_rad              # rad, about base z: the direction along which the fingers close
int32 box_marker_id                 # the box the cube goes into
int32 slot_index                    # slot in the box's grid, -1 when slots are not used
geometry_msgs/Point place_position  # cube centre after placing, base_link, m
float64 place_finger_yaw_rad        # rad, about base z: finger direction when placing
float64 transfer_height_m           # m, z of the carried cube's centre during the xy transfer
