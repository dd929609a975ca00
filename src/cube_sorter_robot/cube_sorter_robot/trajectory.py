"""Joint trajectories of the arm: validation against the limits, sampling, time parameterisation.

No ROS here: a trajectory is a list of ``TrajectoryPoint`` (time from start [s], positions [rad],
optional velocities [rad/s]) in the arm's joint order (joint_1 .. joint_6).

Between two points the arm follows a cubic Hermite segment: positions and velocities match at
both ends. Where a point gives no velocities they are chosen (zero at the first and last point,
elsewhere the mean of the neighbouring segments' slopes, or zero where the slope changes sign,
so a joint never overshoots a waypoint). Validation checks that spline, the motion that will
actually be commanded: every point within the position limits, and the velocity and acceleration
of every segment (their extremes are at the segment's ends or, for the velocity, at the vertex
of its quadratic) within the joint limits times ``1 + tolerance``.

The trajectory starts where the arm is: ``validate`` takes the current position as the state at
t = 0 with zero velocity, and a first point at t = 0 must be that position.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np
from numpy.typing import ArrayLike

from . import limits

JOINT_NAMES = tuple(f"joint_{i}" for i in range(1, 7))


class TrajectoryError(ValueError):
    """A trajectory the arm must not execute; the message says which point and why."""


@dataclass(frozen=True)
class TrajectoryPoint:
    time_s: float
    positions_rad: np.ndarray
    velocities_rad_s: np.ndarray | None = None


@dataclass(frozen=True)
class JointLimits:
    q_min_rad: np.ndarray
    q_max_rad: np.ndarray
    v_max_rad_s: np.ndarray
    a_max_rad_s2: np.ndarray

    @classmethod
    def a465(cls, speed_scale: float = 1.0) -> "JointLimits":
        """The A465's limits (limits.py); ``speed_scale`` < 1 leaves a margin on v and a."""
        if not 0 < speed_scale <= 1:
            raise ValueError(f"speed_scale must be in (0, 1], got {speed_scale}")
        return cls(np.array(limits.q_min_rad), np.array(limits.q_max_rad),
                   np.array(limits.joint_velocity_limits_rad_s) * speed_scale,
                   np.array(limits.joint_acceleration_limits_rad_s2) * speed_scale)


def reorder(joint_names: Sequence[str], rows: Sequence[Sequence[float]], what: str) -> list[np.ndarray]:
    """Map rows given in ``joint_names`` order to the arm's order; unknown or missing names refused."""
    names = list(joint_names)
    unknown = [n for n in names if n not in JOINT_NAMES]
    if unknown:
        raise TrajectoryError(f"unknown joint name(s) {unknown}; the arm's joints are {list(JOINT_NAMES)}")
    if len(set(names)) != len(names):
        raise TrajectoryError(f"joint names repeat: {names}")
    if len(names) != len(JOINT_NAMES):
        missing = [n for n in JOINT_NAMES if n not in names]
        raise TrajectoryError(f"the trajectory must name all six joints; missing {missing}")
    index = [names.index(n) for n in JOINT_NAMES]
    out = []
    for k, row in enumerate(rows):
        arr = np.asarray(row, dtype=float)
        if arr.shape != (6,):
            raise TrajectoryError(f"point {k}: {what} has {arr.size} values, expected 6")
        out.append(arr[index])
    return out


def check_points(points: Sequence[TrajectoryPoint], q_min_rad: ArrayLike, q_max_rad: ArrayLike,
                 slack_rad: float = 1e-9) -> list[TrajectoryPoint]:
    """The checks every trajectory of the arm passes, simulated or real, before it moves.

    ``points`` must be at least one, each with a time [s] that is finite, >= 0 and larger than
    the previous point's, six finite positions [rad] within ``[q_min_rad - slack_rad,
    q_max_rad + slack_rad]`` and, when given, six finite velocities [rad/s]. Returns the
    points as floats and float arrays (copies); raises TrajectoryError (a ValueError) naming
    the first bad point. Rates are not checked here (``Trajectory.build`` checks its spline).
    """
    if points is None or len(points) == 0:
        raise TrajectoryError("the trajectory has no points: it needs at least one point")
    q_min = np.asarray(q_min_rad, dtype=float)
    q_max = np.asarray(q_max_rad, dtype=float)
    checked: list[TrajectoryPoint] = []
    previous_s = -math.inf
    for k, p in enumerate(points):
        try:
            t = float(p.time_s)
            q = np.array(p.positions_rad, dtype=float)
            v = None if p.velocities_rad_s is None else np.array(p.velocities_rad_s, dtype=float)
        except (TypeError, ValueError):
            raise TrajectoryError(f"point {k}: time, positions and velocities must be numbers") from None
        if not math.isfinite(t):
            raise TrajectoryError(f"point {k}: NaN or infinite time")
        if t < 0:
            raise TrajectoryError(f"point {k}: time {t} s is negative (it must be >= 0)")
        if t <= previous_s:
            raise TrajectoryError(f"point {k}: time {t} s does not increase (previous {previous_s} s)")
        for what, values in (("positions", q), ("velocities", v)):
            if values is None:
                continue
            if values.shape != (len(JOINT_NAMES),):
                raise TrajectoryError(f"point {k}: {what} must have {len(JOINT_NAMES)} values, "
                                      f"got shape {values.shape}")
            if not np.all(np.isfinite(values)):
                raise TrajectoryError(f"point {k}: NaN or infinite {what}: {values}")
        outside = np.flatnonzero((q < q_min - slack_rad) | (q > q_max + slack_rad))
        if outside.size:
            j = int(outside[0])
            raise TrajectoryError(
                f"point {k}: joint {j + 1} out of range: {JOINT_NAMES[j]} = {q[j]:.4f} rad is "
                f"outside its limits [{q_min[j]:.4f}, {q_max[j]:.4f}] rad")
        checked.append(TrajectoryPoint(t, q, v))
        previous_s = t
    return checked


def _auto_velocities(times: np.ndarray, q: np.ndarray) -> np.ndarray:
    n = len(times)
    v = np.zeros_like(q)
    if n < 3:
        return v
    slopes = np.diff(q, axis=0) / np.diff(times)[:, None]
    left, right = slopes[:-1], slopes[1:]
    same_sign = (np.sign(left) == np.sign(right)) & (left != 0)
    v[1:-1] = np.where(same_sign, 0.5 * (left + right), 0.0)
    return v


class Trajectory:
    """A validated trajectory, sampled by ``sample(t)``. Build it with ``Trajectory.build``."""

    def __init__(self, times_s: np.ndarray, q_rad: np.ndarray, v_rad_s: np.ndarray):
        self.times_s = times_s
        self.q_rad = q_rad
        self.v_rad_s = v_rad_s

    @property
    def duration_s(self) -> float:
        return float(self.times_s[-1])

    @property
    def final_positions(self) -> np.ndarray:
        return self.q_rad[-1].copy()

    @classmethod
    def build(cls, points: Sequence[TrajectoryPoint], current_q_rad: np.ndarray,
              joint_limits: JointLimits, tolerance: float = 0.02,
              start_tolerance_rad: float = 1e-2) -> "Trajectory":
        """Validate ``points`` from the arm's ``current_q_rad`` at rest; raise TrajectoryError."""
        checked = check_points(points, joint_limits.q_min_rad, joint_limits.q_max_rad)
        current = np.asarray(current_q_rad, dtype=float)
        times = [0.0]
        qs = [current]
        vs: list[np.ndarray | None] = [np.zeros(6)]
        for k, p in enumerate(checked):
            if k == 0 and p.time_s == 0.0:
                gap = float(np.max(np.abs(p.positions_rad - current)))
                if gap > start_tolerance_rad:
                    raise TrajectoryError(
                        f"point 0 is at t = 0 but not where the arm is (max joint difference "
                        f"{gap:.4f} rad): start at the current position or give point 0 a time > 0")
                vs[0] = np.zeros(6) if p.velocities_rad_s is None else p.velocities_rad_s
                qs[0] = p.positions_rad
                continue
            times.append(p.time_s)
            qs.append(p.positions_rad)
            vs.append(p.velocities_rad_s)
        t_arr = np.array(times)
        q_arr = np.array(qs)
        auto = _auto_velocities(t_arr, q_arr)
        v_arr = np.array([auto[i] if v is None else v for i, v in enumerate(vs)])
        if vs[-1] is None:
            v_arr[-1] = 0.0
        traj = cls(t_arr, q_arr, v_arr)
        traj._check_rates(joint_limits, tolerance)
        return traj

    def _check_rates(self, lim: JointLimits, tolerance: float) -> None:
        v_lim = lim.v_max_rad_s * (1 + tolerance) + 1e-9
        a_lim = lim.a_max_rad_s2 * (1 + tolerance) + 1e-9
        for k in range(len(self.times_s) - 1):
            dt = self.times_s[k + 1] - self.times_s[k]
            dq = self.q_rad[k + 1] - self.q_rad[k]
            v0, v1 = self.v_rad_s[k], self.v_rad_s[k + 1]
            # q(s) = h00 q0 + h10 dt v0 + h01 q1 + h11 dt v1, s in [0, 1]
            a0 = (6 * dq - dt * (4 * v0 + 2 * v1)) / dt ** 2
            a1 = (-6 * dq + dt * (2 * v0 + 4 * v1)) / dt ** 2
            # velocity is quadratic in s; its extreme is at an end or at the vertex
            c2 = (-6 * dq / dt + 3 * (v0 + v1))  # coefficient of s^2 in dq/dt
            c1 = (6 * dq / dt - 2 * (2 * v0 + v1))  # coefficient of s
            with np.errstate(divide="ignore", invalid="ignore"):
                s_star = np.where(np.abs(c2) > 1e-12, -c1 / (2 * c2), 0.0)
            inside = (s_star > 0) & (s_star < 1)
            v_vertex = np.where(inside, v0 + c1 * s_star + c2 * s_star ** 2, 0.0)
            v_peak = np.maximum.reduce([np.abs(v0), np.abs(v1), np.abs(v_vertex)])
            a_peak = np.maximum(np.abs(a0), np.abs(a1))
            label = "from the arm's position" if k == 0 else f"from point {k - 1}"
            if np.any(v_peak > v_lim):
                j = int(np.argmax(v_peak / v_lim))
                raise TrajectoryError(
                    f"segment {label} to point {k}: {JOINT_NAMES[j]} would move at "
                    f"{v_peak[j]:.3f} rad/s, over its limit {lim.v_max_rad_s[j]:.3f} rad/s; "
                    "slow the trajectory down")
            if np.any(a_peak > a_lim):
                j = int(np.argmax(a_peak / a_lim))
                raise TrajectoryError(
                    f"segment {label} to point {k}: {JOINT_NAMES[j]} would accelerate at "
                    f"{a_peak[j]:.2f} rad/s^2, over its limit {lim.a_max_rad_s2[j]:.2f} rad/s^2; "
                    "give it more time")

    def sample(self, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        """Positions [rad] and velocities [rad/s] at ``t_s`` seconds after the start."""
        if t_s <= 0:
            return self.q_rad[0].copy(), self.v_rad_s[0].copy()
        if t_s >= self.times_s[-1]:
            return self.q_rad[-1].copy(), np.zeros(6)
        k = int(np.searchsorted(self.times_s, t_s, side="right") - 1)
        dt = self.times_s[k + 1] - self.times_s[k]
        s = (t_s - self.times_s[k]) / dt
        q0, q1, v0, v1 = self.q_rad[k], self.q_rad[k + 1], self.v_rad_s[k], self.v_rad_s[k + 1]
        h00 = 2 * s ** 3 - 3 * s ** 2 + 1
        h10 = s ** 3 - 2 * s ** 2 + s
        h01 = -2 * s ** 3 + 3 * s ** 2
        h11 = s ** 3 - s ** 2
        q = h00 * q0 + h10 * dt * v0 + h01 * q1 + h11 * dt * v1
        d00 = (6 * s ** 2 - 6 * s) / dt
        d10 = 3 * s ** 2 - 4 * s + 1
        d01 = (-6 * s ** 2 + 6 * s) / dt
        d11 = 3 * s ** 2 - 2 * s
        v = d00 * q0 + d10 * v0 + d01 * q1 + d11 * v1
        return q, v


def minimum_time_s(q_from: np.ndarray, q_to: np.ndarray, lim: JointLimits) -> float:
    """Shortest time of a rest-to-rest move, each joint on a trapezoidal/triangular profile."""
    dq = np.abs(np.asarray(q_to, float) - np.asarray(q_from, float))
    v, a = lim.v_max_rad_s, lim.a_max_rad_s2
    tri = dq <= v ** 2 / a
    t = np.where(tri, 2 * np.sqrt(dq / a), dq / v + v / a)
    return float(np.max(t)) if dq.size else 0.0


def rest_to_rest(q_from: np.ndarray, q_to: np.ndarray, lim: JointLimits, t_start_s: float = 0.0,
                 max_step_s: float = 0.1, margin: float = 0.98) -> list[TrajectoryPoint]:
    """A time-optimal synchronised rest-to-rest move along the straight joint-space line.

    The path parameter s in [0, 1] follows a trapezoidal (or, for short moves, triangular)
    profile whose peak rate and acceleration are the largest every joint allows, times
    ``margin``. Points (with velocities) are placed at the profile's phase boundaries and every
    ``max_step_s`` inside the phases, so the cubic segments between them reproduce the profile
    exactly (within a phase it is a quadratic). Returns the points after ``t_start_s``, without
    the start point; [] when there is nothing to move.
    """
    q0 = np.asarray(q_from, float)
    q1 = np.asarray(q_to, float)
    dq = q1 - q0
    moving = np.abs(dq) > 1e-12
    if not np.any(moving):
        return []
    s_rate = float(np.min(lim.v_max_rad_s[moving] * margin / np.abs(dq[moving])))
    s_acc = float(np.min(lim.a_max_rad_s2[moving] * margin / np.abs(dq[moving])))
    if s_rate ** 2 / s_acc >= 1.0:           # triangular: never reaches the rate limit
        t_acc = math.sqrt(1.0 / s_acc)
        t_cruise = 0.0
        s_rate = s_acc * t_acc
    else:
        t_acc = s_rate / s_acc
        t_cruise = 1.0 / s_rate - t_acc
    duration = 2 * t_acc + t_cruise

    def profile(t: float) -> tuple[float, float]:
        if t <= t_acc:
            return 0.5 * s_acc * t * t, s_acc * t
        if t <= t_acc + t_cruise:
            return 0.5 * s_acc * t_acc ** 2 + s_rate * (t - t_acc), s_rate
        r = duration - t
        return 1.0 - 0.5 * s_acc * r * r, s_acc * r

    times: list[float] = []
    for start, length in ((0.0, t_acc), (t_acc, t_cruise), (t_acc + t_cruise, t_acc)):
        if length <= 0:
            continue
        n = max(1, math.ceil(length / max_step_s))
        times += [start + length * i / n for i in range(1, n + 1)]
    points = []
    for t in times:
        s, ds = profile(t)
        if t == times[-1]:
            s, ds = 1.0, 0.0
        points.append(TrajectoryPoint(t_start_s + t, q0 + s * dq, ds * dq))
    return points


def through_waypoints(waypoints: Sequence[np.ndarray], lim: JointLimits, t_start_s: float = 0.0,
                      max_step_s: float = 0.1, margin: float = 0.98) -> list[TrajectoryPoint]:
    """Rest-to-rest moves through each waypoint in turn (the arm stops at every waypoint)."""
    points: list[TrajectoryPoint] = []
    t = t_start_s
    for q_a, q_b in zip(waypoints[:-1], waypoints[1:]):
        seg = rest_to_rest(q_a, q_b, lim, t, max_step_s, margin)
        if seg:
            points += seg
            t = seg[-1].time_s
    return points
