"""Time parameterisation of a joint path through waypoints (``time_parameterize``). No ROS.

The Cartesian segments of a pick-and-place (descend, lift, transfer, lower, retreat) are joint
paths sampled along straight lines; the arm moves THROUGH their waypoints without stopping,
on the cubic Hermite spline robot_node executes (``trajectory.Trajectory``). Joint positions
[rad], velocities [rad/s], accelerations [rad/s^2], times [s].
"""
from __future__ import annotations

from typing import Sequence

import numpy as np

from cube_sorter_robot.trajectory import JointLimits, TrajectoryPoint, minimum_time_s

#: Share of the acceleration limits the speed cap at a bend leaves to the bend (the rest is
#: for speeding up and slowing down along the path).
_BEND_ACCEL_SHARE = 0.5
#: Fix-up rounds before the final uniform slow-down.
_TIMING_ROUNDS = 40
#: Joint changes [rad] below this count as none (repeated waypoints, joints that do not move).
_EPS = 1e-12


def _vertex_velocities(dq: np.ndarray, dt: np.ndarray, ends: np.ndarray) -> np.ndarray:
    """Joint velocities at the waypoints of P paths at once, shape (P, N + 1, 6) (``dq`` (P, N,
    6), ``dt`` (P, N): a path of fewer segments is padded, see ``_Rows``): zero at both ends
    (``ends`` (P, N + 1): its last waypoint and the padding after it); inside, the
    three-point finite difference on the non-uniform time grid (exact for a quadratic).

    A joint that turns at a waypoint gets the small velocity the formula gives, not zero:
    forcing zero there puts an acceleration spike into the turning joint that no slowing
    down of the rest removes; the overshoot it allows is of the order of the waypoints'
    rounding (the turn is smooth on these paths).
    """
    velocities = np.zeros((dq.shape[0], dq.shape[1] + 1, dq.shape[2]))
    if dq.shape[1] < 2:
        return velocities
    dt_col = dt[:, :, None]
    slopes = dq / dt_col
    dt_left, dt_right = dt_col[:, :-1], dt_col[:, 1:]
    velocities[:, 1:-1] = (slopes[:, :-1] * dt_right + slopes[:, 1:] * dt_left) / (dt_left + dt_right)
    velocities[ends] = 0.0
    return velocities


def _limit_ratios(rows: "_Rows", dt: np.ndarray):
    """Per segment, max over joints of peak velocity / limit and of peak acceleration /
    limit of the cubic Hermite segments (positions ``rows.dq`` apart, durations ``dt``, the
    vertex velocities of ``_vertex_velocities`` at their ends) as robot_node computes the
    peaks (trajectory.Trajectory), each (P, N) (0 in the padding), and the vertex velocities
    used (P, N + 1, 6)."""
    velocities = _vertex_velocities(rows.dq, dt, rows.ends)
    v0, v1 = velocities[:, :-1], velocities[:, 1:]
    dt_col = dt[:, :, None]
    dt_squared = dt_col ** 2
    six_dq = rows.six_dq
    two_v0 = 2.0 * v0
    a0 = (six_dq - dt_col * (4.0 * v0 + 2.0 * v1)) / dt_squared
    a1 = (-six_dq + dt_col * (two_v0 + 4.0 * v1)) / dt_squared
    six_dq_dt = six_dq / dt_col
    c2 = -six_dq_dt + 3.0 * (v0 + v1)
    c1 = six_dq_dt - 2.0 * (two_v0 + v1)
    # the speed's extremum inside the segment, at s* = -c1 / (2 c2) when 0 < s* < 1; at s = 0
    # (elsewhere) the expression below is v0 itself, which the ends already cover
    s_star = np.divide(-c1, 2.0 * c2, out=np.zeros_like(c1), where=np.abs(c2) > 1e-12)
    s_star[~((s_star > 0.0) & (s_star < 1.0))] = 0.0
    v_vertex = v0 + c1 * s_star + c2 * s_star ** 2
    speed = np.abs(velocities)
    v_peak = np.maximum(np.maximum(speed[:, :-1], speed[:, 1:]), np.abs(v_vertex))
    a_peak = np.maximum(np.abs(a0), np.abs(a1))
    ratio_v = (v_peak / rows.v_max).max(axis=2)
    ratio_a = (a_peak / rows.a_max).max(axis=2)
    return ratio_v, ratio_a, velocities


def _profile_durations(rows: "_Rows", path_accel, speed_cap) -> np.ndarray:
    """Segment durations [s] of the path speed profile (see ``time_parameterize``), (P, N).

    The forward pass ``u[k+1] = min(cap[k+1], sqrt(u[k]^2 + 2 a[k] L[k]))`` from rest, and
    the backward pass the same way from the other end, in closed form on u^2 (each pass is
    a running minimum of ``cap^2`` plus the ``2 a L`` cumulated since). In the padding after
    a path's end the cap is infinite and the length 0: the running minima there repeat the
    path's last value, which leaves the backward pass of the path itself as it is alone."""
    length = rows.length
    squared = np.square(speed_cap)
    squared[rows.stops] = 0.0
    squared[rows.padding] = np.inf
    gain = np.zeros(squared.shape)
    np.cumsum(2.0 * path_accel * length, axis=1, out=gain[:, 1:])
    forward = gain + np.minimum.accumulate(squared - gain, axis=1)
    backward = np.minimum.accumulate((forward + gain)[:, ::-1], axis=1)[:, ::-1] - gain
    speed = np.sqrt(np.maximum(backward, 0.0))
    speed[rows.stops] = 0.0
    speed[rows.padding] = 1.0           # the padding's segments: dt 0, then 1e-6 below
    total = speed[:, :-1] + speed[:, 1:]
    moving = total > 1e-9
    if moving.all():
        dt = 2.0 * length / total
    else:
        dt = np.empty(length.shape)
        dt[moving] = 2.0 * length[moving] / total[moving]
        # one cubic from rest to rest: it peaks at 1.5 dq/dt and 6 dq/dt^2
        resting = ~moving
        dt[resting] = np.maximum(1.5 * length[resting], np.sqrt(6.0 * length[resting]
                                                                / path_accel[resting]))
    return np.maximum(dt, 1e-6)


class _Rows:
    """P joint paths for ``_time_rows``, padded to the longest (N segments): ``dq`` (P, N, 6)
    [rad] (0 in the padding), ``six_dq`` = 6 dq, ``length`` (P, N) [s] (each segment's time
    at the velocity limit of its slowest joint; 0 in the padding), and masks over the
    waypoints (P, N + 1): ``stops`` (the first and the last of each path), ``ends`` (the
    last and the padding after it), ``padding``; ``v_max`` and ``a_max`` (6,)."""

    def __init__(self, paths: list[np.ndarray], lim: JointLimits) -> None:
        counts = np.array([q.shape[0] - 1 for q in paths])
        width = int(counts.max())
        if counts.min() == width:
            self.dq = np.diff(np.array(paths), axis=1)
        else:
            self.dq = np.zeros((len(paths), width, 6))
            for row, q in enumerate(paths):
                self.dq[row, : q.shape[0] - 1] = np.diff(q, axis=0)
        self.counts = counts
        self.six_dq = 6.0 * self.dq
        self.v_max = np.asarray(lim.v_max_rad_s, float)
        self.a_max = np.asarray(lim.a_max_rad_s2, float)
        self.length = np.max(np.abs(self.dq) / self.v_max, axis=2)
        index = np.arange(width + 1)[None, :]
        self.padding = index > counts[:, None]
        self.ends = index >= counts[:, None]
        self.stops = (index == counts[:, None]) | (index == 0)
        self.real = ~self.ends[:, :-1]          # the segments of each path (P, N)


def _time_rows(rows: _Rows) -> tuple[np.ndarray, np.ndarray]:
    """Durations (P, N) and waypoint velocities (P, N + 1, 6) of ``time_parameterize`` for
    the paths of ``rows``, all at once: each row takes the same steps, to the same numbers,
    as if it were timed alone (its fix-up rounds stop changing it once it is within the
    limits; the padding neither moves nor limits anything)."""
    dq, length = rows.dq, rows.length
    a_max = rows.a_max
    count, n = length.shape
    magnitude = np.abs(dq)
    with np.errstate(divide="ignore", invalid="ignore"):
        path_accel = np.min(np.where(magnitude > _EPS, a_max * length[:, :, None]
                                     / np.maximum(magnitude, _EPS), np.inf), axis=2)
        path_accel[~rows.real] = 1.0
        # Where the path bends, the joints accelerate sideways, u^2 times the change of
        # direction per unit of s: cap u at each waypoint so that this takes at most
        # _BEND_ACCEL_SHARE of the acceleration limits.
        speed_cap = np.ones((count, n + 1))
        if n >= 2:
            bend = np.abs(np.diff(dq / length[:, :, None], axis=1))          # (P, n - 1, 6)
            mean_length = 0.5 * (length[:, :-1] + length[:, 1:])
            allowed = _BEND_ACCEL_SHARE * a_max * mean_length[:, :, None]
            cap = np.min(np.where(bend > _EPS, allowed / np.maximum(bend, _EPS), np.inf), axis=2)
            speed_cap[:, 1:-1] = np.minimum(1.0, np.sqrt(cap))
    for _ in range(_TIMING_ROUNDS):
        dt = _profile_durations(rows, path_accel, speed_cap)
        ratio_v, ratio_a, velocities = _limit_ratios(rows, dt)
        too_fast_a = ratio_a > 1.0
        too_fast_v = ratio_v > 1.0
        if not (too_fast_a.any() or too_fast_v.any()):
            break
        # The excess of a segment comes from its own path acceleration and from the speeds
        # its neighbours leave at its ends: lower its own by the excess, theirs by its root.
        # (every segment's divisor at once: its own excess, its neighbours' square roots)
        excess = np.where(too_fast_a, ratio_a * 1.03, 1.0)
        root = np.sqrt(excess)
        divisor = excess.copy()
        divisor[:, 1:] = np.maximum(divisor[:, 1:], root[:, :-1])
        divisor[:, :-1] = np.maximum(divisor[:, :-1], root[:, 1:])
        path_accel = path_accel / divisor
        cap = np.full(ratio_v.shape, np.inf)
        np.divide(1.0, ratio_v * 1.01, out=cap, where=too_fast_v)
        speed_cap[:, :-1] = np.minimum(speed_cap[:, :-1], cap)
        speed_cap[:, 1:] = np.minimum(speed_cap[:, 1:], cap)
    # any excess left: a uniform slow-down of that path (dt and the velocities from it)
    worst = np.maximum(ratio_v.max(axis=1), np.sqrt(ratio_a.max(axis=1)))
    slow = worst > 1.0
    if slow.any():
        dt = dt.copy()
        dt[slow] = dt[slow] * worst[slow, None] * (1.0 + 1e-9)
        velocities = _limit_ratios(rows, dt)[2]
    return dt, velocities


def reversed_timing(q_first: np.ndarray, points: Sequence[TrajectoryPoint]) -> list[TrajectoryPoint]:
    """The timed path ``points`` (from ``q_first`` at rest, as ``time_parameterize`` gives
    it) run backwards: from its last point to ``q_first``, every segment as long as on the
    way there, the velocities negated. A Hermite segment run backwards has the same peak
    velocity and acceleration, so this is within the limits the forward timing was made
    for; it is ``time_parameterize`` of the reversed waypoints up to rounding (the speed
    profile and its fix-up rounds are symmetric under reversal)."""
    if not points:
        return []
    total = points[-1].time_s
    knots = [(0.0, np.asarray(q_first, dtype=float), np.zeros(len(q_first)))]
    knots += [(p.time_s, p.positions_rad, p.velocities_rad_s) for p in points]
    return [TrajectoryPoint(float(total - t), q.copy(), -v)
            for t, q, v in reversed(knots[:-1])]


def path_time_lower_bound(qs: Sequence[np.ndarray], lim: JointLimits) -> float:
    """A lower bound [s] of the duration ``time_parameterize(qs, lim)`` gives (made smaller
    by 1e-9 of itself, against rounding), the larger of two:

    - every segment takes at least as long as its slowest joint needs at its velocity
      limit (a segment's peak velocity is at least its mean), summed over the segments;
    - every joint travels at least the sum of its steps, from rest to rest within its
      velocity and acceleration limits: at least the time-optimal rest-to-rest move over
      that distance (``trajectory.minimum_time_s``; the Hermite segments' accelerations
      peak at their ends, where ``time_parameterize`` keeps them within the limits).
    """
    if len(qs) < 2:
        return 0.0
    dq = np.abs(np.diff(np.asarray(qs, dtype=float), axis=0))
    seconds = float(np.sum(np.max(dq / np.asarray(lim.v_max_rad_s, float), axis=1)))
    travel = np.sum(dq, axis=0)
    seconds = max(seconds, minimum_time_s(np.zeros_like(travel), travel, lim))
    return seconds * (1.0 - 1e-9)


def time_parameterize(qs: Sequence[np.ndarray], lim: JointLimits) -> list[TrajectoryPoint]:
    """Times and velocities for a joint path through waypoints, at rest at both ends only.

    The arm passes the interior waypoints without stopping: cubic Hermite segments between
    them (the spline robot_node executes), velocities at the waypoints from the
    finite-difference rule of ``_vertex_velocities``. Durations come from a speed profile
    along the path: path parameter s [s], each segment as long as its slowest joint needs
    at its velocity limit, so a path speed u = ds/dt <= 1 keeps every joint within its
    velocity limit on the straight pieces; at a waypoint where the path bends, u is capped
    so that the sideways acceleration takes at most half the limits; u ramps up from rest
    and down to rest with the path acceleration each segment's joints allow (a forward and
    a backward pass). Where a Hermite segment still exceeds a velocity or acceleration
    limit (the finite differences blend neighbours, the bend estimate is rough), that
    segment's path acceleration, or the speed cap at its ends, is lowered by the excess
    (its neighbours' path acceleration by the square root of it) and the profile is
    recomputed, for up to ``_TIMING_ROUNDS`` rounds; any excess left is removed by a uniform
    slow-down (by c: velocities / c, accelerations / c**2), so the result is always within
    ``lim``. On the planner's vertical lines this typically takes 15-20 % longer than the
    time-optimal rest-to-rest joint move between the two ends (which does not follow the
    line), more where the joint path bends much.

    Args:
        qs: waypoints, each array-like shape (6,) [rad]; ``qs[0]`` is the start (where the
            arm is, at rest). Repeated consecutive waypoints are dropped.
        lim: the limits to stay within (``v_max_rad_s``, ``a_max_rad_s2``).

    Returns:
        One ``TrajectoryPoint`` per remaining waypoint after the start: time [s] from the
        start, positions [rad], velocities [rad/s] (zero at the last point). ``[]`` when
        nothing moves.

    Raises:
        ValueError: waypoints that are not finite 6-vectors.
    """
    return time_parameterize_many([qs], lim)[0]


def _waypoints(qs: Sequence[np.ndarray]) -> np.ndarray:
    """The waypoints of ``time_parameterize`` as an array (M, 6), repeated consecutive ones
    dropped; ValueError for waypoints that are not finite 6-vectors."""
    try:
        raw = [np.asarray(q, dtype=float) for q in qs]
    except (TypeError, ValueError):
        raise ValueError("time_parameterize needs waypoints of 6 joint positions [rad]") from None
    if any(q.shape != (6,) for q in raw):
        raise ValueError("time_parameterize needs finite waypoints of 6 joint positions [rad]")
    if not raw:
        return np.zeros((0, 6))
    q = np.array(raw)
    if not np.isfinite(q).all():
        raise ValueError("time_parameterize needs finite waypoints of 6 joint positions [rad]")
    if (np.abs(np.diff(q, axis=0)).max(axis=1, initial=0.0) > _EPS).all():
        return q            # no repeats (the usual case)
    path = raw[:1]
    for row in raw[1:]:
        if np.max(np.abs(row - path[-1])) > _EPS:
            path.append(row)
    return np.array(path)


def time_parameterize_many(paths: Sequence[Sequence[np.ndarray]],
                           lim: JointLimits) -> list[list[TrajectoryPoint]]:
    """``time_parameterize`` of several joint paths, all at once: per path the points it
    gives alone (the same numbers; the arrays are padded to the longest path, see
    ``_time_rows``). Raises ValueError as it does."""
    cleaned = [_waypoints(qs) for qs in paths]
    result: list[list[TrajectoryPoint]] = [[] for _ in cleaned]
    moving = [k for k, q in enumerate(cleaned) if q.shape[0] >= 2]
    if not moving:
        return result
    rows = _Rows([cleaned[k] for k in moving], lim)
    dt, velocities = _time_rows(rows)
    for row, k in enumerate(moving):
        n = int(rows.counts[row])
        times = np.cumsum(dt[row, :n])
        q = cleaned[k]
        result[k] = [TrajectoryPoint(float(times[i]), q[i + 1].copy(), velocities[row, i + 1].copy())
                     for i in range(n)]
    return result
