"""The cube sorting planner: the seed's algorithm (report sections III and IV) as a pure library.

No ROS here: detections in, a :class:`Plan` out, numpy for the arithmetic. A ROS node converts
messages to :class:`CubeDetection` / :class:`BoxDetection`, calls :func:`plan`, keeps the returned
``plan.state`` for the next photo and publishes the picks.

Units and frames
----------------
Metres and radians, everything in ``base_link`` (x forward, y left, z up, table top at z = 0).
A cube's ``position_m`` is the centre of the cube (not of its top marker); ``yaw_rad`` is the yaw
about base z of the x axis of its top marker (cubes rest flat, so that is their whole rotation).
A box's ``position_m`` is the centre of its floor; ``yaw_rad`` is the yaw of its x axis.

One call of :func:`plan` is one photo
-------------------------------------
1. **Validation.** Each raises ``ValueError`` naming the entry: a non-finite pose; a cube id
   among the box ids; a cube under the table (centre z below ``cube_size_m / 2 -
   under_table_tolerance_m``); two detections of one physical cube (centres closer than
   ``duplicate_distance_m``, half a cube by default, in 3D, or in xy within one layer); no boxes
   at the first photo; more cube kinds than boxes while ``allow_box_sharing`` is False.
2. **Boxes** (first photo only, i.e. ``state.boxes`` empty): every box detection becomes a box;
   its pose is kept in the state and box detections of later photos are ignored.
3. **Assignment.** Cube ids not yet assigned are taken in ascending id order; each goes to the
   box with the fewest kinds so far, ties to the lowest box marker id. So a box gets a second
   kind only once every box has one, and an assigned id never moves.
4. **Sorted cubes**: xy distance to the assigned box below ``sorted_distance_m`` (100 mm).
5. **Layers** from z: ``layer = round((z_centre - size / 2) / size)``, halves up, 0 on the table;
   a detection's own ``layer`` wins when given.
6. **Working layer.** From the highest layer down: a detected cube is *graspable* when it is
   not sorted, nothing of the layer above stands on it (no cube of that layer within half a cube
   in xy) and the neighbour rule (below) allows it. The first layer with a graspable cube is the
   working layer; the layers under it are left for later photos. Every layer passed on the way
   down leaves its unsorted cubes *unsolvable*; under each of them the next layer gets a
   **virtual cube** (seed IV.A) at the same xy, unless a detected cube is already there (that one
   is then unsolvable too, reason ``covered``). Virtual cubes are unsolvable themselves, propagate
   down the same way and take part in the neighbour rule of their layer. Sorted cubes (piles in
   the boxes) get no virtual cubes under them.
7. **Neighbour rule** (seed III.E). For cube i, every cube j of its layer (real or virtual) whose
   xy centre distance is below ``neighbour_distance_m`` (70 mm) is a neighbour. For each, u is the
   unit xy vector from i to j and ``|u . x_i| > dot_threshold`` (0.70) with x_i the unit marker x
   axis of i marks it "along" (1), else "across" (0). All along: the fingers close along the
   marker's y axis (they would hit the neighbours closing along x). All across: along the marker
   x axis. A mix: not graspable now. No neighbours: whichever of x and y needs the least wrist
   rotation from ``current_wrist_yaw_rad``, x on an exact tie. A parallel gripper is symmetric,
   so every finger yaw is reported as the representative within +-pi/2 of the current wrist yaw.
8. **Order** (seed III.E). The distance matrix D of the working layer (xy distances between all
   its cubes: sorted, unsorted and virtual) is summed over rows; cubes are taken from the largest
   sum down. Ties (sums equal to 1e-9 m) go to the lower marker id, then the lower detection
   index. Sorted and virtual cubes are skipped, graspable ones become picks, the rest unsolvable.
   The grasp rule is evaluated once on the photo, as in the seed: a cube freed by an earlier pick
   of the same plan waits for the next photo.
9. **Placement and transfer.** Each pick goes to the centre of its box (z: resting on the
   highest cube already inside the box, plus the cubes this plan put there before it). It is
   carried with its bottom face ``transfer_clearance_m`` above the top of the highest layer seen
   at the first photo (any cube, sorted or not).

Options in :class:`PlannerConfig` (all off by default; the seed's authors proposed them):

- ``order_unsorted_only``: D holds the unsorted and virtual cubes of the working layer only.
- ``order_metric = "nearest_to_robot"``: greedy; the next pick is the graspable cube nearest
  (xy) to where the robot is: ``robot_xy_m`` for the first, then the place position of the
  previous pick. Ties as above.
- ``use_slots``: each box holds a grid of slots (``box_inner_size_m``, ``slot_gap_m``, turned
  with the box yaw; 3 x 3 with the defaults). A slot is free when no detected cube's footprint
  (its square, turned by its yaw) overlaps the slot's square (grown by
  ``SLOT_OVERLAP_MARGIN_M``); picks take the lowest free slot index of their box, and
  are turned square to the box at the place. A graspable cube whose box has no free slot is
  unsolvable (``box_full``) and the box is listed in ``Plan.full_boxes``.
  ``slot_layers`` (1) > 1 stacks the grid: slot s of level L (bottom face at L cube sizes
  above the box floor) is free when no detected cube reaches into it and a cube stands in
  slot s of level L - 1 (its nearest slot; placed on that cube's xy), or will be by an
  earlier pick of the same plan.
  All of level L is offered before any of level L + 1.
- ``collision_aware_transfer``: the carried cube's bottom clears, by ``transfer_clearance_m``,
  the highest of: its own top, every detected or virtual cube whose centre lies within
  ``sqrt(2) * size + collision_margin_m`` (xy) of the straight pick-to-place segment, and every
  box within ``half its inner diagonal + size / sqrt(2) + margin`` (wall top, or the cubes this
  plan already put into it). Cubes picked earlier in the plan still count where they stood.

Determinism: the same input gives the same output; every choice has a documented tie-break.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Mapping, Optional, Sequence

import numpy as np

from .geometry import (
    close_pairs_xy,
    first_close_pair,
    layer_from_z,
    point_segment_distance_m,
    rotate_xy,
    row_sums_of_distances_m,
    slot_offsets_m,
    squares_overlap_xy,
    wrap_angle_rad,
)

__all__ = [
    "CubeDetection",
    "BoxDetection",
    "PlannerConfig",
    "PlannerState",
    "Pick",
    "UnsolvableCube",
    "VirtualCube",
    "Plan",
    "plan",
    "layer_from_z",
    "GRASP_AXIS_X",
    "GRASP_AXIS_Y",
    "ORDER_ROW_SUM",
    "ORDER_NEAREST_TO_ROBOT",
    "REASON_MIXED_NEIGHBOURS",
    "REASON_COVERED",
    "REASON_BOX_FULL",
    "REASON_MOTION_BLOCKED",
]

GRASP_AXIS_X = "x"
"""The fingers close along the marker's x axis."""
GRASP_AXIS_Y = "y"
"""The fingers close along the marker's y axis."""

ORDER_ROW_SUM = "row_sum"
"""Seed order: row sums of the working layer's distance matrix, largest first."""
ORDER_NEAREST_TO_ROBOT = "nearest_to_robot"
"""Greedy order: the cube nearest (xy) to where the robot is, then nearest to that cube's box."""
ORDER_METRICS = (ORDER_ROW_SUM, ORDER_NEAREST_TO_ROBOT)

REASON_MIXED_NEIGHBOURS = "mixed_neighbours"
"""Neighbours both along and across the marker x axis: no finger direction is free."""
REASON_COVERED = "covered"
"""Something of the layer above (a detected or a virtual cube) stands on the cube."""
REASON_BOX_FULL = "box_full"
#: The coordinator found no motion for it that misses the other cubes (e.g. the forearm over a
#: tower in front of its box); not graspable until the coordinator lifts the block.
REASON_MOTION_BLOCKED = "motion_blocked"
"""Graspable, but its box has no free slot (only with ``use_slots``)."""

SLOT_OVERLAP_MARGIN_M = 0.0015
"""With ``use_slots``: a slot's square is grown by this (at most 0.3 of ``slot_gap_m``) before
the overlap test with the cubes' footprints, for the error of where a cube was placed or seen."""

# Row sums closer than this are a tie (broken by marker id, then detection index).
_ROW_SUM_RESOLUTION_M = 1e-9


# --------------------------------------------------------------------------------------------
# Inputs
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class CubeDetection:
    """One detected cube.

    marker_id: its ArUco id (the cube's kind).
    position_m: (x, y, z) of the cube centre in base_link.
    yaw_rad: yaw about base z of the x axis of its top marker.
    layer: its layer when already known (e.g. from ground truth or a better z estimator);
        ``None`` computes it from z.
    """

    marker_id: int
    position_m: tuple[float, float, float]
    yaw_rad: float
    layer: Optional[int] = None


@dataclass(frozen=True)
class BoxDetection:
    """One detected box.

    marker_id: its ArUco id (one of ``PlannerConfig.box_marker_ids``).
    position_m: (x, y, z) of the centre of the box floor in base_link (the caller applies the
        marker-to-box offset).
    yaw_rad: yaw about base z of the box x axis (orients the slot grid).
    """

    marker_id: int
    position_m: tuple[float, float, float]
    yaw_rad: float = 0.0


def _is_int(value) -> bool:
    return isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_))


def _is_finite_number(value) -> bool:
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(
        value, (bool, np.bool_)) and math.isfinite(float(value))


@dataclass(frozen=True)
class PlannerConfig:
    """Rules and options of the planner. The defaults are the seed's rules.

    cube_size_m: cube edge (0.04).
    box_marker_ids: the ids that mark boxes, known in advance; cubes never carry them.
    sorted_distance_m: a cube closer (xy) than this to its assigned box is sorted (0.100).
    neighbour_distance_m: cubes of one layer closer (xy, centre to centre) than this are
        neighbours in the grasp rule (0.070).
    dot_threshold: a neighbour with |u . x_marker| above this lies "along" the marker x (0.70).
    transfer_clearance_m: gap between the carried cube's bottom face and the top of what it
        must clear (the highest initial layer, or the corridor obstacles) (0.03).
    allow_box_sharing: when False, more cube kinds than boxes is an error.
    under_table_tolerance_m: a cube centre below ``cube_size_m / 2 - this`` is under the table.
    duplicate_distance_m: two detections closer than this (3D, or xy within one layer) are one
        physical cube detected twice, an error; ``None`` means half the cube size.
    order_unsorted_only: build the row-sum distance matrix from the unsorted (and virtual) cubes
        of the working layer only, not from those already in boxes.
    order_metric: ``"row_sum"`` (seed) or ``"nearest_to_robot"``.
    use_slots: place cubes on a grid of slots inside each box; a box without a free slot is
        reported in ``Plan.full_boxes`` and its cubes are unsolvable (``box_full``).
    box_inner_size_m: inner (x, y) size of a box along its own axes (0.14, 0.14).
    slot_gap_m: minimum gap between slotted cubes and to the walls (0.005).
    collision_aware_transfer: carry each cube just above what stands in its corridor instead of
        above the highest initial layer.
    box_wall_height_m: height of the box walls above its floor, an obstacle for the
        collision-aware transfer (0.05).
    collision_margin_m: extra half width of the transfer corridor; ``None`` means one cube size.
    slot_layers: with use_slots, how many levels of slots a box holds (1: one grid on its floor).
    relax_when_stuck: when no layer holds a graspable cube but unsorted cubes remain (every one
        has neighbours along and across its marker: the seed's run ends there), plan them
        anyway, fingers closing along the axis whose nearest neighbour in the fingers' way is
        farthest; the motion planner's collision check of the fingers decides.
    per_stack: plan every stack's top, not only the highest layer's cubes: from the top layer
        down, every layer's graspable cubes (nothing stands on them, the neighbour rule allows
        them, the coordinator found a motion) are picked, the highest layer first and the seed's
        order within each layer; ``Plan.working_layer`` is the highest of them. With the seed's
        rule (False) a cube on a high layer that cannot be taken keeps every lower cube of
        every other stack waiting for the next photo.
    """

    cube_size_m: float = 0.04
    box_marker_ids: tuple[int, ...] = (0, 1, 2, 3)
    sorted_distance_m: float = 0.100
    neighbour_distance_m: float = 0.070
    dot_threshold: float = 0.70
    transfer_clearance_m: float = 0.03
    allow_box_sharing: bool = True
    under_table_tolerance_m: float = 0.01
    duplicate_distance_m: Optional[float] = None
    order_unsorted_only: bool = False
    order_metric: str = ORDER_ROW_SUM
    use_slots: bool = False
    box_inner_size_m: tuple[float, float] = (0.14, 0.14)
    slot_gap_m: float = 0.005
    collision_aware_transfer: bool = False
    box_wall_height_m: float = 0.05
    collision_margin_m: Optional[float] = None
    slot_layers: int = 1
    relax_when_stuck: bool = False
    per_stack: bool = False

    def __post_init__(self):
        def positive(name):
            value = getattr(self, name)
            if not _is_finite_number(value) or value <= 0:
                raise ValueError(f"PlannerConfig.{name} must be a finite number > 0, got {value!r}")

        def non_negative(name):
            value = getattr(self, name)
            if not _is_finite_number(value) or value < 0:
                raise ValueError(
                    f"PlannerConfig.{name} must be a finite number >= 0, got {value!r}")

        def boolean(name):
            value = getattr(self, name)
            if not isinstance(value, (bool, np.bool_)):
                raise ValueError(f"PlannerConfig.{name} must be True or False, got {value!r}")

        for name in ("cube_size_m", "sorted_distance_m", "neighbour_distance_m"):
            positive(name)
        for name in ("transfer_clearance_m", "under_table_tolerance_m", "slot_gap_m",
                     "box_wall_height_m"):
            non_negative(name)
        for name in ("allow_box_sharing", "order_unsorted_only", "use_slots",
                     "collision_aware_transfer", "relax_when_stuck", "per_stack"):
            boolean(name)
        if not _is_finite_number(self.dot_threshold) or not 0.0 <= self.dot_threshold <= 1.0:
            raise ValueError(
                f"PlannerConfig.dot_threshold must be in [0, 1], got {self.dot_threshold!r}")
        if self.under_table_tolerance_m >= 0.5 * self.cube_size_m:
            raise ValueError(
                "PlannerConfig.under_table_tolerance_m must be below cube_size_m / 2 = "
                f"{0.5 * self.cube_size_m} m, got {self.under_table_tolerance_m!r}")
        if self.duplicate_distance_m is not None:
            positive("duplicate_distance_m")
        if self.collision_margin_m is not None:
            non_negative("collision_margin_m")
        if not _is_int(self.slot_layers) or self.slot_layers < 1:
            raise ValueError(f"PlannerConfig.slot_layers must be a whole number >= 1, got {self.slot_layers!r}")
        if self.order_metric not in ORDER_METRICS:
            raise ValueError(f"PlannerConfig.order_metric must be one of {ORDER_METRICS}, "
                             f"got {self.order_metric!r}")
        try:
            ids = tuple(self.box_marker_ids)
        except TypeError:
            raise ValueError("PlannerConfig.box_marker_ids must be a sequence of ints, got "
                             f"{self.box_marker_ids!r}") from None
        for marker_id in ids:
            if not _is_int(marker_id):
                raise ValueError(
                    f"PlannerConfig.box_marker_ids must hold ints, got {marker_id!r} in {ids!r}")
        if len(set(ids)) != len(ids):
            raise ValueError(f"PlannerConfig.box_marker_ids has a repeated id: {ids!r}")
        object.__setattr__(self, "box_marker_ids", tuple(int(i) for i in ids))
        try:
            inner = tuple(self.box_inner_size_m)
        except TypeError:
            inner = ()
        if len(inner) != 2 or not all(_is_finite_number(v) and v > 0 for v in inner):
            raise ValueError("PlannerConfig.box_inner_size_m must be two finite numbers > 0 "
                             f"(x, y), got {self.box_inner_size_m!r}")
        object.__setattr__(self, "box_inner_size_m", tuple(float(v) for v in inner))
        if self.use_slots and len(self.slot_offsets_m()) == 0:
            raise ValueError(
                f"PlannerConfig: no {self.cube_size_m} m cube fits a box of inner size "
                f"{self.box_inner_size_m} m with slot_gap_m = {self.slot_gap_m} m; "
                "use_slots needs at least one slot")

    @property
    def duplicate_limit_m(self) -> float:
        """The effective duplicate distance: ``duplicate_distance_m`` or half a cube."""
        if self.duplicate_distance_m is None:
            return 0.5 * self.cube_size_m
        return float(self.duplicate_distance_m)

    @property
    def corridor_margin_m(self) -> float:
        """The effective corridor margin: ``collision_margin_m`` or one cube size."""
        if self.collision_margin_m is None:
            return float(self.cube_size_m)
        return float(self.collision_margin_m)

    def slot_offsets_m(self) -> np.ndarray:
        """Slot centres in the box frame, shape (k, 2), in slot index order."""
        return slot_offsets_m(self.box_inner_size_m, self.cube_size_m, self.slot_gap_m)


@dataclass(frozen=True)
class PlannerState:
    """What the planner keeps between photos. Start with ``PlannerState()`` (the first photo);
    pass ``plan(...).state`` to the next call. Treat it as immutable: :func:`plan` never changes
    the state it gets and always returns a new one.

    boxes: the boxes of the first photo, sorted by marker id; empty before the first photo.
    assignment: cube marker id -> box marker id.
    highest_initial_layer: the highest layer seen at the first photo (0 with no cubes then).
    photo_count: how many photos have been planned.
    """

    boxes: tuple[BoxDetection, ...] = ()
    assignment: Mapping[int, int] = field(default_factory=dict)
    highest_initial_layer: int = 0
    photo_count: int = 0

    @property
    def is_first_photo(self) -> bool:
        """True until a photo with boxes has been planned."""
        return len(self.boxes) == 0


# --------------------------------------------------------------------------------------------
# Outputs
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Pick:
    """One planned pick-and-place, in execution order.

    detection_index: index of the cube in the ``cubes`` argument.
    marker_id, position_m, yaw_rad, layer: the cube as detected (centre, marker yaw) and its layer.
    grasp_axis: ``"x"`` or ``"y"``: the marker axis the fingers close along.
    finger_yaw_rad: yaw about base z of the direction the fingers close along, the equivalent
        within +-pi/2 of the current wrist yaw.
    box_marker_id: the target box.
    slot_index: the slot inside the box (``use_slots``), else ``None`` (the box centre).
    place_position_m: where the cube centre ends: xy of the slot or box centre; z the cube
        resting on the box floor (slots) or on the estimated pile in the box (seed mode).
    place_finger_yaw_rad: finger yaw at the place; with slots it turns the cube square to the
        box, otherwise it equals ``finger_yaw_rad``.
    transfer_height_m: z of the carried cube's centre during the horizontal move.
    """

    detection_index: int
    marker_id: int
    position_m: tuple[float, float, float]
    yaw_rad: float
    layer: int
    grasp_axis: str
    finger_yaw_rad: float
    box_marker_id: int
    slot_index: Optional[int]
    place_position_m: tuple[float, float, float]
    place_finger_yaw_rad: float
    transfer_height_m: float


@dataclass(frozen=True)
class UnsolvableCube:
    """A detected cube of the working layer or above that cannot be picked now.

    reason: one of ``REASON_MIXED_NEIGHBOURS``, ``REASON_COVERED``, ``REASON_BOX_FULL``,
        ``REASON_MOTION_BLOCKED``.
    detail: a human-readable explanation.
    """

    detection_index: int
    marker_id: int
    position_m: tuple[float, float, float]
    layer: int
    reason: str
    detail: str


@dataclass(frozen=True)
class VirtualCube:
    """A cube the camera cannot see, assumed under an unsolvable cube (seed IV.A).

    position_m: centre (x, y of the cube above, z of its layer).
    layer: its layer.
    yaw_rad: copied from the cube above.
    source_index: detection index of the visible cube on top of this column.
    """

    position_m: tuple[float, float, float]
    layer: int
    yaw_rad: float
    source_index: int


@dataclass(frozen=True)
class Plan:
    """The result of one photo.

    picks: ordered picks of the working layer.
    unsolvable: cubes of the working layer and above that cannot be picked now, sorted by layer
        (highest first), then in the order they were considered.
    virtual_cubes: virtual cubes added, from the highest layer down.
    working_layer: the layer the picks come from; ``None`` when nothing is graspable.
    layers: the layer of every detection, by detection index.
    assignment: cube marker id -> box marker id after this photo.
    sorted_cubes: detection indices of the cubes already in their box.
    full_boxes: marker ids of boxes with no free slot once the picks are placed (``use_slots``).
    state: the state to pass to the next :func:`plan` call.
    relaxed: the picks come from ``relax_when_stuck`` (the neighbour rule waived).
    """

    picks: tuple[Pick, ...]
    unsolvable: tuple[UnsolvableCube, ...]
    virtual_cubes: tuple[VirtualCube, ...]
    working_layer: Optional[int]
    layers: tuple[int, ...]
    assignment: Mapping[int, int]
    sorted_cubes: tuple[int, ...]
    full_boxes: tuple[int, ...]
    state: PlannerState
    relaxed: bool = False


# --------------------------------------------------------------------------------------------
# Input parsing and validation
# --------------------------------------------------------------------------------------------
def _vector3(value, what: str) -> tuple:
    try:
        items = tuple(value)
    except TypeError:
        raise ValueError(f"{what} must be (x, y, z) in metres, got {value!r}") from None
    if len(items) != 3 or not all(isinstance(v, (int, float, np.integer, np.floating))
                                  and not isinstance(v, (bool, np.bool_)) for v in items):
        raise ValueError(f"{what} must be three numbers (x, y, z) in metres, got {value!r}")
    floats = tuple(float(v) for v in items)
    if not all(math.isfinite(v) for v in floats):
        raise ValueError(f"{what} is not finite: {floats!r}")
    return floats


def _points3(value, what: str) -> np.ndarray:
    """``value`` as finite (x, y, z) rows, shape (n, 3); ValueError naming ``what`` otherwise."""
    try:
        points = np.array(value, dtype=float).reshape(-1, 3)
    except (TypeError, ValueError):
        raise ValueError(f"{what} must be a sequence of (x, y, z) positions, got {value!r}") from None
    if not np.all(np.isfinite(points)):
        raise ValueError(f"{what} holds a position that is not finite: {points.tolist()}")
    return points


def _parse_cubes(cubes: Sequence[CubeDetection], config: PlannerConfig):
    n = len(cubes)
    ids = np.empty(n, dtype=np.int64)
    positions = np.empty((n, 3))
    yaws = np.empty(n)
    given_layers = np.full(n, -1, dtype=np.int64)
    box_ids = set(config.box_marker_ids)
    z_min_m = 0.5 * config.cube_size_m - config.under_table_tolerance_m
    for i, cube in enumerate(cubes):
        if not isinstance(cube, CubeDetection):
            raise ValueError(f"cubes[{i}] must be a CubeDetection, got {type(cube).__name__}")
        if not _is_int(cube.marker_id):
            raise ValueError(f"cubes[{i}].marker_id must be an int, got {cube.marker_id!r}")
        marker_id = int(cube.marker_id)
        label = f"cubes[{i}] (marker {marker_id})"
        if marker_id in box_ids:
            raise ValueError(f"{label}: marker id {marker_id} is a box marker id "
                             f"(box_marker_ids = {config.box_marker_ids}); no cube may carry it")
        position = _vector3(cube.position_m, f"{label}.position_m")
        if not _is_finite_number(cube.yaw_rad):
            raise ValueError(f"{label}.yaw_rad must be a finite number, got {cube.yaw_rad!r}")
        if position[2] < z_min_m:
            raise ValueError(
                f"{label} is under the table: centre z = {position[2]:.4f} m is below "
                f"cube_size_m / 2 - under_table_tolerance_m = {z_min_m:.4f} m")
        if cube.layer is not None:
            if not _is_int(cube.layer) or cube.layer < 0:
                raise ValueError(f"{label}.layer must be None or an int >= 0, got {cube.layer!r}")
            given_layers[i] = int(cube.layer)
        ids[i] = marker_id
        positions[i] = position
        yaws[i] = float(cube.yaw_rad)
    return ids, positions, yaws, given_layers


def _parse_boxes(boxes: Sequence[BoxDetection], config: PlannerConfig) -> tuple:
    if len(boxes) == 0:
        raise ValueError(
            "no boxes at the first photo: every box must be visible from the start (expected "
            f"at least one of box_marker_ids = {config.box_marker_ids})")
    seen = {}
    parsed = []
    for k, box in enumerate(boxes):
        if not isinstance(box, BoxDetection):
            raise ValueError(f"boxes[{k}] must be a BoxDetection, got {type(box).__name__}")
        if not _is_int(box.marker_id):
            raise ValueError(f"boxes[{k}].marker_id must be an int, got {box.marker_id!r}")
        marker_id = int(box.marker_id)
        label = f"boxes[{k}] (marker {marker_id})"
        if marker_id not in config.box_marker_ids:
            raise ValueError(f"{label}: {marker_id} is not a box marker id "
                             f"(box_marker_ids = {config.box_marker_ids})")
        if marker_id in seen:
            raise ValueError(f"{label}: box marker {marker_id} detected twice "
                             f"(also boxes[{seen[marker_id]}])")
        seen[marker_id] = k
        position = _vector3(box.position_m, f"{label}.position_m")
        if not _is_finite_number(box.yaw_rad):
            raise ValueError(f"{label}.yaw_rad must be a finite number, got {box.yaw_rad!r}")
        parsed.append(BoxDetection(marker_id, position, float(box.yaw_rad)))
    return tuple(sorted(parsed, key=lambda b: b.marker_id))


def _check_state(state: PlannerState) -> None:
    if not isinstance(state, PlannerState):
        raise ValueError(f"state must be a PlannerState or None, got {type(state).__name__}")
    box_ids = {b.marker_id for b in state.boxes}
    for cube_id, box_id in state.assignment.items():
        if box_id not in box_ids:
            raise ValueError(f"state.assignment maps cube id {cube_id} to box {box_id}, which "
                             f"is not among the state's boxes {sorted(box_ids)}")


def _assign_new_ids(cube_ids: np.ndarray, assignment: Mapping[int, int], box_ids: Sequence[int],
                    allow_sharing: bool) -> dict:
    """The assignment extended by every new id of ``cube_ids`` (ascending): fewest kinds first,
    ties to the lowest box marker id."""
    result = dict(assignment)
    kinds = {box_id: 0 for box_id in box_ids}
    for box_id in result.values():
        kinds[box_id] += 1
    for cube_id in np.unique(cube_ids).tolist():
        if cube_id in result:
            continue
        box_id = min(box_ids, key=lambda b: (kinds[b], b))
        if kinds[box_id] > 0 and not allow_sharing:
            raise ValueError(
                f"cube marker id {cube_id} is kind number {len(result) + 1} but there are only "
                f"{len(box_ids)} boxes {list(box_ids)} and allow_box_sharing is False "
                f"(assigned so far: {dict(sorted(result.items()))})")
        result[cube_id] = box_id
        kinds[box_id] += 1
    return result


# --------------------------------------------------------------------------------------------
# The neighbour rule
# --------------------------------------------------------------------------------------------
def _neighbour_pairs(xy_m: np.ndarray, yaw_rad: np.ndarray, config: PlannerConfig):
    """Every ordered pair (i, j), i != j, of one layer's cubes closer than
    ``neighbour_distance_m``: ``(i, j, distance, along)``, ``along`` where j lies along cube
    i's marker x axis (|dot| above ``dot_threshold``)."""
    i, j, distance = close_pairs_xy(xy_m, xy_m, config.neighbour_distance_m)
    other = i != j
    i, j, distance = i[other], j[other], distance[other]
    safe_distance = np.where(distance > 0.0, distance, 1.0)
    dot = ((xy_m[j, 0] - xy_m[i, 0]) * np.cos(yaw_rad[i])
           + (xy_m[j, 1] - xy_m[i, 1]) * np.sin(yaw_rad[i])) / safe_distance
    return i, j, distance, np.abs(dot) > config.dot_threshold


def _neighbour_counts(xy_m: np.ndarray, yaw_rad: np.ndarray, config: PlannerConfig):
    """``(n_neighbours, n_along)`` per cube of one layer (xy ``(n, 2)``, marker yaws ``(n,)``)."""
    n = xy_m.shape[0]
    i, _, _, along = _neighbour_pairs(xy_m, yaw_rad, config)
    n_neighbours = np.bincount(i, minlength=n)
    n_along = np.bincount(i[along], minlength=n)
    return n_neighbours, n_along


def _grasp_axes(yaw_rad: np.ndarray, n_neighbours: np.ndarray, n_along: np.ndarray,
                wrist_yaw_rad: float):
    """Per cube: ``(rule_ok, axis_is_y, finger_yaw_rad)``; ``rule_ok`` False means mixed."""
    constrained_y = (n_neighbours > 0) & (n_along == n_neighbours)
    constrained_x = (n_neighbours > 0) & (n_along == 0)
    free = n_neighbours == 0
    delta_x = wrap_angle_rad(yaw_rad - wrist_yaw_rad, np.pi)
    delta_y = wrap_angle_rad(yaw_rad + 0.5 * np.pi - wrist_yaw_rad, np.pi)
    free_y = np.abs(delta_y) < np.abs(delta_x)
    axis_is_y = constrained_y | (free & free_y)
    rule_ok = constrained_x | constrained_y | free
    finger_yaw = wrist_yaw_rad + np.where(axis_is_y, delta_y, delta_x)
    return rule_ok, axis_is_y, finger_yaw


def _relaxed_axes(xy_m: np.ndarray, yaw_rad: np.ndarray, config: PlannerConfig,
                  wrist_yaw_rad: float):
    """Per cube: ``(axis_is_y, finger_yaw_rad)`` with the fingers closing along the marker axis
    whose nearest neighbour on that axis (|dot| with it above ``dot_threshold`` is "along x",
    else "along y") is the farther; no neighbour on an axis counts as infinitely far."""
    n = xy_m.shape[0]
    nearest_x = np.full(n, np.inf)      # nearest neighbour lying along the marker x axis
    nearest_y = np.full(n, np.inf)
    i, _, distance, along = _neighbour_pairs(xy_m, yaw_rad, config)
    np.minimum.at(nearest_x, i[along], distance[along])
    np.minimum.at(nearest_y, i[~along], distance[~along])
    # fingers closing along y sit on the marker's +-y sides: the neighbours along y are in the way
    axis_is_y = nearest_y > nearest_x
    delta = np.where(axis_is_y, wrap_angle_rad(yaw_rad + 0.5 * np.pi - wrist_yaw_rad, np.pi),
                     wrap_angle_rad(yaw_rad - wrist_yaw_rad, np.pi))
    return axis_is_y, wrist_yaw_rad + delta


@dataclass(eq=False)
class _LayerEvaluation:
    """The neighbour rule applied to one layer. Its m real cubes come first in ``xy``, then its
    v virtual cubes; the per-cube arrays of real cubes have length m."""

    layer: int
    real: np.ndarray              # detection indices, (m,)
    xy: np.ndarray                # (m + v, 2)
    covered: np.ndarray           # (m,) something of the layer above stands on it
    virtual_xy: np.ndarray        # (v, 2)
    virtual_yaw: np.ndarray       # (v,)
    virtual_source: np.ndarray    # (v,) detection index on top of the column
    n_neighbours: np.ndarray      # (m + v,)
    n_along: np.ndarray           # (m + v,)
    axis_is_y: np.ndarray         # (m,)
    finger_yaw: np.ndarray        # (m,)
    graspable: np.ndarray         # (m,)
    unsorted: np.ndarray          # (m,)
    config: PlannerConfig
    blocked: np.ndarray           # (m,) the coordinator reported no motion for it

    def virtual_cubes(self):
        z_m = (self.layer + 0.5) * self.config.cube_size_m
        return [VirtualCube((float(xy[0]), float(xy[1]), z_m), self.layer, float(yaw), int(src))
                for xy, yaw, src in zip(self.virtual_xy, self.virtual_yaw, self.virtual_source)]

    def unsolvable_entry(self, k, ids, positions, box_ids, cube_box, reason=None):
        """The UnsolvableCube of real cube k; the reason follows from the rule unless given."""
        index = int(self.real[k])
        if reason is None:
            reason = (REASON_COVERED if self.covered[k] else
                      REASON_MOTION_BLOCKED if self.blocked[k] else REASON_MIXED_NEIGHBOURS)
        if reason == REASON_COVERED:
            detail = f"a cube of layer {self.layer + 1} stands on it"
        elif reason == REASON_MOTION_BLOCKED:
            detail = "no motion for it misses the other cubes (reported by the coordinator)"
        elif reason == REASON_MIXED_NEIGHBOURS:
            along = int(self.n_along[k])
            across = int(self.n_neighbours[k]) - along
            detail = (f"{along} neighbour(s) along and {across} across its marker x axis "
                      f"within {self.config.neighbour_distance_m} m")
        else:
            detail = f"box {box_ids[cube_box[index]]} has no free slot"
        return UnsolvableCube(index, int(ids[index]), _xyz(positions[index]), self.layer,
                              reason, detail)


def _evaluate_layer(layer, real, positions, yaws, is_sorted, above_xy, blocked_xy, blocked_yaw,
                    blocked_source, config, wrist_yaw_rad, motion_blocked=None,
                    relaxed: bool = False) -> _LayerEvaluation:
    """Covered test, virtual cubes and the neighbour rule for one layer.

    ``above_xy``: every cube of the layer above; ``blocked_*``: its unsolvable and virtual cubes,
    under each of which this layer gets a virtual cube unless a detected cube is there."""
    stack_tolerance_m = 0.5 * config.cube_size_m
    real_xy = positions[real, :2]
    covered = np.zeros(real.size, dtype=bool)
    covered[close_pairs_xy(real_xy, above_xy, stack_tolerance_m)[0]] = True
    supported = np.zeros(blocked_xy.shape[0], dtype=bool)
    supported[close_pairs_xy(blocked_xy, real_xy, stack_tolerance_m)[0]] = True
    virtual_xy = blocked_xy[~supported]
    virtual_yaw = blocked_yaw[~supported]
    virtual_source = blocked_source[~supported]
    layer_xy = np.vstack([real_xy, virtual_xy])
    layer_yaw = np.concatenate([yaws[real], virtual_yaw])
    n_nb, n_along = _neighbour_counts(layer_xy, layer_yaw, config)
    m = real.size
    rule_ok, axis_is_y, finger_yaw = _grasp_axes(layer_yaw[:m], n_nb[:m], n_along[:m],
                                                 wrist_yaw_rad)
    if relaxed and m:
        mixed = ~rule_ok
        relaxed_y, relaxed_yaw = _relaxed_axes(layer_xy, layer_yaw, config, wrist_yaw_rad)
        axis_is_y = np.where(mixed, relaxed_y[:m], axis_is_y)
        finger_yaw = np.where(mixed, relaxed_yaw[:m], finger_yaw)
        rule_ok = np.ones(m, dtype=bool)
    unsorted = ~is_sorted[real]
    no_motion = (np.zeros(real.size, dtype=bool) if motion_blocked is None
                 else motion_blocked[real])
    graspable = rule_ok & unsorted & ~covered & ~no_motion
    return _LayerEvaluation(layer, real, layer_xy, covered, virtual_xy, virtual_yaw,
                            virtual_source, n_nb, n_along, axis_is_y, finger_yaw,
                            graspable, unsorted, config, no_motion)


# --------------------------------------------------------------------------------------------
# plan()
# --------------------------------------------------------------------------------------------
def _xyz(row) -> tuple:
    return (float(row[0]), float(row[1]), float(row[2]))


def _find_working_layers(top_layer, layers, positions, yaws, is_sorted, ids, box_ids, cube_box,
                         config, wrist_yaw_rad, motion_blocked, relaxed: bool):
    """From the top layer down, the first layer with a graspable cube (``relaxed``: the
    neighbour rule waived, see ``PlannerConfig.relax_when_stuck``), or with ``per_stack`` every
    such layer: ``(working layers, highest first; unsolvable cubes of the layers without a
    graspable cube; virtual cubes)``. Below a working layer (``per_stack``) every unsorted
    cube of it counts as staying for the layers under it: its column is covered, and where
    the camera saw nothing under it a virtual cube takes part in the neighbour rule."""
    unsolvable = []
    virtual = []
    working = []
    above_xy = np.zeros((0, 2))            # every cube (real or virtual) of the layer above
    blocked_xy = np.zeros((0, 2))          # the unsolvable and virtual cubes of the layer above
    blocked_yaw = np.zeros(0)
    blocked_source = np.zeros(0, dtype=np.int64)
    for layer in range(top_layer, -1, -1):
        evaluated = _evaluate_layer(layer, np.flatnonzero(layers == layer), positions, yaws,
                                    is_sorted, above_xy, blocked_xy, blocked_yaw,
                                    blocked_source, config, wrist_yaw_rad, motion_blocked,
                                    relaxed)
        virtual.extend(evaluated.virtual_cubes())
        if evaluated.graspable.any():
            working.append(evaluated)
            if not config.per_stack:
                break
        else:
            unsolvable.extend(evaluated.unsolvable_entry(k, ids, positions, box_ids, cube_box)
                              for k in np.flatnonzero(evaluated.unsorted))
        stuck = evaluated.unsorted
        real = evaluated.real
        above_xy = evaluated.xy
        blocked_xy = np.vstack([evaluated.xy[:real.size][stuck], evaluated.virtual_xy])
        blocked_yaw = np.concatenate([yaws[real][stuck], evaluated.virtual_yaw])
        blocked_source = np.concatenate([real[stuck], evaluated.virtual_source])
    return working, unsolvable, virtual


def plan(cubes: Sequence[CubeDetection], boxes: Sequence[BoxDetection],
         config: Optional[PlannerConfig] = None, state: Optional[PlannerState] = None, *,
         current_wrist_yaw_rad: float = 0.0, robot_xy_m: Sequence[float] = (0.0, 0.0),
         motion_blocked_m: Sequence[Sequence[float]] = (),
         occupied_m: Sequence[Sequence[float]] = ()) -> Plan:
    """Plan the picks of one photo (see the module docstring for the rules).

    cubes: every cube detected in the photo (positions of the cube centres in base_link).
    boxes: the boxes detected; used only at the first photo (``state`` empty or ``None``).
    config: rules and options; ``None`` means ``PlannerConfig()`` (the seed's rules).
    state: what the previous call returned in ``Plan.state``; ``None`` is the first photo.
    current_wrist_yaw_rad: finger yaw the wrist has now; free cubes get the finger direction
        nearest to it, and every finger yaw is reported within +-pi/2 of it.
    robot_xy_m: where the tool is now (xy, base_link), for ``order_metric="nearest_to_robot"``.
    motion_blocked_m: centres (x, y, z) of cubes the coordinator found no collision-free motion
        for; a detected cube within half a cube size of one is not graspable now (unsolvable,
        ``motion_blocked``), so the planner goes on as for any ungraspable cube (the next
        layer down when its layer has nothing else).
    occupied_m: positions (x, y, z) where something stands that is not a cube to plan with (a
        cube the camera saw tilted): with ``use_slots`` a slot within one cube size (xy) of one
        is taken at every level.

    Returns a new :class:`Plan`; the inputs are not modified. Raises ``ValueError`` on invalid
    input, naming the offending entry.
    """
    config = PlannerConfig() if config is None else config
    if not isinstance(config, PlannerConfig):
        raise ValueError(f"config must be a PlannerConfig or None, got {type(config).__name__}")
    state = PlannerState() if state is None else state
    _check_state(state)
    if not _is_finite_number(current_wrist_yaw_rad):
        raise ValueError(
            f"current_wrist_yaw_rad must be a finite number, got {current_wrist_yaw_rad!r}")
    wrist_yaw_rad = float(current_wrist_yaw_rad)
    try:
        robot_xy = tuple(float(v) for v in robot_xy_m)
    except (TypeError, ValueError):
        robot_xy = ()
    if len(robot_xy) != 2 or not all(math.isfinite(v) for v in robot_xy):
        raise ValueError(f"robot_xy_m must be two finite numbers (x, y), got {robot_xy_m!r}")

    size_m = float(config.cube_size_m)
    ids, positions, yaws, given_layers = _parse_cubes(cubes, config)
    first_photo = state.is_first_photo
    box_list = _parse_boxes(boxes, config) if first_photo else tuple(state.boxes)
    n_cubes = len(ids)

    layers = np.where(given_layers >= 0, given_layers, layer_from_z(positions[:, 2], size_m))
    blocked_points = _points3(motion_blocked_m, "motion_blocked_m")
    occupied = _points3(occupied_m, "occupied_m")
    motion_blocked = np.zeros(n_cubes, dtype=bool)
    if blocked_points.shape[0] and n_cubes:
        gaps = np.linalg.norm(positions[:, None, :] - blocked_points[None, :, :], axis=2)
        motion_blocked = np.any(gaps < 0.5 * size_m, axis=1)
    pair = first_close_pair(positions, layers, config.duplicate_limit_m)
    if pair is not None:
        i, j = pair
        gap_m = float(np.linalg.norm(positions[i] - positions[j]))
        raise ValueError(
            f"cubes[{i}] (marker {ids[i]}) and cubes[{j}] (marker {ids[j]}) are one physical "
            f"cube detected twice: centres {gap_m:.4f} m apart (3D), layers {layers[i]} and "
            f"{layers[j]}, closer than duplicate distance {config.duplicate_limit_m} m")

    box_ids = [b.marker_id for b in box_list]
    box_xyz = np.array([b.position_m for b in box_list], dtype=float).reshape(-1, 3)
    box_yaw = np.array([b.yaw_rad for b in box_list], dtype=float)
    assignment = _assign_new_ids(ids, state.assignment, box_ids, config.allow_box_sharing)

    # Box (as an index into box_list) of every cube, and the sorted test.
    box_index_of_id = {box_id: k for k, box_id in enumerate(box_ids)}
    unique_ids, inverse = np.unique(ids, return_inverse=True)
    box_of_unique = np.array([box_index_of_id[assignment[int(u)]] for u in unique_ids],
                             dtype=np.int64)
    cube_box = box_of_unique[inverse] if n_cubes else np.zeros(0, dtype=np.int64)
    if n_cubes:
        offset_xy = positions[:, :2] - box_xyz[cube_box, :2]
        is_sorted = np.hypot(offset_xy[:, 0], offset_xy[:, 1]) < config.sorted_distance_m
    else:
        is_sorted = np.zeros(0, dtype=bool)

    if first_photo:
        highest_initial_layer = int(layers.max()) if n_cubes else 0
    else:
        highest_initial_layer = int(state.highest_initial_layer)

    # ---- layers from the top down: the working layer, virtual cubes, unsolvable cubes -------
    top_layer = int(layers.max()) if n_cubes else -1
    working, unsolvable, virtual = _find_working_layers(
        top_layer, layers, positions, yaws, is_sorted, ids, box_ids, cube_box, config,
        wrist_yaw_rad, motion_blocked, relaxed=False)
    relaxed = False
    if not working and config.relax_when_stuck and np.any(~is_sorted & ~motion_blocked):
        working, unsolvable, virtual = _find_working_layers(
            top_layer, layers, positions, yaws, is_sorted, ids, box_ids, cube_box, config,
            wrist_yaw_rad, motion_blocked, relaxed=True)
        relaxed = bool(working)

    # ---- order, placement and transfer height in the working layer(s) ------------------------
    picks = []
    full_boxes = ()
    working_layer = working[0].layer if working else None
    if working:
        places: dict = {}                  # the boxes' free places, shared by the layers' picks
        for evaluated in working:
            layer_picks, working_unsolvable, full_boxes = _order_and_place(
                evaluated, ids, positions, yaws, layers, cube_box, box_ids, box_xyz, box_yaw, config,
                robot_xy, occupied, places)
            picks.extend(layer_picks)
            unsolvable.extend(working_unsolvable)
        picks = _with_transfer_heights(picks, ids, positions, layers, virtual, box_xyz,
                                       box_index_of_id, highest_initial_layer, config)
    elif config.use_slots:
        full_boxes = _full_boxes_now(positions, yaws, box_ids, box_xyz, box_yaw, config, occupied)

    new_state = PlannerState(boxes=box_list, assignment=dict(assignment),
                             highest_initial_layer=highest_initial_layer,
                             photo_count=state.photo_count + 1)
    return Plan(picks=tuple(picks), unsolvable=tuple(unsolvable), virtual_cubes=tuple(virtual),
                working_layer=working_layer, layers=tuple(int(v) for v in layers),
                assignment=dict(assignment),
                sorted_cubes=tuple(int(i) for i in np.flatnonzero(is_sorted)),
                full_boxes=tuple(full_boxes), state=new_state, relaxed=relaxed)


def _free_slots(positions: np.ndarray, yaws: np.ndarray, box_xyz: np.ndarray,
                box_yaw: np.ndarray, config: PlannerConfig, occupied: np.ndarray | None = None):
    """Per box, the list of its free places, each ``(slot index, level, xy)`` (xy in
    base_link), every place of level L before those of level L + 1.

    A slot is a cube-sized square on the box's grid, turned with the box. A cube *reaches into*
    slot s when its footprint (its square, turned by its yaw) overlaps the slot's square grown
    by ``SLOT_OVERLAP_MARGIN_M`` (at most 0.3 of ``slot_gap_m``): a cube turned 45 deg whose
    centre is 45 mm from a slot's centre still takes it. The cube counts in the level its bottom
    face is nearest to (L cube sizes above the box floor; with one level, every cube counts in
    level 0). A cube *stands in* the one slot it reaches into whose centre is nearest to its
    own, if that centre is within one cube size. Slot s of level L is free when no cube reaches
    into it at levels L and up, and, for L > 0, a cube stands in slot s of level L - 1; its xy
    is that of the cube below. A slot within one cube size (xy) of an ``occupied`` point
    (something not resting flat, its yaw unknown) is taken at every level. A level-0 slot with a
    cube at level 1 or up in a neighbouring slot along both box axes is not offered: the fingers,
    closing along either axis, would come down beside a cube above the one they put down (stress
    seed 4100: a cube parked ten times, its place beside two 2-high piles)."""
    offsets = config.slot_offsets_m()
    size_m = config.cube_size_m
    half_m = 0.5 * size_m
    margin_m = min(SLOT_OVERLAP_MARGIN_M, 0.3 * float(config.slot_gap_m))
    levels = int(config.slot_layers)
    beside = _slot_neighbours(offsets, size_m + float(config.slot_gap_m))
    free = []
    for b in range(box_xyz.shape[0]):
        slot_xy = rotate_xy(offsets, box_yaw[b]) + box_xyz[b, :2]
        k = slot_xy.shape[0]
        taken = np.zeros((k, levels), dtype=bool)
        holds = np.zeros((k, levels), dtype=bool)
        below_xy = np.tile(slot_xy[:, None, :], (1, levels, 1))
        if occupied is not None and occupied.shape[0]:
            taken[close_pairs_xy(slot_xy, occupied[:, :2], size_m)[0], :] = True
        if positions.shape[0]:
            reach = squares_overlap_xy(slot_xy, np.full(k, box_yaw[b]), half_m + margin_m,
                                       positions[:, :2], yaws, half_m)
            for c in np.flatnonzero(reach.any(axis=0)):
                level = int(np.rint((positions[c, 2] - box_xyz[b, 2] - 0.5 * size_m) / size_m))
                level = min(max(level, 0), levels - 1) if levels > 1 else 0
                slots = np.flatnonzero(reach[:, c])
                taken[slots, level] = True
                distance = np.hypot(*(slot_xy[slots] - positions[c, :2]).T)
                nearest = int(np.argmin(distance))
                if distance[nearest] < size_m:
                    sl = int(slots[nearest])
                    holds[sl, level] = True
                    if level + 1 < levels:
                        below_xy[sl, level + 1] = positions[c, :2]
        places = []
        high = taken[:, 1:].any(axis=1)           # something at level 1 or up reaches into the slot
        for level in range(levels):
            for sl in range(k):
                if taken[sl, level:].any() or (level > 0 and not holds[sl, level - 1]):
                    continue
                if level == 0 and all((axis[sl] & high).any() for axis in beside):
                    continue
                places.append((int(sl), level, below_xy[sl, level].copy()))
        free.append(places)
    return free


def _slot_neighbours(offsets: np.ndarray, pitch_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Which slots neighbour which along the box's x and y axes: two (k, k) masks, slot i and j one
    ``pitch_m`` apart along that axis (the other coordinate the same)."""
    d = offsets[None, :, :] - offsets[:, None, :]
    tol = 1e-6
    along_x = (np.abs(np.abs(d[..., 0]) - pitch_m) < tol) & (np.abs(d[..., 1]) < tol)
    along_y = (np.abs(np.abs(d[..., 1]) - pitch_m) < tol) & (np.abs(d[..., 0]) < tol)
    return along_x, along_y


def _take_place(free_places: list, config: PlannerConfig):
    """Pop the first free place of a box; the place above it becomes free (same plan)."""
    slot, level, xy = free_places.pop(0)
    if level + 1 < config.slot_layers:
        later = [i for i, (_, lv, _) in enumerate(free_places) if lv > level + 1]
        at = later[0] if later else len(free_places)
        free_places.insert(at, (slot, level + 1, xy))
    return slot, level, xy


def _full_boxes_now(positions, yaws, box_ids, box_xyz, box_yaw, config, occupied=None) -> tuple:
    free = _free_slots(positions, yaws, box_xyz, box_yaw, config, occupied)
    return tuple(box_ids[b] for b in range(len(box_ids)) if not free[b])


def _pile_tops_m(positions: np.ndarray, layers: np.ndarray, box_xyz: np.ndarray,
                 box_yaw: np.ndarray, config: PlannerConfig) -> np.ndarray:
    """Per box: the top of what lies inside its inner rectangle (its floor when empty)."""
    size_m = config.cube_size_m
    half_x, half_y = 0.5 * config.box_inner_size_m[0], 0.5 * config.box_inner_size_m[1]
    tops = box_xyz[:, 2].copy()
    if positions.shape[0] == 0:
        return tops
    cube_top = np.maximum(positions[:, 2] + 0.5 * size_m, (layers + 1) * size_m)
    for b in range(box_xyz.shape[0]):
        local = rotate_xy(positions[:, :2] - box_xyz[b, :2], -box_yaw[b])
        inside = (np.abs(local[:, 0]) < half_x) & (np.abs(local[:, 1]) < half_y)
        if inside.any():
            tops[b] = max(tops[b], float(cube_top[inside].max()))
    return tops


def _order_and_place(working: _LayerEvaluation, ids, positions, yaws, layers, cube_box, box_ids,
                     box_xyz, box_yaw, config, robot_xy, occupied=None, places=None):
    """The picks' fields in order (all but the transfer height), the working layer's unsolvable
    cubes and the full boxes. ``places``: a dict that carries the boxes' free places from one
    call to the next (several working layers in one plan); None: this layer's alone."""
    real = working.real
    m = real.size
    n_members = working.xy.shape[0]
    graspable = working.graspable
    unsorted_real = working.unsorted
    size_m = config.cube_size_m
    n_cubes = ids.shape[0]

    # Candidates in order: seed row sums, or greedy nearest (decided while placing).
    if config.order_metric == ORDER_ROW_SUM:
        members = np.ones(n_members, dtype=bool)
        if config.order_unsorted_only:
            members[:m] = unsorted_real
        member_index = np.flatnonzero(members)
        row_sums_m = row_sums_of_distances_m(working.xy[member_index])
        row_sum_q = np.rint(row_sums_m / _ROW_SUM_RESOLUTION_M).astype(np.int64)
        is_real = member_index < m
        real_pos = np.where(is_real, member_index, 0)
        id_key = np.where(is_real, ids[real[real_pos]], np.iinfo(np.int64).max)
        index_key = np.where(is_real, real[real_pos], n_cubes + member_index)
        order = member_index[np.lexsort((index_key, id_key, -row_sum_q))]
        sequence = [int(k) for k in order if k < m and unsorted_real[k]]
    else:
        sequence = None

    places = {} if places is None else places
    pile_counts = places.setdefault("pile_counts", [0] * len(box_ids))
    if config.use_slots:
        if "free_slots" not in places:
            places["free_slots"] = _free_slots(positions, yaws, box_xyz, box_yaw, config, occupied)
        free_slots = places["free_slots"]
    else:
        if "pile_tops" not in places:
            places["pile_tops"] = _pile_tops_m(positions, layers, box_xyz, box_yaw, config)
        pile_tops = places["pile_tops"]

    picks, unsolvable = [], []

    def place(k):
        index = int(real[k])
        if not graspable[k]:
            unsolvable.append(working.unsolvable_entry(k, ids, positions, box_ids, cube_box))
            return None
        b = int(cube_box[index])
        if config.use_slots:
            if not free_slots[b]:
                unsolvable.append(working.unsolvable_entry(k, ids, positions, box_ids, cube_box,
                                                           REASON_BOX_FULL))
                return None
            slot, level, place_xy = _take_place(free_slots[b], config)
            place_z = box_xyz[b, 2] + (level + 0.5) * size_m
            turn = wrap_angle_rad(box_yaw[b] - yaws[index], 0.5 * np.pi)
        else:
            slot = None
            place_xy = box_xyz[b, :2]
            place_z = pile_tops[b] + pile_counts[b] * size_m + 0.5 * size_m
            turn = 0.0
        pile_counts[b] += 1
        finger = float(working.finger_yaw[k])
        picks.append(dict(
            detection_index=index, marker_id=int(ids[index]), position_m=_xyz(positions[index]),
            yaw_rad=float(yaws[index]), layer=working.layer,
            grasp_axis=GRASP_AXIS_Y if working.axis_is_y[k] else GRASP_AXIS_X,
            finger_yaw_rad=finger, box_marker_id=box_ids[b], slot_index=slot,
            place_position_m=(float(place_xy[0]), float(place_xy[1]), float(place_z)),
            place_finger_yaw_rad=finger + float(turn)))
        return picks[-1]["place_position_m"][:2]

    if sequence is not None:
        for k in sequence:
            place(k)
    else:
        # Greedy nearest: unsolvable (ungraspable) cubes are listed first, in detection order;
        # then repeatedly the cube nearest to where the robot is (ties: marker id, index).
        for k in np.flatnonzero(unsorted_real & ~graspable):
            place(int(k))
        candidates = np.flatnonzero(graspable)
        # Ties on the distance (to 1e-9 m) go by rank: marker id, then detection index.
        rank = np.empty(candidates.size, dtype=np.int64)
        rank[np.lexsort((real[candidates], ids[real[candidates]]))] = np.arange(candidates.size)
        candidate_x = positions[real[candidates], 0]
        candidate_y = positions[real[candidates], 1]
        alive = np.ones(candidates.size, dtype=bool)
        here_x, here_y = robot_xy
        for _ in range(candidates.size):
            distance_q = np.rint(np.hypot(candidate_x - here_x, candidate_y - here_y)
                                 / _ROW_SUM_RESOLUTION_M).astype(np.int64)
            key = np.where(alive, distance_q * candidates.size + rank, np.iinfo(np.int64).max)
            best = int(np.argmin(key))
            alive[best] = False
            placed_xy = place(int(candidates[best]))
            if placed_xy is not None:
                here_x, here_y = float(placed_xy[0]), float(placed_xy[1])

    full_boxes = ()
    if config.use_slots:
        full_boxes = tuple(box_ids[b] for b in range(len(box_ids)) if not free_slots[b])
    return picks, unsolvable, full_boxes


def _with_transfer_heights(picks, ids, positions, layers, virtual, box_xyz, box_index_of_id,
                           highest_initial_layer, config):
    """:class:`Pick` objects from the pick fields, with ``transfer_height_m`` filled in (the seed
    rule or collision-aware)."""
    if not picks:
        return []
    size_m = config.cube_size_m
    half_m = 0.5 * size_m
    clearance_m = config.transfer_clearance_m
    if not config.collision_aware_transfer:
        height_m = (highest_initial_layer + 1) * size_m + clearance_m + half_m
        return [Pick(**p, transfer_height_m=float(height_m)) for p in picks]

    n_picks = len(picks)
    start = np.array([p["position_m"][:2] for p in picks])
    end = np.array([p["place_position_m"][:2] for p in picks])
    own_top = np.array([max(p["position_m"][2] + half_m, (p["layer"] + 1) * size_m)
                        for p in picks])
    carried_radius_m = half_m * math.sqrt(2.0)
    margin_m = config.corridor_margin_m
    top_m = own_top.copy()

    # Detected cubes (the carried one excluded; cubes picked earlier count as still standing).
    cube_top = np.maximum(positions[:, 2] + half_m, (layers + 1) * size_m)
    carried = np.array([p["detection_index"] for p in picks])
    top_m = np.maximum(top_m, _highest_in_corridor_m(
        positions[:, :2], cube_top, start, end, 2.0 * carried_radius_m + margin_m, carried))
    if virtual:
        v_xy = np.array([v.position_m[:2] for v in virtual])
        v_top = np.array([(v.layer + 1) * size_m for v in virtual])
        top_m = np.maximum(top_m, _highest_in_corridor_m(
            v_xy, v_top, start, end, 2.0 * carried_radius_m + margin_m))

    # Boxes: their walls, raised by the cubes this plan places in them before pick p (with
    # slots one cube above the floor, in the seed's piles the pile's estimated top).
    box_radius_m = 0.5 * math.hypot(*config.box_inner_size_m)
    target = [box_index_of_id[p["box_marker_id"]] for p in picks]
    placed_top = [p["place_position_m"][2] + half_m for p in picks]
    box_top = np.empty((n_picks, box_xyz.shape[0]))
    running_top = box_xyz[:, 2] + config.box_wall_height_m
    for k in range(n_picks):
        box_top[k] = running_top
        running_top[target[k]] = max(running_top[target[k]], placed_top[k])
    top_m = np.maximum(top_m, _highest_in_corridor_m(
        box_xyz[:, :2], box_top, start, end, box_radius_m + carried_radius_m + margin_m))

    heights = top_m + clearance_m + half_m
    return [Pick(**p, transfer_height_m=float(h)) for p, h in zip(picks, heights)]


# Picks per chunk in _highest_in_corridor_m: bounds its temporary arrays to chunk x obstacles.
_CORRIDOR_CHUNK_PICKS = 256


def _highest_in_corridor_m(obstacle_xy_m, obstacle_top_m, start_xy_m, end_xy_m, reach_m,
                           exclude=None) -> np.ndarray:
    """Per pick p: the highest top among the obstacles whose centre lies closer than
    ``reach_m`` to the segment start[p] -> end[p]; -inf when none. ``obstacle_top_m`` is (m,) or,
    when it differs per pick, (p, m). ``exclude[p]``: an obstacle index to ignore for pick p."""
    n_picks = start_xy_m.shape[0]
    highest = np.full(n_picks, -np.inf)
    if obstacle_xy_m.shape[0] == 0:
        return highest
    tops = np.asarray(obstacle_top_m, dtype=float)
    for first in range(0, n_picks, _CORRIDOR_CHUNK_PICKS):
        rows = slice(first, min(n_picks, first + _CORRIDOR_CHUNK_PICKS))
        reach = point_segment_distance_m(obstacle_xy_m, start_xy_m[rows], end_xy_m[rows]) < reach_m
        if exclude is not None:
            reach[np.arange(reach.shape[0]), exclude[rows]] = False
        chunk_tops = tops[rows] if tops.ndim == 2 else tops[None, :]
        highest[rows] = np.where(reach, chunk_tops, -np.inf).max(axis=1)
    return highest
