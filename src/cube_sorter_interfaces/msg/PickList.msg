# The planner's answer to one photo: picks in execution order.
std_msgs/Header header              # stamp: of the markers it was planned from; frame_id: base_link
int32 working_layer                 # the layer the picks come from (0 = on the table), -1 = nothing graspable
float64 transfer_height_m           # m, the highest transfer height (carried cube centre z) of the picks
Pick[] picks                        # in order: first pick first
UnsolvableCube[] unsolvable         # cubes of the working layer (real or virtual) not graspable now
BoxAssignment[] assignment          # the id-to-box assignment so far (stable across photos)
int32[] sorted_cube_ids             # marker ids of cubes already lying in their box (one entry per cube)
int32[] full_boxes                  # boxes with no free slot left
string message                      # empty, a warning about this plan, or why the photo was refused
bool refused                        # true: the planner refused the photo's markers (message says why): no picks
