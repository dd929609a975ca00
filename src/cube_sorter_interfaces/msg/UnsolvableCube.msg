# A cube the planner cannot pick now, and why.
int32 cube_marker_id
geometry_msgs/Point position        # cube centre, base_link, metres
int32 layer
float64 yaw_rad                     # rad, about base z: yaw of its top marker's x axis (its faces)
bool is_virtual                     # true: a cube assumed hidden under an unsolvable cube (seed IV.A)
string reason                       # e.g. "neighbours on both axes", "out of reach"
