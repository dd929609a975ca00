# One ArUco marker seen by the camera, with its pose in the frame of the enclosing
# MarkerArray's header (base_link).

uint8 KIND_CUBE = 0
uint8 KIND_BOX = 1
uint8 KIND_REFUSED_CUBE = 2     # a cube marker seen but refused (tilted: not resting flat): nothing
                                # to pick, but something stands there; pose.position is its marker
                                # centre (solvePnP alone, roughly), orientation identity, layer -1

int32 marker_id                 # ArUco id in the scene's dictionary
uint8 kind                      # KIND_CUBE, KIND_BOX (box ids are known in advance) or KIND_REFUSED_CUBE
geometry_msgs/Pose pose         # base_link, metres; for a cube: the cube's centre, orientation
                                # of the cube whose x axis is the marker's x axis (rotation about
                                # base z only for cubes resting flat); for a box: the marker centre
int32 layer                     # cubes: 0 = on the table, k = bottom face at k * cube size; -1 for boxes
float32[8] image_corners        # pixels, (u0, v0, u1, v1, u2, v2, u3, v3) in OpenCV ArUco corner order
                                # (top-left, top-right, bottom-right, bottom-left of the marker)
float32 reprojection_error_px   # RMS reprojection error of the estimated pose, pixels
uint32 views                    # number of frames averaged into this estimate (1 = a single frame)
