"""Plane geometry helpers of the sorting planner: numpy in, numpy out, no ROS.

Everything is in metres and radians in ``base_link`` (x forward, y left, z up, table top at
z = 0). Angles are yaws about the base z axis. Arrays of points have shape ``(n, 2)`` (xy) or
``(n, 3)`` (xyz).

The functions here know nothing of cubes, boxes or the seed's rules; ``planning`` builds those
on top of them.
"""
from __future__ import annotations

import numpy as np

__all__ = [
    "wrap_angle_rad",
    "layer_from_z",
    "point_segment_distance_m",
    "close_pairs_xy",
    "first_close_pair",
    "row_sums_of_distances_m",
    "slot_offsets_m",
    "rotate_xy",
    "squares_overlap_xy",
]

# Rows per chunk in row_sums_of_distances_m: bounds each temporary array to chunk x n elements.
_PAIR_CHUNK_ROWS = 512


def wrap_angle_rad(angle_rad, period_rad: float = 2.0 * np.pi):
    """Wrap ``angle_rad`` (scalar or array) into ``(-period_rad / 2, period_rad / 2]``.

    With ``period_rad = pi`` this folds a finger direction onto its equivalent: a parallel
    gripper closing along d is the same grasp as closing along -d.
    """
    angle = np.asarray(angle_rad, dtype=float)
    wrapped = angle - period_rad * np.ceil(angle / period_rad - 0.5)
    if wrapped.ndim == 0:
        return float(wrapped)
    return wrapped


def layer_from_z(z_centre_m, cube_size_m: float):
    """Layer index of a cube from the z of its centre: ``round((z - size / 2) / size)``.

    Layer 0 rests on the table (centre at size / 2), layer k has its bottom face at k * size.
    Halves round up (``floor(x + 0.5)``), so the boundary between layers k and k + 1 lies at a
    bottom-face height of (k + 0.5) * size. Accepts a scalar (returns ``int``) or an array
    (returns an ``int64`` array). A negative result is clamped to 0; callers reject cubes under
    the table before this.
    """
    z = np.asarray(z_centre_m, dtype=float)
    layer = np.floor((z - 0.5 * cube_size_m) / cube_size_m + 0.5).astype(np.int64)
    layer = np.maximum(layer, 0)
    if layer.ndim == 0:
        return int(layer)
    return layer


def point_segment_distance_m(points_xy_m: np.ndarray, start_xy_m: np.ndarray,
                             end_xy_m: np.ndarray) -> np.ndarray:
    """Distance in the plane from each of m points to each of p segments.

    ``points_xy_m`` has shape ``(m, 2)``; ``start_xy_m`` and ``end_xy_m`` have shape ``(p, 2)``
    (segment k runs from ``start_xy_m[k]`` to ``end_xy_m[k]``). Returns shape ``(p, m)``. A
    segment of zero length measures the distance to its start point.
    """
    points = np.asarray(points_xy_m, dtype=float).reshape(-1, 2)
    start = np.asarray(start_xy_m, dtype=float).reshape(-1, 2)
    end = np.asarray(end_xy_m, dtype=float).reshape(-1, 2)
    seg = end - start                                   # (p, 2)
    seg_len_sq = np.einsum("ij,ij->i", seg, seg)        # (p,)
    rel_x = points[None, :, 0] - start[:, None, 0]      # (p, m)
    rel_y = points[None, :, 1] - start[:, None, 1]
    safe_len_sq = np.where(seg_len_sq > 0.0, seg_len_sq, 1.0)
    t = (rel_x * seg[:, None, 0] + rel_y * seg[:, None, 1]) / safe_len_sq[:, None]
    t = np.where(seg_len_sq[:, None] > 0.0, np.clip(t, 0.0, 1.0), 0.0)
    near_x = rel_x - t * seg[:, None, 0]
    near_y = rel_y - t * seg[:, None, 1]
    return np.sqrt(near_x * near_x + near_y * near_y)


def close_pairs_xy(a_xy_m: np.ndarray, b_xy_m: np.ndarray, limit_m: float):
    """All pairs (i, j) with point ``a[i]`` closer than ``limit_m`` in xy to point ``b[j]``.

    ``a_xy_m`` has shape ``(n, 2)``, ``b_xy_m`` shape ``(m, 2)``. Returns ``(i, j, distance_m)``,
    three 1-D arrays, sorted by i then j. Only pairs whose x coordinates differ by less than the
    limit are examined (``b`` sorted by x, a window per point of ``a``), so the cost grows with
    the number of such pairs rather than with n * m. Pass the same array twice for the pairs
    within one set; the pairs (i, i) are then included with distance 0.
    """
    a = np.asarray(a_xy_m, dtype=float).reshape(-1, 2)
    b = np.asarray(b_xy_m, dtype=float).reshape(-1, 2)
    limit_m = float(limit_m)
    empty = np.zeros(0, dtype=np.int64)
    if a.shape[0] == 0 or b.shape[0] == 0:
        return empty, empty.copy(), np.zeros(0)
    order = np.argsort(b[:, 0], kind="stable")
    b_x_sorted = b[order, 0]
    low = np.searchsorted(b_x_sorted, a[:, 0] - limit_m, side="right")
    high = np.searchsorted(b_x_sorted, a[:, 0] + limit_m, side="left")
    counts = np.maximum(high - low, 0)
    total = int(counts.sum())
    if total == 0:
        return empty, empty.copy(), np.zeros(0)
    i = np.repeat(np.arange(a.shape[0]), counts)
    within = np.arange(total) - np.repeat(np.cumsum(counts) - counts, counts)
    j = order[np.repeat(low, counts) + within]
    dx = b[j, 0] - a[i, 0]
    dy = b[j, 1] - a[i, 1]
    distance = np.sqrt(dx * dx + dy * dy)
    keep = distance < limit_m
    i, j, distance = i[keep], j[keep], distance[keep]
    by_i_then_j = np.lexsort((j, i))
    return i[by_i_then_j], j[by_i_then_j], distance[by_i_then_j]


def first_close_pair(points_xyz_m: np.ndarray, layers: np.ndarray, limit_m: float):
    """The first pair ``(i, j)``, i < j, of points closer than ``limit_m``, or ``None``.

    Two points are close when their 3D distance is below ``limit_m`` or, when they carry the
    same layer index, their xy distance is. "First" means the smallest i, then the smallest j.
    """
    points = np.asarray(points_xyz_m, dtype=float).reshape(-1, 3)
    layer_arr = np.asarray(layers).reshape(-1)
    i, j, distance_xy = close_pairs_xy(points[:, :2], points[:, :2], limit_m)
    upper = i < j
    i, j, distance_xy = i[upper], j[upper], distance_xy[upper]
    dz = points[j, 2] - points[i, 2]
    close = (layer_arr[i] == layer_arr[j]) | (distance_xy * distance_xy + dz * dz
                                              < float(limit_m) ** 2)
    if not close.any():
        return None
    k = int(np.flatnonzero(close)[0])       # the pairs are sorted by i, then j
    return int(i[k]), int(j[k])


def row_sums_of_distances_m(points_xy_m: np.ndarray) -> np.ndarray:
    """Row sums of the xy distance matrix of the points, shape ``(n,)``, computed in chunks of
    rows so the full n x n matrix never has to exist."""
    points = np.asarray(points_xy_m, dtype=float).reshape(-1, 2)
    n = points.shape[0]
    sums = np.empty(n)
    for row_start in range(0, n, _PAIR_CHUNK_ROWS):
        rows = slice(row_start, min(n, row_start + _PAIR_CHUNK_ROWS))
        dx = points[None, :, 0] - points[rows, None, 0]
        dy = points[None, :, 1] - points[rows, None, 1]
        sums[rows] = np.sqrt(dx * dx + dy * dy).sum(axis=1)
    return sums


def slot_offsets_m(inner_size_m, cube_size_m: float, gap_m: float) -> np.ndarray:
    """Centres of a grid of cube slots inside a box, in the box frame, shape ``(k, 2)``.

    Along each box axis the grid holds ``n = floor((inner - gap) / (size + gap))`` cubes with a
    gap of ``gap_m`` between neighbours and to the walls at least; the grid is centred on the box
    centre. Slot index ``iy * n_x + ix`` counts ``ix`` along the box x axis and ``iy`` along its
    y axis, both from the negative side. Returns an empty ``(0, 2)`` array when no cube fits.
    """
    pitch_m = cube_size_m + gap_m
    counts = []
    for inner_m in inner_size_m:
        # The small epsilon keeps an exact fit (e.g. 3 cubes in 0.14 m with 5 mm gaps) exact.
        counts.append(max(0, int(np.floor((inner_m - gap_m) / pitch_m + 1e-9))))
    n_x, n_y = counts
    if n_x == 0 or n_y == 0:
        return np.zeros((0, 2))
    offsets_x = (np.arange(n_x) - 0.5 * (n_x - 1)) * pitch_m
    offsets_y = (np.arange(n_y) - 0.5 * (n_y - 1)) * pitch_m
    grid_y, grid_x = np.meshgrid(offsets_y, offsets_x, indexing="ij")
    return np.column_stack([grid_x.ravel(), grid_y.ravel()])


def rotate_xy(points_xy_m: np.ndarray, yaw_rad: float) -> np.ndarray:
    """Rotate xy points, shape ``(n, 2)``, by ``yaw_rad`` about the origin."""
    points = np.asarray(points_xy_m, dtype=float).reshape(-1, 2)
    c, s = np.cos(yaw_rad), np.sin(yaw_rad)
    return np.column_stack([c * points[:, 0] - s * points[:, 1],
                            s * points[:, 0] + c * points[:, 1]])



def squares_overlap_xy(a_xy_m: np.ndarray, a_yaw_rad: np.ndarray, a_half_m: float,
                       b_xy_m: np.ndarray, b_yaw_rad: np.ndarray, b_half_m: float,
                       tolerance_m: float = 1e-6) -> np.ndarray:
    """Which squares of set a overlap which of set b, seen from above (separating axes).

    ``a_xy_m`` (shape ``(n, 2)``) and ``a_yaw_rad`` (shape ``(n,)``) are the centres and yaws of
    squares of half side ``a_half_m``; likewise for b. Returns a bool array ``(n, m)``: True
    where the two interiors overlap by more than ``tolerance_m`` along every one of the four
    edge normals (squares that only touch do not overlap).
    """
    a = np.asarray(a_xy_m, dtype=float).reshape(-1, 2)
    b = np.asarray(b_xy_m, dtype=float).reshape(-1, 2)
    ya = np.asarray(a_yaw_rad, dtype=float).reshape(-1)
    yb = np.asarray(b_yaw_rad, dtype=float).reshape(-1)
    d = b[None, :, :] - a[:, None, :]                        # (n, m, 2)
    overlap = np.ones((a.shape[0], b.shape[0]), dtype=bool)
    for yaws, on_a in ((ya, True), (yb, False)):
        for extra in (0.0, 0.5 * np.pi):
            angle = yaws + extra
            axis = np.stack([np.cos(angle), np.sin(angle)], axis=-1)   # (n or m, 2)
            axis = axis[:, None, :] if on_a else axis[None, :, :]
            # the projection half-width of a square of half h with yaw t on the unit axis u:
            # h (|cos(t - u)| + |sin(t - u)|)
            rel_a = ya[:, None] - np.arctan2(axis[..., 1], axis[..., 0])
            rel_b = yb[None, :] - np.arctan2(axis[..., 1], axis[..., 0])
            reach = (a_half_m * (np.abs(np.cos(rel_a)) + np.abs(np.sin(rel_a)))
                     + b_half_m * (np.abs(np.cos(rel_b)) + np.abs(np.sin(rel_b))))
            gap = np.abs(np.sum(d * axis, axis=-1))
            overlap &= gap < reach - tolerance_m
    return overlap
