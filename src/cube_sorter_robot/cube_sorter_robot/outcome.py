"""Judge a run from the simulator's ground truth (final_state.json), never from what nodes believe.

A cube is *in* a box when its footprint lies inside the box's inner area (the centre inside the
inner area shrunk by half a cube, with 2 mm of tolerance, in the box's own frame) and its centre
is lower than the walls plus one and a half cubes (piles inside a box count). A cube is *lost* when it fell off the table or below it. The run succeeds when every cube
that was reachable at the start ends in a box, and all cubes of one id share one box.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path


from .scene import Scene, TABLE_X_RANGE_M, TABLE_Y_RANGE_M

INSIDE_TOLERANCE_M = 0.002


@dataclass(frozen=True)
class CubeOutcome:
    name: str
    marker_id: int
    reachable: bool
    box: int | None          # the box it ends in, None when in none
    lost: bool
    position_m: tuple[float, float, float]


@dataclass(frozen=True)
class Verdict:
    cubes: tuple[CubeOutcome, ...]
    success: bool
    sorted_count: int
    reachable_count: int
    misplaced: int           # in a box, but not sharing it with the other cubes of its id
    lost: int
    unsorted_reachable: tuple[str, ...]
    message: str

    def to_dict(self) -> dict:
        return {"success": self.success, "sorted": self.sorted_count, "reachable": self.reachable_count,
                "total": len(self.cubes), "misplaced": self.misplaced, "lost": self.lost,
                "unsorted_reachable": list(self.unsorted_reachable), "message": self.message,
                "cubes": [{"name": c.name, "marker_id": c.marker_id, "reachable": c.reachable, "box": c.box,
                           "lost": c.lost, "position": list(c.position_m)} for c in self.cubes]}


def box_containing(doc_boxes: list[dict], position, cube_size_m: float, wall_height_m: float) -> int | None:
    x, y, z = position
    for b in doc_boxes:
        bx, by = b["position"][0], b["position"][1]
        yaw = float(b["yaw"])
        c, s = math.cos(yaw), math.sin(yaw)
        lx = c * (x - bx) + s * (y - by)
        ly = -s * (x - bx) + c * (y - by)
        hx = b["inner_size"][0] / 2 - cube_size_m / 2 + INSIDE_TOLERANCE_M
        hy = b["inner_size"][1] / 2 - cube_size_m / 2 + INSIDE_TOLERANCE_M
        if abs(lx) <= hx and abs(ly) <= hy and z < wall_height_m + 1.5 * cube_size_m:
            return int(b["marker_id"])
    return None


def reachable_at_start(scene: Scene, kinematics=None) -> dict[str, bool]:
    """Whether the arm can grasp each cube where the scene puts it (tool down, either finger yaw)."""
    from .kinematics import CrsKinematics

    kin = kinematics or CrsKinematics()
    out = {}
    for cube in scene.cubes:
        centre = scene.cube_center(cube)
        ok = False
        for yaw in (cube.yaw_rad, cube.yaw_rad + math.pi / 2):
            for flip in (0.0, math.pi):
                if kin.reachable_down(float(centre[0]), float(centre[1]), float(centre[2]), yaw + flip):
                    ok = True
                    break
            if ok:
                break
        out[cube.name] = ok
    return out


def judge(scene: Scene, final_state: dict, reachable: dict[str, bool] | None = None) -> Verdict:
    reachable = reachable if reachable is not None else reachable_at_start(scene)
    outcomes = []
    for c in final_state["cubes"]:
        pos = tuple(float(v) for v in c["position"])
        box = box_containing(final_state["boxes"], pos, scene.cube_size_m, scene.box_wall_height_m)
        lost = (pos[2] < -0.01 or not (TABLE_X_RANGE_M[0] <= pos[0] <= TABLE_X_RANGE_M[1])
                or not (TABLE_Y_RANGE_M[0] <= pos[1] <= TABLE_Y_RANGE_M[1]))
        outcomes.append(CubeOutcome(c["name"], int(c["marker_id"]), bool(reachable.get(c["name"], True)),
                                    box, lost, pos))
    boxes_of_id: dict[int, set] = {}
    for o in outcomes:
        if o.box is not None:
            boxes_of_id.setdefault(o.marker_id, set()).add(o.box)
    # an id spread over several boxes: every cube outside its id's most common box is misplaced
    main_box = {}
    for marker_id in boxes_of_id:
        counts = {}
        for o in outcomes:
            if o.marker_id == marker_id and o.box is not None:
                counts[o.box] = counts.get(o.box, 0) + 1
        main_box[marker_id] = max(sorted(counts), key=lambda b: counts[b])
    misplaced = sum(1 for o in outcomes if o.box is not None and o.box != main_box[o.marker_id])
    # two ids in one box is allowed only when there are more ids than boxes
    ids = sorted({o.marker_id for o in outcomes})
    n_boxes = len(final_state["boxes"])
    shared = {}
    for marker_id, b in main_box.items():
        shared.setdefault(b, []).append(marker_id)
    sharing_problem = len(ids) <= n_boxes and any(len(v) > 1 for v in shared.values())
    sorted_ok = [o for o in outcomes if o.box is not None and o.box == main_box[o.marker_id]]
    unsorted_reachable = tuple(o.name for o in outcomes if o.reachable and o not in sorted_ok)
    lost = sum(o.lost for o in outcomes)
    success = not unsorted_reachable and misplaced == 0 and not sharing_problem
    reach_n = sum(o.reachable for o in outcomes)
    if success:
        msg = f"all {reach_n} reachable cubes are in their boxes ({len(outcomes) - reach_n} out of reach)"
    else:
        parts = []
        if unsorted_reachable:
            parts.append(f"{len(unsorted_reachable)} reachable cubes not in their box: {', '.join(unsorted_reachable)}")
        if misplaced:
            parts.append(f"{misplaced} cubes in another box than the rest of their id")
        if sharing_problem:
            parts.append("two ids share a box although there are enough boxes")
        msg = "; ".join(parts)
    return Verdict(tuple(outcomes), success, len(sorted_ok), reach_n, misplaced, lost, unsorted_reachable, msg)


def judge_files(scene: Scene, final_state_path: str | Path) -> Verdict:
    doc = json.loads(Path(final_state_path).read_text(encoding="utf-8"))
    return judge(scene, doc)
