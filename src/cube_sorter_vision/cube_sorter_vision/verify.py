"""The seed's calibration checks (spec Vision 3, seed II.C) as plain computations. No rclpy.

Shared by ``ros2 run cube_sorter_vision verify_calibration --live`` (a running cell, through
the ROS graph) and ``scripts/verify_calibration.py`` (in-process MuJoCo, the benchmark).

The checks
    A  *Where the robot put it.* The robot puts one cube down at free places of a grid
       (``Grid``, ``free_places``); the commanded place (the cube's centre and yaw as the
       robot set it down) is the reference, the camera's measurement is compared with it
       (``PlaceCheck``): the error in the table plane, in height and in yaw.
    B  *A known relative motion.* Between consecutive measured places the measured
       displacement (dx, dy, dyaw) against the commanded one (``relative_checks``): a scale
       or rotation error of the camera pose shows here even where a constant offset would
       hide it in A (a cube held off-centre along the finger pads keeps its offset from place
       to place).
    C  *Known distances.* The distance between every pair of cubes in one photo against the
       same pair in a reference (``match_cubes``, ``distance_checks``): a truth file
       (``load_reference_cubes``: a scene file or any YAML with the same ``cubes`` list), or
       in simulation the simulator's poses, against which every detected cube is compared
       too (``Verification.sim_matches``).
The marker detector publishes a cube's centre on its layer's plane (z is discretised), so the
height of check A is measured again from the marker's apparent size (``marker_top_height_m``),
which is what the detector discretises.

``Verification`` collects the results; ``rows``/``table`` summarise them (mean and max of the
absolute errors, mm and deg), ``to_dict`` is the report, ``write_report`` writes it
atomically as JSON or YAML.

Units: metres and radians, base_link (z up, the table top at z = 0); the report and the table
in millimetres and degrees (the names say which).
"""
from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np

from cube_sorter_robot.free_space import clear_points, polar_grid
from cube_sorter_robot.transforms import wrap_angle_incl_pi

from .detection import fit_square
from .marker_corners import UNIT_SQUARE, unit_depth_points

#: What a place keeps clear of by default: other cubes' centres [m] (a cube and the open
#: fingers beside it) and box centres [m] (a box's half diagonal, its marker tab and a cube).
CUBE_CLEARANCE_M = 0.08
BOX_CLEARANCE_M = 0.16


# =========================================================================== data
@dataclass(frozen=True)
class CubePose:
    """A cube: its centre ``position_m`` (x, y, z) [m] in base_link, its yaw [rad] about base
    z (the x axis of the marker on its top face), its marker id and an optional name."""

    marker_id: int
    position_m: tuple[float, float, float]
    yaw_rad: float = 0.0
    name: str = ""

    def __post_init__(self) -> None:
        try:
            xyz = tuple(float(v) for v in self.position_m)
        except (TypeError, ValueError):
            xyz = ()
        if len(xyz) != 3 or not all(math.isfinite(v) for v in xyz) or not math.isfinite(float(self.yaw_rad)):
            raise ValueError(f"CubePose of marker {self.marker_id}: position must be three finite numbers [m] "
                             f"and the yaw finite, got {self.position_m!r}, {self.yaw_rad!r}")
        object.__setattr__(self, "position_m", xyz)
        object.__setattr__(self, "yaw_rad", float(self.yaw_rad))
        object.__setattr__(self, "marker_id", int(self.marker_id))

    @property
    def xyz(self) -> np.ndarray:
        return np.array(self.position_m)

    def to_dict(self) -> dict:
        doc = {"marker_id": self.marker_id, "position_m": [round(v, 6) for v in self.position_m],
               "yaw_deg": round(math.degrees(self.yaw_rad), 4)}
        if self.name:
            doc["name"] = self.name
        return doc


@dataclass(frozen=True)
class Grid:
    """Candidate places on the table: radii ``r_min_m .. r_max_m`` in steps of ``r_step_m``
    from the base axis and azimuths ``az_min_deg .. az_max_deg`` in steps of ``az_step_deg``
    (x forward, both ends included)."""

    r_min_m: float
    r_max_m: float
    r_step_m: float
    az_min_deg: float
    az_max_deg: float
    az_step_deg: float

    def __post_init__(self) -> None:
        values = (self.r_min_m, self.r_max_m, self.r_step_m, self.az_min_deg, self.az_max_deg, self.az_step_deg)
        if not all(isinstance(v, (int, float)) and math.isfinite(v) for v in values):
            raise ValueError(f"grid: six finite numbers wanted, got {values}")
        if not 0.0 < self.r_min_m <= self.r_max_m:
            raise ValueError(f"grid: radii must satisfy 0 < r_min <= r_max, got {self.r_min_m} .. {self.r_max_m} m")
        if not -180.0 <= self.az_min_deg <= self.az_max_deg <= 180.0:
            raise ValueError(f"grid: azimuths must satisfy -180 <= az_min <= az_max <= 180, got "
                             f"{self.az_min_deg} .. {self.az_max_deg} deg")
        if self.r_step_m <= 0.0 or self.az_step_deg <= 0.0:
            raise ValueError(f"grid: steps must be > 0, got {self.r_step_m} m and {self.az_step_deg} deg")

    def points_m(self) -> np.ndarray:
        """The grid's places, shape (N, 2) [m], radius by radius, azimuth ascending."""
        return polar_grid(np.arange(self.r_min_m, self.r_max_m + 1e-9, self.r_step_m),
                          np.arange(self.az_min_deg, self.az_max_deg + 1e-9, self.az_step_deg))

    def describe(self) -> str:
        return (f"r {self.r_min_m:g}..{self.r_max_m:g} m step {self.r_step_m:g}, azimuth "
                f"{self.az_min_deg:g}..{self.az_max_deg:g} deg step {self.az_step_deg:g}")


#: In reach with the tool pointing down (0.33 .. 0.62 m, spec "The workspace region") and in
#: front of the robot, where the camera sees the table.
DEFAULT_GRID = Grid(0.40, 0.55, 0.05, -40.0, 40.0, 10.0)


def free_places(grid: Grid, occupied_xy_m, box_xy_m, start_xy_m, cube_clearance_m: float = CUBE_CLEARANCE_M,
                box_clearance_m: float = BOX_CLEARANCE_M) -> list[tuple[float, float]]:
    """The grid's places at least ``cube_clearance_m`` from every occupied xy (every cube seen,
    the one to move included: its start stays free to put it back) and ``box_clearance_m``
    from every box centre, in spread order: first the one nearest ``start_xy_m`` (a short
    first move), then each time the one farthest from all listed before (the relative motions
    of check B then differ in length and direction); ties go to the earlier grid place.

    Args:
        occupied_xy_m, box_xy_m: array-like, shape (N, 2) [m] (N may be 0).
        start_xy_m: (x, y) [m] of the cube to move.
    """
    free = clear_points(grid.points_m(), occupied_xy_m, cube_clearance_m, box_xy_m, box_clearance_m)
    if len(free) == 0:
        return []
    order = [int(np.argmin(np.hypot(*(free - np.asarray(start_xy_m, dtype=float)).T)))]
    nearest = np.hypot(*(free - free[order[0]]).T)
    while len(order) < len(free):
        nearest[order] = -1.0
        nxt = int(np.argmax(nearest))
        order.append(nxt)
        nearest = np.minimum(nearest, np.hypot(*(free - free[nxt]).T))
    return [(float(free[i][0]), float(free[i][1])) for i in order]


def place_yaw_rad(start_yaw_rad: float, index: int, turn_rad: float) -> float:
    """The yaw to put the cube down with at place ``index`` (0, 1, ...): its first yaw turned
    by +turn, -turn, +turn, ... (check A sees the yaw, check B turns of 2 * turn)."""
    return wrap_angle_incl_pi(start_yaw_rad + (turn_rad if index % 2 == 0 else -turn_rad))


# =========================================================================== measurements
def marker_top_height_m(corners_px, K, D, T_base_camera, marker_size_m: float) -> float:
    """The height [m] of a horizontal marker from its apparent size: the rays through its four
    (undistorted) corners meet any horizontal plane in a square whose side grows with the
    depth below the camera, so the known side fixes the plane (what the detector computes
    before it rounds the height to a layer).

    Args:
        corners_px: shape (4, 2) (or the 8 numbers of a Marker message), OpenCV ArUco order.
        K, D: the camera matrix (3, 3) and the distortion coefficients of the frame.
        T_base_camera: shape (4, 4), camera_optical_frame in base_link.

    Raises:
        ValueError: a ray does not point down, or the corners do not form a square.
    """
    T = np.asarray(T_base_camera, dtype=float)
    q = unit_depth_points(np.asarray(corners_px, dtype=float).reshape(4, 2), np.asarray(K, float),
                          np.asarray(D, float).ravel(), T[:3, :3])
    if q is None:
        raise ValueError("a corner ray does not point down to the table: is T_base_camera the camera's pose?")
    _, scale, _, _ = fit_square(q, UNIT_SQUARE)
    if not scale > 0.0:
        raise ValueError("the marker corners do not form a square")
    return float(T[2, 3] - marker_size_m / scale)


def commanded_yaw_rad(cube_yaw_rad: float, T_base_tcp_grasp, T_base_tcp_release) -> float:
    """The yaw [rad] the robot puts a cube down with: the finger yaw (TCP x about base z) at
    the release plus the angle between the cube and the fingers at the grasp, rounded to a
    quarter turn (the pads square the cube up: only which face they hold is taken from
    ``cube_yaw_rad``, the measurement). ``T_base_tcp_*``: shape (4, 4), forward kinematics of
    the planned grasp and release configurations."""
    def finger_yaw(T) -> float:
        T = np.asarray(T, dtype=float)
        return math.atan2(T[1, 0], T[0, 0])

    quarter = 0.5 * math.pi
    face = round(wrap_angle_incl_pi(cube_yaw_rad - finger_yaw(T_base_tcp_grasp)) / quarter) * quarter
    return wrap_angle_incl_pi(finger_yaw(T_base_tcp_release) + face)


def _xy_between(a: CubePose | None, b: CubePose | None) -> float | None:
    """The distance [m] in the table plane between two cubes; None when one is missing."""
    return None if a is None or b is None else float(np.hypot(*(a.xyz[:2] - b.xyz[:2])))


@dataclass(frozen=True)
class PlaceCheck:
    """Check A at one place: the ``commanded`` cube pose (where the robot put it) and the
    ``measured`` one (None: not seen), optionally ``measured_z_from_size_m`` (the cube centre's
    height from its marker's apparent size) and ``truth`` (the simulator's pose)."""

    index: int
    commanded: CubePose
    measured: CubePose | None
    measured_z_from_size_m: float | None = None
    truth: CubePose | None = None
    note: str = ""

    @property
    def error_xy_m(self) -> float | None:
        return _xy_between(self.measured, self.commanded)

    @property
    def error_z_m(self) -> float | None:
        """Height from the marker's size minus the commanded height (signed); None unmeasured."""
        if self.measured is None or self.measured_z_from_size_m is None:
            return None
        return float(self.measured_z_from_size_m - self.commanded.position_m[2])

    @property
    def error_z_published_m(self) -> float | None:
        """The published centre's height minus the commanded one: 0 or whole layers (the
        detector rounds it to a layer)."""
        return None if self.measured is None else float(self.measured.position_m[2] - self.commanded.position_m[2])

    @property
    def error_yaw_rad(self) -> float | None:
        return None if self.measured is None else wrap_angle_incl_pi(self.measured.yaw_rad - self.commanded.yaw_rad)

    @property
    def landing_error_xy_m(self) -> float | None:
        """Where the simulator has the cube against the commanded place (how it landed)."""
        return _xy_between(self.truth, self.commanded)

    @property
    def truth_error_xy_m(self) -> float | None:
        """The measurement against the simulator's pose (the detection alone)."""
        return _xy_between(self.measured, self.truth)

    def to_dict(self) -> dict:
        doc = {"index": self.index, "commanded": self.commanded.to_dict(),
               "measured": self.measured.to_dict() if self.measured is not None else None}
        if self.measured_z_from_size_m is not None:
            doc["measured_z_from_marker_size_m"] = round(self.measured_z_from_size_m, 6)
        for key, value in (("error_xy_mm", self.error_xy_m), ("error_z_mm", self.error_z_m),
                           ("error_z_published_mm", self.error_z_published_m),
                           ("landing_error_xy_mm", self.landing_error_xy_m),
                           ("detection_error_xy_mm", self.truth_error_xy_m)):
            if value is not None:
                doc[key] = round(value * 1000.0, 4)
        if self.error_yaw_rad is not None:
            doc["error_yaw_deg"] = round(math.degrees(self.error_yaw_rad), 4)
        if self.truth is not None:
            doc["simulator"] = self.truth.to_dict()
        if self.note:
            doc["note"] = self.note
        return doc


@dataclass(frozen=True)
class RelativeCheck:
    """Check B between two measured places: the commanded and the measured displacement
    (dx, dy) [m] and turn [rad] from place ``from_index`` to place ``to_index``."""

    from_index: int
    to_index: int
    commanded_m: tuple[float, float]
    commanded_yaw_rad: float
    measured_m: tuple[float, float]
    measured_yaw_rad: float

    @property
    def error_xy_m(self) -> float:
        """|measured - commanded displacement| [m]."""
        return float(np.hypot(self.measured_m[0] - self.commanded_m[0], self.measured_m[1] - self.commanded_m[1]))

    @property
    def error_length_m(self) -> float:
        """Measured minus commanded length of the displacement [m] (signed: a scale error)."""
        return float(np.hypot(*self.measured_m) - np.hypot(*self.commanded_m))

    @property
    def error_yaw_rad(self) -> float:
        return wrap_angle_incl_pi(self.measured_yaw_rad - self.commanded_yaw_rad)

    def to_dict(self) -> dict:
        return {"from": self.from_index, "to": self.to_index,
                "commanded_mm": [round(v * 1000.0, 4) for v in self.commanded_m],
                "measured_mm": [round(v * 1000.0, 4) for v in self.measured_m],
                "commanded_turn_deg": round(math.degrees(self.commanded_yaw_rad), 4),
                "measured_turn_deg": round(math.degrees(self.measured_yaw_rad), 4),
                "error_xy_mm": round(self.error_xy_m * 1000.0, 4),
                "error_length_mm": round(self.error_length_m * 1000.0, 4),
                "error_yaw_deg": round(math.degrees(self.error_yaw_rad), 4)}


def relative_checks(places: Sequence[PlaceCheck]) -> list[RelativeCheck]:
    """Check B for every two consecutive places that were both measured (a place not seen is
    skipped: the motion from the one before it to the one after it is known as well)."""
    seen = [p for p in places if p.measured is not None]
    out = []
    for a, b in zip(seen, seen[1:]):
        dc = b.commanded.xyz[:2] - a.commanded.xyz[:2]
        dm = b.measured.xyz[:2] - a.measured.xyz[:2]
        out.append(RelativeCheck(a.index, b.index, (float(dc[0]), float(dc[1])),
                                 wrap_angle_incl_pi(b.commanded.yaw_rad - a.commanded.yaw_rad),
                                 (float(dm[0]), float(dm[1])),
                                 wrap_angle_incl_pi(b.measured.yaw_rad - a.measured.yaw_rad)))
    return out


def match_cubes(seen: Sequence[CubePose], reference: Sequence[CubePose], radius_m: float
                ) -> list[tuple[CubePose, CubePose]]:
    """Pairs (seen, reference) of the same marker id within ``radius_m`` of each other
    (3-D), nearest first, each cube in one pair at most."""
    candidates = sorted((float(np.linalg.norm(s.xyz - r.xyz)), i, j)
                        for i, s in enumerate(seen) for j, r in enumerate(reference)
                        if s.marker_id == r.marker_id)
    used_s, used_r, pairs = set(), set(), []
    for d, i, j in candidates:
        if d > radius_m or i in used_s or j in used_r:
            continue
        used_s.add(i)
        used_r.add(j)
        pairs.append((i, j))
    return [(seen[i], reference[j]) for i, j in sorted(pairs)]


@dataclass(frozen=True)
class PairDistance:
    """Check C for one pair of cubes: their distance [m] in the photo and in the reference."""

    a: CubePose
    b: CubePose
    measured_m: float
    reference_m: float

    @property
    def error_m(self) -> float:
        """Measured minus reference distance [m] (signed)."""
        return self.measured_m - self.reference_m

    def to_dict(self) -> dict:
        return {"a": _label(self.a), "b": _label(self.b), "measured_mm": round(self.measured_m * 1000.0, 4),
                "reference_mm": round(self.reference_m * 1000.0, 4), "error_mm": round(self.error_m * 1000.0, 4)}


def _label(cube: CubePose) -> str:
    x, y, z = cube.position_m
    return f"id {cube.marker_id} at ({x:.3f}, {y:.3f}, {z:.3f})" + (f" [{cube.name}]" if cube.name else "")


def distance_checks(matches: Sequence[tuple[CubePose, CubePose]]) -> list[PairDistance]:
    """Check C: every pair of matched cubes (seen, reference), its distance in both (3-D)."""
    out = []
    for k, (sa, ra) in enumerate(matches):
        for sb, rb in matches[k + 1:]:
            out.append(PairDistance(sa, sb, float(np.linalg.norm(sa.xyz - sb.xyz)),
                                    float(np.linalg.norm(ra.xyz - rb.xyz))))
    return out


def load_reference_cubes(path: str | os.PathLike, cube_size_m: float) -> list[CubePose]:
    """The cubes of a truth file: a YAML mapping whose ``cubes`` list holds ``marker_id``,
    ``x``, ``y`` [m, base_link] and ``z`` (the centre [m]) or ``layer`` (bottom face at layer
    * cube size; default 0), optionally ``yaw`` [rad] and ``name``. A scene file is one.

    Raises:
        ValueError: the file is missing, no YAML, or an entry is malformed (named).
    """
    from cube_sorter_robot.files import read_yaml_file

    doc = read_yaml_file(path, ValueError, "pass the truth file (--truth) that lists the cubes")
    cubes = doc.get("cubes") if isinstance(doc, dict) else None
    if not isinstance(cubes, list) or not cubes:
        raise ValueError(f"{path}: a truth file needs a 'cubes' list (marker_id, x, y, z or layer per cube)")
    out = []
    for k, c in enumerate(cubes):
        try:
            z = float(c["z"]) if "z" in c else (int(c.get("layer", 0)) + 0.5) * cube_size_m
            out.append(CubePose(int(c["marker_id"]), (float(c["x"]), float(c["y"]), z), float(c.get("yaw", 0.0)),
                                str(c.get("name", ""))))
        except (KeyError, TypeError, ValueError, AttributeError) as exc:
            raise ValueError(f"{path}: cubes[{k}] needs marker_id, x, y and z or layer ({exc!r})") from None
    return out


# =========================================================================== the summary
def stats(values: Sequence[float], scale: float = 1.0) -> dict:
    """``{"n", "mean", "max"}`` of the absolute values times ``scale`` (e.g. 1000: m -> mm)."""
    v = np.abs(np.asarray([x for x in values if x is not None], dtype=float)) * scale
    if v.size == 0:
        return {"n": 0, "mean": None, "max": None}
    return {"n": int(v.size), "mean": round(float(v.mean()), 4), "max": round(float(v.max()), 4)}


@dataclass
class Verification:
    """Everything the checks found, for the table and the report.

    ``places`` (check A, B derived from it; ``places_note``: why fewer than ``places_wanted``
    were visited, when they were); ``distances`` (check C; None: not run) against
    ``distance_reference`` (what the reference was); ``sim_matches`` (every detected cube of
    the photos against the simulator's pose; None: no simulator); ``problems``: why a check
    could not run (the exit status is 1 when there is one); ``info``: anything else for the
    report (the cell, the files, the settings).
    """

    places: list[PlaceCheck] = field(default_factory=list)
    places_wanted: int = 0
    places_note: str = ""
    distances: list[PairDistance] | None = None
    distance_reference: str = ""
    sim_matches: list[tuple[CubePose, CubePose]] | None = None
    problems: list[str] = field(default_factory=list)
    info: dict = field(default_factory=dict)

    def relatives(self) -> list[RelativeCheck]:
        return relative_checks(self.places)

    def check_problems(self) -> list[str]:
        """``problems`` plus what is missing for checks A and B (a check that could not run)."""
        out = list(self.problems)
        measured = sum(p.measured is not None for p in self.places)
        if measured < self.places_wanted:
            out.append(f"check A: {measured} of {self.places_wanted} places measured"
                       + (f" ({self.places_note})" if self.places_note else ""))
        if len(self.relatives()) < 1:
            out.append("check B: fewer than two places measured, no relative motion to compare")
        return out

    def rows(self) -> list[tuple[str, str, dict]]:
        """(check, quantity with its unit, stats) per line of the table."""
        mm, deg = 1000.0, math.degrees(1.0)
        places, rel = self.places, self.relatives()
        rows = [("A place", "xy error [mm]", stats([p.error_xy_m for p in places], mm)),
                ("A place", "z error [mm] (marker size)", stats([p.error_z_m for p in places], mm)),
                ("A place", "yaw error [deg]", stats([p.error_yaw_rad for p in places], deg)),
                ("B relative", "displacement error [mm]", stats([r.error_xy_m for r in rel], mm)),
                ("B relative", "length error [mm]", stats([r.error_length_m for r in rel], mm)),
                ("B relative", "turn error [deg]", stats([r.error_yaw_rad for r in rel], deg))]
        if self.distances is not None:
            rows.append(("C distances", f"error [mm] vs {self.distance_reference}",
                         stats([d.error_m for d in self.distances], mm)))
        if self.sim_matches is not None:
            rows.append(("sim truth", "detected cube xyz error [mm]",
                         stats([float(np.linalg.norm(s.xyz - t.xyz)) for s, t in self.sim_matches], mm)))
            rows.append(("sim truth", "cube landing vs commanded xy [mm]",
                         stats([p.landing_error_xy_m for p in places], mm)))
        return rows

    def table(self) -> str:
        lines = [f"{'check':<12} {'quantity':<44} {'n':>3} {'mean':>9} {'max':>9}"]
        for check, what, s in self.rows():
            if s["n"]:
                lines.append(f"{check:<12} {what:<44} {s['n']:>3} {s['mean']:>9.3f} {s['max']:>9.3f}")
            else:
                lines.append(f"{check:<12} {what:<44} {0:>3} {'-':>9} {'-':>9}")
        return "\n".join(lines)

    def to_dict(self) -> dict:
        problems = self.check_problems()
        doc = dict(self.info)
        doc["ok"] = not problems
        doc["problems"] = problems
        doc["summary"] = [{"check": c, "quantity": w, **s} for c, w, s in self.rows()]
        doc["check_a_places"] = [p.to_dict() for p in self.places]
        doc["check_b_relative"] = [r.to_dict() for r in self.relatives()]
        doc["check_c_distances"] = (None if self.distances is None else
                                    {"reference": self.distance_reference,
                                     "pairs": [d.to_dict() for d in self.distances]})
        doc["simulator_truth"] = (None if self.sim_matches is None else
                                  [{"detected": s.to_dict(), "simulator": t.to_dict(),
                                    "error_mm": round(float(np.linalg.norm(s.xyz - t.xyz)) * 1000.0, 4)}
                                   for s, t in self.sim_matches])
        return doc


def report_format(path: str | os.PathLike) -> str:
    """"json" or "yaml" from the file name's suffix; ValueError for any other."""
    suffix = Path(path).suffix.lower()
    if suffix == ".json":
        return "json"
    if suffix in (".yaml", ".yml"):
        return "yaml"
    raise ValueError(f"the report {path} must end in .json, .yaml or .yml")


def write_report(path: str | os.PathLike, doc: dict) -> Path:
    """Write ``doc`` as JSON or YAML (by the suffix) atomically; returns the path."""
    from cube_sorter_robot.files import write_text_atomic

    if report_format(path) == "json":
        text = json.dumps(doc, indent=2) + "\n"
    else:
        import yaml

        text = yaml.safe_dump(doc, sort_keys=False)
    return write_text_atomic(path, text)
