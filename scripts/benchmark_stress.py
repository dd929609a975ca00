"""The stress set of scripts/benchmark.sh (``--stress N [--seed S]``): N random scenes of the stress
profile (cube_sorter_robot.scene.stress_scene: 5-40 cubes, 2-6 ids, towers to 12 layers, stacks
beside box walls, dense patches, boxes at odd yaws), scene i drawn with seed S + i, each run
through the main job (scripts/sort_cubes.sh) one after the other and judged from the simulator's
ground truth (final_state.json) as the benchmark judges.

Why a scene failed is told by reason classes taken from what the run wrote, not from its logs:
verdict.json's ending (time-out, node died, coordinator error), the ground truth (cubes lost,
misplaced) and, for each reachable cube left unsorted, the outcome and reason kind of its record
in run_report.json (cube_sorter_planner.cube_ledger's Reason; for "never pickable", the
planner's reason, e.g. mixed_neighbours: no grasp fits); a cube without a record is "under a
cube left" when an unsorted cube stood on it, else "never seen". Writes OUT/stress.json (every figure,
the reasons cube by cube) and OUT/stress.md (the table and the summary), and prints both.
Loaded by scripts/benchmark.py; no rclpy.
"""
from __future__ import annotations

import json
import math
from collections import Counter
from pathlib import Path

#: Reason kinds of run_report.json (cube_ledger.Reason, lower case) -> failure class.
REASON_CLASSES = {
    "out_of_reach": "unreachable",
    "no_motion": "motion failed",
    "impossible_request": "impossible request",
    "blocked": "blocked by cubes",
    "parked": "parked, not sorted",
    "empty_grasp": "grasp failed",
    "stopped_short": "grasp failed",
    "still_in_place": "grasp failed",
    "never_pickable": "never pickable",
    "none": "left pending",
}
#: The planner's reasons for an unsolvable cube (planning.REASON_*), as "never pickable: <reason>"
#: in run_report.json -> failure class.
PLANNER_REASON_CLASSES = {
    "mixed_neighbours": "no grasp fits",
    "covered": "covered",
    "box_full": "box full",
    "motion_blocked": "blocked by cubes",
}
#: verdict.json's ending of a run that did not come to its end -> failure class.
ENDING_CLASSES = {"timeout": "time-out", "node_died": "node died", "error": "coordinator error",
                  "interrupted": "interrupted"}
#: Records of the same id this close (xy) to where the scene put a cube describe that cube [m].
SAME_CUBE_M = 0.02


def options_text(args: dict) -> str:
    """The stress options of a scene in a few words: "walls 2, dense 1, odd yaws" or "-"."""
    parts = []
    if args.get("near_walls"):
        parts.append(f"walls {args['near_walls']}")
    if args.get("dense"):
        parts.append(f"dense {args['dense']}")
    if args.get("odd_box_yaws"):
        parts.append("odd yaws")
    return ", ".join(parts) or "-"


def _load_json(path: Path):
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None


def cube_class(record: dict | None) -> str:
    """The failure class of one unsorted cube from its run_report.json record (None: no record)."""
    if record is None:
        return "never seen"
    if record.get("outcome") == "sorted":
        return "reported sorted, not in box"
    kind = str(record.get("reason_kind") or "none")
    if kind == "never_pickable":
        text = str(record.get("reason", ""))
        prefix = "never pickable: "
        code = text[len(prefix):].split(":", 1)[0].strip() if text.startswith(prefix) else ""
        return PLANNER_REASON_CLASSES.get(code, "never pickable")
    return REASON_CLASSES.get(kind, kind.replace("_", " "))


def _match_records(scene, report: dict | None) -> dict[str, dict | None]:
    """For each cube of the scene (by name) its run_report.json record, or None: a record of the
    same marker id first seen within SAME_CUBE_M (xy) of where the scene put the cube. The report
    holds no height, and a stack may hold one id twice: the camera sees a stack's top first, so
    the cubes are taken from the highest layer down, each getting the earliest record left."""
    records = list((report or {}).get("cubes", []))
    used: set[int] = set()
    out: dict[str, dict | None] = {}
    for cube in sorted(scene.cubes, key=lambda c: -c.layer):
        out[cube.name] = None
        for k, rec in enumerate(records):
            xy = rec.get("first_seen_xy") or [math.inf, math.inf]
            if k not in used and int(rec.get("marker_id", -1)) == cube.marker_id \
                    and math.hypot(xy[0] - cube.x_m, xy[1] - cube.y_m) < SAME_CUBE_M:
                used.add(k)
                out[cube.name] = rec
                break
    return out


def _under_unsorted(scene, name: str, unsorted: set[str]) -> bool:
    """Whether a cube left unsorted stood on this one at the start."""
    cube = scene.cube(name)
    return any(other.layer > cube.layer and other.name in unsorted
               and math.hypot(other.x_m - cube.x_m, other.y_m - cube.y_m) < SAME_CUBE_M
               for other in scene.cubes)


def failure_reasons(scene, run_dir: Path, row: dict) -> tuple[dict, list[dict]]:
    """Why the scene's run failed: {class: cubes (0 for a class of the whole run)} and, per
    unsorted reachable cube, its name, class and the report's reason text. ``row`` is the
    benchmark's summary of the run (summarize_run), with the judge's figures."""
    classes: Counter = Counter()
    cubes: list[dict] = []
    verdict = _load_json(run_dir / "verdict.json") or {}
    report = _load_json(run_dir / "run_report.json")
    ending = verdict.get("ending")
    if row.get("status") == "timeout":
        ending = "timeout"
    early = ENDING_CLASSES.get(ending) if ending else None
    if early is None and ending is None and row.get("status") != "finished":
        early = "no ground truth" if row.get("status") == "no final_state" else str(row.get("status"))
    if early:
        classes[early] += 0
    if row.get("lost"):
        classes["lost"] += int(row["lost"])
    if row.get("misplaced"):
        classes["misplaced"] += int(row["misplaced"])
    final = _load_json(run_dir / "final_state.json")
    if final is None:
        return dict(classes), cubes
    unsorted = list(row.get("unsorted_reachable") or [])
    records = _match_records(scene, report)
    lost = set(row.get("lost_cubes") or [])
    for name in unsorted:
        rec = records[name]
        kind = cube_class(rec)
        if rec is None and _under_unsorted(scene, name, set(unsorted)):
            kind = "under a cube left"
        if name in lost:
            kind = "lost"             # counted above, from the ground truth
        elif early and (rec is None or kind == "left pending"):
            kind = early              # merely waiting when the run was cut short
            classes[kind] += 1
        else:
            classes[kind] += 1
        cubes.append({"name": name, "class": kind,
                      "reason": "" if rec is None else str(rec.get("reason", ""))})
    return dict(classes), cubes


def stress_row(scene, args: dict, run_dir: Path, row: dict) -> dict:
    """One line of the stress table: the benchmark's row of the run plus seed, options, verdict
    and the failure classes."""
    classes, cubes = ({}, []) if row.get("success") else failure_reasons(scene, run_dir, row)
    return dict(row, seed=args["seed"], options=options_text(args), n_ids=args["n_ids"],
                n_boxes=args["n_boxes"], draw=args.get("draw", 0),
                verdict_word="SUCCESS" if row.get("success") else "FAILURE",
                reasons=classes, unsorted_cubes=cubes)


def reasons_text(classes: dict) -> str:
    """{class: cubes} as "time-out; no grasp fits x2"."""
    return "; ".join(k if n == 0 else f"{k} x{n}" for k, n in sorted(classes.items(),
                                                                     key=lambda kv: (-kv[1], kv[0]))) or "-"


def summary(rows: list[dict]) -> dict:
    """Success rate, cubes sorted and lost, and per failure class the scenes and cubes."""
    n = len(rows)
    ok = sum(bool(r.get("success")) for r in rows)
    per_class: dict[str, dict] = {}
    for r in rows:
        for k, cubes in (r.get("reasons") or {}).items():
            entry = per_class.setdefault(k, {"scenes": 0, "cubes": 0})
            entry["scenes"] += 1
            entry["cubes"] += int(cubes)

    def total(key):
        return sum(int(r.get(key) or 0) for r in rows)
    return {"scenes": n, "scenes_success": ok, "success_rate": ok / n if n else None,
            "cubes": total("cubes"), "reachable": total("reachable"), "sorted": total("sorted"),
            "lost": total("lost"), "misplaced": total("misplaced"),
            "wall_s": sum(float(r.get("wall_s") or 0.0) for r in rows),
            "failure_classes": dict(sorted(per_class.items(),
                                           key=lambda kv: (-kv[1]["scenes"], kv[0])))}


HEADER = ["seed", "cubes", "layers", "ids", "boxes", "options", "sorted/reachable (total)", "lost",
          "verdict", "wall s", "failure reasons"]


def table(rows: list[dict]) -> str:
    """The per-scene table, markdown."""
    def na(v):
        return "n/a" if v is None else str(v)
    lines = ["| " + " | ".join(HEADER) + " |", "|" + "---|" * len(HEADER)]
    for r in rows:
        wall = r.get("wall_s")
        lines.append("| " + " | ".join([
            str(r["seed"]), str(r["cubes"]), str(r["max_layers"]), str(r["n_ids"]), str(r["n_boxes"]),
            r["options"], f"{r.get('sorted') or 0}/{na(r.get('reachable'))} ({r['cubes']})",
            na(r.get("lost")), r["verdict_word"], "n/a" if wall is None else f"{wall:.0f}",
            reasons_text(r.get("reasons") or {})]) + " |")
    return "\n".join(lines)


def summary_text(s: dict) -> str:
    """The summary, markdown lines."""
    rate = "n/a" if s["success_rate"] is None else f"{100 * s['success_rate']:.0f} %"
    lines = [f"- scenes fully sorted: {s['scenes_success']}/{s['scenes']} ({rate})",
             f"- cubes sorted: {s['sorted']}/{s['reachable']} reachable ({s['cubes']} in all), "
             f"lost {s['lost']}, misplaced {s['misplaced']}",
             f"- wall time: {s['wall_s']:.0f} s"]
    if s["failure_classes"]:
        lines += ["", "| failure class | scenes | cubes |", "|---|---|---|"]
        lines += [f"| {k} | {v['scenes']} | {v['cubes']} |" for k, v in s["failure_classes"].items()]
    else:
        lines.append("- failure classes: none")
    return "\n".join(lines)


def markdown(result: dict) -> str:
    return "\n".join([
        f"# Stress set: {result['summary']['scenes']} scenes from seed {result['first_seed']}", "",
        f"- date: {result['date']}", f"- command: `{result['command']}`",
        f"- commit: {result.get('commit') or 'n/a'}", "",
        "Judged from the simulator's ground truth (final_state.json); sorted/reachable counts the "
        "cubes in their box against those reachable at the start. Failure reasons: the run's "
        "ending (verdict.json), cubes lost or misplaced (ground truth), and for each reachable "
        "cube left unsorted the class of its outcome in run_report.json (a class with no count is "
        "the run's own ending).", "",
        table(result["rows"]), "", "## Summary", "", summary_text(result["summary"]), ""])
