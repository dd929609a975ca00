# Command for the two-finger gripper.
float64 opening_m                   # m, distance between the finger pads to reach (0 = closed)
float64 max_force_n                 # N, grip force limit; 0 = the backend's default
