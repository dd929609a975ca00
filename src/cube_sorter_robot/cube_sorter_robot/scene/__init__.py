"""Scene description: cubes, boxes and the cage camera, loaded from YAML and validated. No ROS.

A scene file (``config/scenes/*.yaml``, schema in ``shared/spec.md``, "Scene files") lists
what lies on the table in front of the arm. This package turns one into frozen dataclasses,
refuses a scene that cannot exist with a :class:`SceneError` naming the entry, writes scenes
back, and generates random valid scenes. Its modules, one idea each:

    model        the workspace constants, SceneError, CubeSpec, BoxSpec, CameraSpec, Scene,
                 defaults (scene_template)
    geometry     marker poses of boxes and cubes, footprints and their overlap tests
    visibility   whether the camera sees a box marker (image, view angle, occlusion)
    validation   validate_scene and the cv2.aruco dictionary sizes
    yaml_io      scene_from_dict / scene_to_dict, scene_to_yaml, load_scene, save_scene
    summary      describe_scene, cube_nominally_reachable
    generator    random_scene (with options for stress scenes), stress_scene

Import from the package (``from cube_sorter_robot.scene import load_scene``); every name
below is re-exported here.

Frames and units
    Everything is in ``base_link``: metres and radians, x forward, y left, z up, the table
    top at z = 0. A yaw is a rotation about +z, counter-clockwise seen from above. The
    dataclass fields carry their unit (``x_m``, ``yaw_rad``, ``cube_size_m``,
    ``cube_mass_kg``); the scene file's keys do not (``x``, ``yaw``, ``cube.size``).

Cubes
    ``x_m, y_m`` is the centre of the cube's footprint; layer k puts its bottom face at
    ``k * cube_size_m`` (layer 0 stands on the table). The same marker is on all six faces.
    Marker orientation (the ground truth vision must recover): on the top face the marker's
    x axis is the cube's local x, ``(cos yaw_rad, sin yaw_rad, 0)``, its y axis the cube's local y,
    its z axis +z; this is OpenCV's marker frame (x right, y up in the marker image, z out of
    the face). See :func:`cube_top_marker_pose`.

Boxes
    ``x_m, y_m`` is the centre of the box floor, on the table. The floor is
    ``box_inner_size_m`` (local x, local y) inside walls of ``box_wall_thickness_m`` and
    ``box_wall_height_m``; the
    outer footprint is ``inner + 2 * thickness``.

Box marker placement
    A box carries its marker on a flat square **tab** lying on the table outside the box,
    flush against the outer face of its local **-x** wall, centred on that wall. The tab is
    ``BOX_TAB_THICKNESS_M`` thick and ``box_tab_size_m = box_marker_size_m * (1 + 2 *
    BOX_TAB_BORDER_RATIO)`` wide; the marker (the black square, ``box_marker_size_m``) is
    printed face up in its middle with a white border around it. Cubes put into the box can
    never cover it, and the box's own walls only hide it from a camera on the far side of
    the box: point the tab towards the camera (the generator sets ``yaw_rad`` so the local -x
    axis points at the camera's foot point), and :func:`validate_scene` refuses a scene
    where a wall, another box or a cube hides a box marker from the camera. The marker frame
    is the box frame moved to the marker centre: x = box local x, y = box local y, z up
    (:func:`box_marker_pose`). Footprint checks treat the tab as part of the box.

Camera
    Fixed on the cage; ``position_m``, ``look_at_m`` and the vertical field of view are the
    ground truth calibration must recover. :meth:`CameraSpec.R_base_optical` defines the
    orientation of ``camera_optical_frame`` (z forward, x right, y down): the image "up"
    is world +z projected onto the image plane, or base +x when the camera looks straight
    down or up. Intrinsics follow the pinhole model of a MuJoCo camera with that fovy and
    square pixels (:meth:`CameraSpec.camera_matrix`). The default camera hangs 1.35 m
    above the table in front of the arm, looking slightly back and down at the workspace,
    and sees the whole workspace sector.

Validation (what :func:`validate_scene` refuses)
    Wrong dimensions (marker not smaller than its face, a box that cannot hold a cube),
    an unknown dictionary, marker ids outside the dictionary, box id rules, cube ids among
    the box ids, anything outside the table (``TABLE_X_RANGE_M``, ``TABLE_Y_RANGE_M``),
    outside the workspace sector (radius ``SECTOR_RADIUS_M``, azimuth
    +-``SECTOR_HALF_ANGLE_DEG``) or inside the robot's base (``BASE_KEEPOUT_RADIUS_M``),
    cubes overlapping in one layer (separating-axis test on the rotated square footprints;
    touching is allowed up to ``GEOMETRY_TOLERANCE_M``), a stacked cube whose centre is not
    at least ``SUPPORT_MARGIN_M`` inside the footprint of a cube one layer below, cubes
    (of any layer) overlapping a box or its tab, boxes overlapping each other, and a box
    marker the camera cannot see. A cube out of the robot's reach but inside the sector is
    allowed: the system reports and skips it.
"""

from .generator import (DENSE_MAX_LAYERS, DENSE_PATCH_COLUMNS, DENSE_PITCH_M, NEAR_WALL_GAP_M,
                        ODD_BOX_YAW_DEG, RANDOM_BOX_CLEARANCE_M, RANDOM_BOX_RADIUS_M,
                        RANDOM_CUBE_RADIUS_M, RANDOM_FIRST_CUBE_ID, RANDOM_MAX_AZIMUTH_DEG,
                        RANDOM_STACK_JITTER_M, RANDOM_STACK_YAW_JITTER_RAD,
                        RANDOM_TALL_CUBE_MAX_RADIUS_M, STRESS_BOX_LOAD, random_scene,
                        stress_arguments, stress_scene, wall_gap_m)
from .geometry import (Footprint, _point_inside, _rects_overlap, box_footprints,
                       box_from_marker_pose, box_marker_pose, cube_footprint, cube_top_marker_pose)
from .model import (BASE_KEEPOUT_RADIUS_M, BOX_TAB_BORDER_RATIO, BOX_TAB_THICKNESS_M,
                    DEFAULT_BOX_WALL_THICKNESS_M, DEFAULT_CAMERA, GEOMETRY_TOLERANCE_M,
                    NOMINAL_REACH_M, NOMINAL_TALL_REACH_M, REFERENCE_CUBE_MASS_KG,
                    REFERENCE_CUBE_SIZE_M, SECTOR_HALF_ANGLE_DEG, SECTOR_RADIUS_M,
                    SUPPORT_MARGIN_M, TABLE_X_RANGE_M, TABLE_Y_RANGE_M, TALL_LAYER, BoxSizes, BoxSpec,
                    CameraSpec, CubeSpec, Scene, SceneError, default_cube_mass, default_cube_name,
                    scene_template)
from .summary import cube_nominally_reachable, describe_scene
from .validation import aruco_dictionary_size, available_dictionaries, validate_scene
from .yaml_io import load_scene, save_scene, scene_from_dict, scene_to_dict, scene_to_yaml

__all__ = [
    # model
    "TABLE_X_RANGE_M", "TABLE_Y_RANGE_M", "SECTOR_RADIUS_M", "SECTOR_HALF_ANGLE_DEG",
    "BASE_KEEPOUT_RADIUS_M", "GEOMETRY_TOLERANCE_M", "SUPPORT_MARGIN_M", "NOMINAL_REACH_M",
    "NOMINAL_TALL_REACH_M", "TALL_LAYER", "BOX_TAB_THICKNESS_M", "BOX_TAB_BORDER_RATIO",
    "REFERENCE_CUBE_SIZE_M", "REFERENCE_CUBE_MASS_KG", "DEFAULT_BOX_WALL_THICKNESS_M",
    "SceneError", "CubeSpec", "BoxSpec", "BoxSizes", "CameraSpec", "DEFAULT_CAMERA", "Scene",
    "default_cube_mass", "default_cube_name", "scene_template",
    # geometry
    "box_marker_pose", "box_from_marker_pose", "cube_top_marker_pose", "Footprint",
    "cube_footprint", "box_footprints",
    # validation
    "aruco_dictionary_size", "available_dictionaries", "validate_scene",
    # yaml_io
    "scene_from_dict", "scene_to_dict", "scene_to_yaml", "load_scene", "save_scene",
    # summary
    "cube_nominally_reachable", "describe_scene",
    # generator
    "RANDOM_CUBE_RADIUS_M", "RANDOM_TALL_CUBE_MAX_RADIUS_M", "RANDOM_BOX_RADIUS_M",
    "RANDOM_MAX_AZIMUTH_DEG", "RANDOM_BOX_CLEARANCE_M", "RANDOM_STACK_JITTER_M",
    "RANDOM_STACK_YAW_JITTER_RAD", "RANDOM_FIRST_CUBE_ID", "random_scene",
    "NEAR_WALL_GAP_M", "DENSE_PITCH_M", "DENSE_PATCH_COLUMNS", "DENSE_MAX_LAYERS",
    "ODD_BOX_YAW_DEG", "STRESS_BOX_LOAD", "wall_gap_m", "stress_arguments", "stress_scene",
    # private, for test/robot/test_scene.py (scene_module._point_inside, ...)
    "_point_inside", "_rects_overlap",
]
