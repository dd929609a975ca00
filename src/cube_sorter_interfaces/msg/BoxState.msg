# Ground truth of one simulated box.
int32 marker_id
geometry_msgs/Pose pose             # centre of the box floor (top surface of the table), base_link, metres
float64[2] inner_size_m             # m, inner extent along the box's x and y axes
