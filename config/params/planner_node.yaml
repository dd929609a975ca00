# planner_node (cube_sorter_planner): turns each photo's markers into a pick list.
# The values scripts/sort_cubes.sh runs it with (the seed's rules plus the improvements below):
#   ros2 run cube_sorter_planner planner_node --ros-args --params-file config/params/planner_node.yaml
# Set per run, not here: cell_file (cube size, box ids and sizes, no positions; default
# config/cell.yaml) and use_sim_time:=true.
planner_node:
  ros__parameters:
    sorted_distance_m: 0.1       # a cube closer (in xy) than this to its box counts as sorted [m]
    neighbour_distance_m: 0.07   # cubes closer than this are neighbours for the grasp rule [m]
    dot_threshold: 0.7           # |u . x_marker| above this: the neighbour lies along the marker's x (0..1)
    transfer_clearance_m: 0.03   # gap under a carried cube during the transfer [m]
    allow_box_sharing: true      # several cube kinds may share a box when there are more kinds than boxes
    order_unsorted_only: false   # order by the row sums of the unsorted cubes only
    order_metric: row_sum        # row_sum (the seed's) | nearest_to_robot
    use_slots: true              # cubes go side by side on a grid of slots in a box, not onto a pile
    slot_layers: 3               # with use_slots: levels of slots stacked in a box (1..3); 3: a box
                                 # holds 3 x 9 cubes, each level standing on the one below, a level
                                 # used only once the one below is full (two ids sharing a box can
                                 # need 17 places of 18: stress seed 4100)
    relax_when_stuck: true       # when every remaining cube has neighbours on both axes, plan them
                                 # anyway (the motion planner's finger check decides; the seed stopped)
    collision_aware_transfer: true   # carry a cube just above what stands in the way on its path (cubes,
                                 # box walls, the cubes put into a box before it) instead of above the
                                 # highest layer of the first photo (the seed's rule; false): 10-layer
                                 # scenes 11.2-11.4 -> 14.0-14.6 cubes per simulated minute
    per_stack: true              # plan the top cube of every stack (highest layer first, the seed's order
                                 # in each layer), not only the highest layer's: one cube that cannot be
                                 # taken up high does not keep every other stack waiting
