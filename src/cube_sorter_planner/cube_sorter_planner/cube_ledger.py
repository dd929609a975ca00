"""Which physical cube is which, and what happened to each (no rclpy).

The camera sees markers, not cubes: from one photo to the next a cube is recognised by its
marker id and where it was first seen (a stack holds cubes of one id at one xy, so position and
height tell them apart). The ledger keeps one ``CubeRecord`` per physical cube with its
``Outcome`` and a ``Reason``, and the rules that move a record from one outcome to another:
attempts, blocks, parks, pushes and the cubes fed back to the planner to plan around.
"""
from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field

#: A cube of the same id within this distance (xy, and in z) of a record is the same cube [m].
SAME_CUBE_M = 0.02
#: Attempts at one cube (grasps that closed on nothing, or left it in place) before it fails.
MAX_ATTEMPTS = 2
#: A cube blocked by others this many times (with cubes placed in between) is skipped for good.
MAX_BLOCKS = 10
#: Pushes of one cube (no grasp fits it: its neighbours leave no room for a finger) at most.
MAX_PUSHES = 2


class Outcome(enum.Enum):
    PENDING = "pending"      # still to sort (again)
    SORTED = "sorted"        # placed in its box
    SKIPPED = "skipped"      # reported and left: out of reach, no motion, never pickable
    FAILED = "failed"        # tried MAX_ATTEMPTS times without success
    BLOCKED = "blocked"      # other cubes are in the way of every motion: planned around for now


class Reason(enum.Enum):
    """Why a cube is not sorted (or was sorted late): the kind, for counting; the text says more."""

    NONE = ""
    OUT_OF_REACH = "out of reach"
    NO_MOTION = "no motion"
    IMPOSSIBLE_REQUEST = "impossible request"
    BLOCKED = "blocked by other cubes"
    PARKED = "parked"
    PUSHED = "pushed"
    EMPTY_GRASP = "the grasp closed on nothing"
    STOPPED_SHORT = "the descent stopped short of the grasp"
    STILL_IN_PLACE = "still in place"
    NEVER_PICKABLE = "never pickable"


@dataclass
class CubeRecord:
    """What happened to one physical cube (identified by id and where it was first seen)."""

    marker_id: int
    first_xy_m: tuple[float, float]
    first_z_m: float = 0.0
    attempts: int = 0
    outcome: Outcome = Outcome.PENDING
    reason: Reason = Reason.NONE
    detail: str = ""                  # the reason in words, for people
    blocks: int = 0                   # times its motion was found blocked by other cubes
    parks: int = 0                    # times it was set down on the table for later
    pushes: int = 0                   # times the closed fingers pushed it to make room for a grasp
    push: str = ""                    # the last push, in words
    no_push_among: bytes = b""         # the cubes (rounded centres) among which no push was found
    box: int = -1
    grasp: str = ""                   # how its last planned grasp was made (the axis; tilt or narrow opening)
    times: dict = field(default_factory=dict)   # phase -> [sim s, wall s]

    def stands_at(self, xyz_m) -> bool:
        """Where this record says the cube is (within SAME_CUBE_M), whatever its id."""
        return (abs(xyz_m[2] - self.first_z_m) < SAME_CUBE_M
                and math.hypot(xyz_m[0] - self.first_xy_m[0], xyz_m[1] - self.first_xy_m[1]) < SAME_CUBE_M)

    def matches(self, marker_id: int, xyz_m) -> bool:
        """The same physical cube: same id, same place (a stack holds cubes of one id at one xy)."""
        return marker_id == self.marker_id and self.stands_at(xyz_m)

    def mark(self, outcome: Outcome, reason: Reason = Reason.NONE, detail: str = "") -> None:
        self.outcome, self.reason, self.detail = outcome, reason, detail

    @property
    def done(self) -> bool:
        """Nothing more will be tried with it (sorted, skipped, failed)."""
        return self.outcome in (Outcome.SORTED, Outcome.SKIPPED, Outcome.FAILED)

    # the report's words (run_report.json): outcome and reason as text
    @property
    def outcome_name(self) -> str:
        return self.outcome.value

    @property
    def reason_text(self) -> str:
        if self.reason is Reason.NONE:
            return self.detail
        return f"{self.reason.value}: {self.detail}" if self.detail else self.reason.value


class CubeLedger:
    """Every cube seen so far, and the ones blocked for now."""

    def __init__(self) -> None:
        self.cubes: list[CubeRecord] = []
        self.blocked: list[tuple[CubeRecord, tuple[float, float, float]]] = []

    def find(self, marker_id: int, xyz_m) -> CubeRecord | None:
        return next((c for c in self.cubes if c.matches(marker_id, xyz_m)), None)

    def get(self, marker_id: int, xyz_m) -> CubeRecord:
        """The record of this cube, a new one when it was not seen before."""
        rec = self.find(marker_id, xyz_m)
        if rec is None:
            rec = CubeRecord(int(marker_id), (float(xyz_m[0]), float(xyz_m[1])), float(xyz_m[2]))
            self.cubes.append(rec)
        return rec

    def seen(self, cubes) -> None:
        """A photo saw these cubes ((marker id, (x, y, z)) of its picks and real unsolvable cubes):
        new ones get a record; one recorded as sorted is still where it was picked, so the last
        attempt did not move it."""
        for marker_id, xyz in cubes:
            rec = self.find(marker_id, xyz)
            if rec is None:
                self.get(marker_id, xyz)
            elif rec.outcome is Outcome.SORTED:
                rec.mark(Outcome.PENDING, Reason.STILL_IN_PLACE, "was still in place at the next photo")

    def excluded(self, marker_id: int, xyz_m) -> bool:
        """Not to be picked now: skipped, failed, or blocked until a cube has moved."""
        rec = self.find(marker_id, xyz_m)
        return rec is not None and rec.outcome in (Outcome.SKIPPED, Outcome.FAILED, Outcome.BLOCKED)

    def block(self, rec: CubeRecord, xyz_m, detail: str) -> None:
        """Other cubes are in the way of every motion for ``rec``: it is planned around until a
        cube has moved (the caller counts ``rec.blocks`` and keeps it under MAX_BLOCKS)."""
        rec.mark(Outcome.BLOCKED, Reason.BLOCKED, detail)
        self.blocked.append((rec, tuple(float(v) for v in xyz_m)))

    def unblock(self) -> bool:
        """A cube was placed: what blocked the others may have gone; they are tried again.
        True when the blocked set changed (the planner must be told)."""
        if not self.blocked:
            return False
        for rec, _ in self.blocked:
            if rec.outcome is Outcome.BLOCKED:
                rec.mark(Outcome.PENDING)
        self.blocked = []
        return True

    def moved(self, from_xyz_m, to_xyz_m) -> None:
        """A cube was pushed from ``from_xyz_m`` to (about) ``to_xyz_m``: the record of the one that
        stood there (any id) is where it went now."""
        for c in self.cubes:
            if c.stands_at(from_xyz_m):
                c.first_xy_m, c.first_z_m = (float(to_xyz_m[0]), float(to_xyz_m[1])), float(to_xyz_m[2])
                return

    def planned_around(self) -> list[tuple[float, float, float]]:
        """Where the planner must plan around (coordinator/blocked_cubes): the cubes blocked for
        now, and for good the ones skipped or failed where they stand, so that one cube without
        a motion never ends the run while other stacks and the cubes below wait."""
        given_up = [(c.first_xy_m[0], c.first_xy_m[1], c.first_z_m) for c in self.cubes
                    if c.outcome in (Outcome.SKIPPED, Outcome.FAILED)]
        return [xyz for _, xyz in self.blocked] + given_up

    def give_up_pending(self, unsolvable) -> None:
        """The run ends: every cube still pending or blocked is skipped, with the planner's reason
        where an unsolvable cube of the last pick list is it (``unsolvable``: (marker id,
        (x, y, z), reason) of the real ones)."""
        for c in self.cubes:
            if c.outcome not in (Outcome.PENDING, Outcome.BLOCKED):
                continue
            why = next((r for mid, xyz, r in unsolvable if c.matches(mid, xyz)), "")
            c.mark(Outcome.SKIPPED, Reason.NEVER_PICKABLE, why or c.reason_text or "not in the last pick list")

    def count(self, *outcomes: Outcome) -> int:
        return sum(c.outcome in outcomes for c in self.cubes)

    def left(self) -> list[CubeRecord]:
        return [c for c in self.cubes if c.outcome in (Outcome.PENDING, Outcome.BLOCKED)]
