"""A square marker's corners in an image: the model, their sub-pixel refinement, the pose. No ROS.

Shared by the cell's detector (detection.py) and the hand-eye calibration (hand_eye_marker.py).
Corners are in OpenCV's ArUco order: top-left, top-right, bottom-right, bottom-left of the
marker; side ``k`` runs from corner ``k`` to corner ``k + 1``.
"""
from __future__ import annotations

import functools
import threading

import numpy as np

import cv2

UNIT_SQUARE = np.array([[-0.5, 0.5], [0.5, 0.5], [0.5, -0.5], [-0.5, -0.5]])
"""A marker's corners in its own frame (x right, y up), side 1, in ArUco order."""

#: Profiles are sampled across an edge at this spacing [px].
_PROFILE_STEP_PX = 0.25
#: Corner indices of the next and the previous corner around a marker.
_NEXT = [1, 2, 3, 0]
_PREVIOUS = [3, 0, 1, 2]


def marker_corners_m(marker_size_m: float) -> np.ndarray:
    """The corners of a square marker in its own frame (x right, y up, z out of the face),
    in ArUco order, shape (4, 3) [m] (a read-only array, made once per size)."""
    return _marker_corners_m(float(marker_size_m))


@functools.lru_cache(maxsize=32)
def _marker_corners_m(marker_size_m: float) -> np.ndarray:
    corners = np.column_stack([UNIT_SQUARE * marker_size_m, np.zeros(4)])
    corners.setflags(write=False)
    return corners


def side_lengths_px(corners_px: np.ndarray) -> np.ndarray:
    """The lengths of the four sides (side k: corner k to corner k + 1), shape (4,)."""
    corners = np.asarray(corners_px, dtype=float).reshape(4, 2)
    return np.linalg.norm(np.roll(corners, -1, axis=0) - corners, axis=1)


def refine_corners_by_edges(gray: np.ndarray, corners_px: np.ndarray, search_px=2.0,
                            samples_per_side: int = 24, min_contrast: float = 30.0, *,
                            span: tuple[float, float] = (0.18, 0.82), level: str = "extremes",
                            min_edge_points: int | None = None, max_shift_px: float | None = None,
                            border: int = cv2.BORDER_REPLICATE) -> tuple[np.ndarray, bool]:
    """Refine a marker's four corners by fitting lines to sub-pixel points of its four edges.

    Along each side (the part ``span`` of its length, away from the corners)
    ``samples_per_side`` grey profiles are taken across the edge (bilinear, 0.25 px steps,
    +-``search_px``, from inside the black square outwards); each gives the point where it
    rises through an edge level. A total-least-squares line through each side's points, and
    the corners are the intersections of adjacent lines. Straight edges stay where they are
    under a symmetric blur, so their lines meet at the true corner (``cornerSubPix`` puts the
    corner of a blurred dark square inside it). The defaults are the cell detector's
    (detection.py); ``hand_eye_marker.refine_marker_corners`` passes the calibration's.

    Args:
        gray: 2-D image, sampled as given: uint8 interpolates in fixed point (whole grey
            levels), float32 exactly.
        corners_px: shape (4, 2), the corners to refine, in order around the marker.
        search_px: half-width of the search across each edge [px]: one number, or four (one
            per side).
        samples_per_side: profiles per side.
        min_contrast: a profile with less contrast (grey levels) is ignored.
        span: the fractions of each side's length between which the profiles are taken.
        level: how a profile gives its edge point. ``"extremes"``: the level midway between
            its darkest and brightest sample (its contrast: their difference), the rising
            crossing nearest the current side. ``"ends"``: the level midway between the means
            of its three innermost and three outermost samples (its contrast: outer minus
            inner), the first sample from inside at or above it (none, or the first sample
            already above: the profile is ignored).
        min_edge_points: a side with fewer edge points fails (default max(4, a third of
            ``samples_per_side``)).
        max_shift_px: a corner that would move further fails (default the largest
            ``search_px``).
        border: cv2 border mode for samples outside the image.

    Returns:
        ``(corners, ok)``: the refined corners, shape (4, 2), and True; or the input corners
        and False when a side is shorter than 4 px or has too few edge points, two adjacent
        sides are parallel, or a corner would move more than ``max_shift_px``.
    """
    if level not in ("extremes", "ends"):
        raise ValueError(f"level must be 'extremes' or 'ends', got {level!r}")
    corners = np.asarray(corners_px, dtype=float).reshape(4, 2)
    start, end = corners, np.roll(corners, -1, axis=0)
    along = end - start
    lengths = np.linalg.norm(along, axis=1)
    if np.any(lengths < 4.0):
        return corners, False
    along /= lengths[:, None]
    normals = np.stack([-along[:, 1], along[:, 0]], axis=1)
    outward = np.einsum("ij,ij->i", (start + end) / 2.0 - corners.mean(axis=0), normals) < 0.0
    normals[outward] *= -1.0
    widths = [float(search_px)] * 4 if np.ndim(search_px) == 0 else [float(w) for w in search_px]
    by_width: dict[float, list[int]] = {}   # the sides searched as wide are sampled in one go
    for side, width in enumerate(widths):
        by_width.setdefault(width, []).append(side)
    if min_edge_points is None:
        min_edge_points = max(4, samples_per_side // 3)
    t = np.linspace(span[0], span[1], samples_per_side)
    bases = start[:, None, :] + t[None, :, None] * (end - start)[:, None, :]          # (4, n, 2)
    edge_points = np.empty_like(bases)
    valid = np.empty(bases.shape[:2], dtype=bool)
    for width, sides in by_width.items():
        sides = slice(None) if len(sides) == 4 else sides
        offset, valid[sides] = _edge_offsets(gray, bases[sides], normals[sides], width, min_contrast, level,
                                             border)
        edge_points[sides] = bases[sides] + offset[..., None] * normals[sides][:, None, :]
    lines = []
    for side in range(4):
        pts = edge_points[side][valid[side]]
        if len(pts) < min_edge_points:
            return corners, False
        centre = pts.mean(axis=0)
        _, _, vt = np.linalg.svd(pts - centre)
        lines.append((centre, vt[0]))
    refined = np.empty((4, 2))
    for i in range(4):   # corner i is where the sides i - 1 and i meet
        (p1, d1), (p2, d2) = lines[i - 1], lines[i]
        system = np.column_stack([d1, -d2])
        if abs(float(np.linalg.det(system))) < 1e-3:
            return corners, False
        s = np.linalg.solve(system, p2 - p1)
        refined[i] = p1 + s[0] * d1
    limit = max(widths) if max_shift_px is None else float(max_shift_px)
    if float(np.max(np.linalg.norm(refined - corners, axis=1))) > limit:
        return corners, False
    return refined, True


def refine_many_corners_by_edges(gray: np.ndarray, corners_px: np.ndarray, search_px,
                                 samples_per_side: int = 24, min_contrast: float = 30.0, *,
                                 span: tuple[float, float] = (0.18, 0.82),
                                 border: int = cv2.BORDER_REPLICATE) -> tuple[np.ndarray, np.ndarray]:
    """``refine_corners_by_edges`` (level ``"extremes"``, the default edge-point count and
    shift limit) of many markers at once: one ``cv2.remap`` for every profile of every
    marker, the line fits and intersections as array operations. The same corners as marker
    by marker, to rounding.

    Args:
        gray: 2-D image, as for ``refine_corners_by_edges``.
        corners_px: shape (N, 4, 2), each marker's corners in order around it.
        search_px: shape (N,) (or one number), each marker's search half-width [px].

    Returns:
        ``(corners, ok)``: shape (N, 4, 2) and (N,); a marker that fails keeps its input
        corners and gets False.
    """
    corners = np.ascontiguousarray(np.asarray(corners_px, dtype=float).reshape(-1, 4, 2))
    count = corners.shape[0]
    result = corners.copy()
    ok = np.zeros(count, dtype=bool)
    if count == 0:
        return result, ok
    widths = np.broadcast_to(np.asarray(search_px, dtype=float), (count,))
    start, end = corners, corners[:, _NEXT]
    along = end - start
    lengths = np.sqrt(np.sum(along * along, axis=2))                             # (N, 4)
    long_enough = np.all(lengths >= 4.0, axis=1)
    along = along / np.maximum(lengths, 1e-12)[..., None]
    normals = np.empty_like(along)
    normals[..., 0], normals[..., 1] = -along[..., 1], along[..., 0]
    middle = (start + end) / 2.0 - (corners.sum(axis=1) / 4.0)[:, None]        # (N, 4, 2)
    outward = middle[..., 0] * normals[..., 0] + middle[..., 1] * normals[..., 1] < 0.0
    normals[outward] *= -1.0
    t = _profile_positions(span[0], span[1], samples_per_side)
    bases = start[:, :, None, :] + t[None, None, :, None] * (end - start)[:, :, None, :]  # (N,4,n,2)
    step = _PROFILE_STEP_PX
    # each marker's profile offsets -w, -w + step, ... <= w, the values np.arange gives
    # (start + k * delta, delta = (start + step) - start), padded to the longest with its last
    # offset: the padded samples repeat its last sample, which changes neither its darkest nor
    # its brightest value and adds no crossing, so no mask is needed
    first = -widths
    delta = (first + step) - first
    n_offsets = np.ceil(((widths + 1e-9) - first) / step).astype(int)
    longest = int(n_offsets.max())
    k = np.minimum(np.arange(longest)[None, :], (n_offsets - 1)[:, None])
    offsets = first[:, None] + k * delta[:, None]                                # (N, L)
    per_marker = 4 * samples_per_side
    rows = count * per_marker
    # sample positions base + offset * normal (in float64 as refine_corners_by_edges, then
    # float32), laid out offset-major (every reduction along a profile runs across rows), as
    # complex numbers x + iy: x and y interleaved, one two-channel map
    bases_z = bases.view(np.complex128)[..., 0]                                  # (N, 4, n)
    normals_z = normals.view(np.complex128)                                      # (N, 4, 1)
    # (in buffers kept from frame to frame: fresh ones of this size cost a page fault every
    # 4 kB on each call)
    points = _scratch("points", longest * rows, np.complex128).reshape(longest, count, 4,
                                                                      samples_per_side)
    np.add(bases_z[None], offsets.T[:, :, None, None] * normals_z[None], out=points)
    maps = _scratch("maps", 2 * longest * rows, np.float32).reshape(longest, rows, 2)
    np.copyto(maps, points.view(np.float64).reshape(longest, rows, 2), casting="same_kind")
    samples = cv2.remap(gray, maps, None, cv2.INTER_LINEAR, borderMode=border)   # (L, rows)
    low, high = samples.min(axis=0), samples.max(axis=0)
    mid = (low.astype(np.float32) + high.astype(np.float32)) / 2.0
    if samples.dtype == np.uint8:
        # whole grey levels: p < mid exactly when p < ceil(mid), compared in uint8
        level = ((low.astype(np.int16) + high + 1) // 2).astype(np.uint8)
    else:
        level = mid
    rising = (samples[:-1] < level) & (samples[1:] >= level)                     # (L - 1, rows)
    # the rising crossing nearest the current side (|offset + step / 2| least, ties: the
    # first): each marker's columns ranked by that distance, the best rank among the crossings
    distance = np.abs(offsets[:, :-1] + step / 2.0)                               # (N, L - 1)
    order = np.argsort(distance, axis=1, kind="stable")
    rank = np.empty((longest - 1, count), dtype=np.int16)
    np.put_along_axis(rank, order.T, np.arange(longest - 1, dtype=np.int16)[:, None], axis=0)
    none = longest - 1
    best = np.where(rising.reshape(longest - 1, count, per_marker), rank[:, :, None],
                    np.int16(none)).min(axis=0)                                  # (N, 4n)
    index = np.take_along_axis(order, np.minimum(best, none - 1).astype(np.intp), axis=1)
    crossing_offset = np.take_along_axis(offsets, index, axis=1)
    index = index.reshape(rows)
    row = np.arange(rows)
    valid = ((best < none) & ((high.astype(np.float32) - low) >= min_contrast).reshape(count, -1))
    before = samples[index, row].astype(np.float32)
    after = samples[index + 1, row].astype(np.float32)
    fraction = (mid - before) / np.maximum(after - before, 1e-6)
    edge = (crossing_offset + (fraction * step).reshape(count, -1)).reshape(count, 4, -1)
    edge_points = bases_z + edge * normals_z
    # a total-least-squares line per side: through the mean, along the principal axis (half
    # the angle of the sum of the squared offsets from the mean)
    valid = valid.reshape(count, 4, samples_per_side)
    used = np.count_nonzero(valid, axis=2)                                       # (N, 4)
    enough = np.all(used >= max(4, samples_per_side // 3), axis=1)
    kept = np.where(valid, edge_points, 0.0)
    centre = kept.sum(axis=2) / np.maximum(used, 1)                              # (N, 4)
    spread = np.where(valid, edge_points - centre[..., None], 0.0)
    direction = np.exp(0.5j * np.angle(np.sum(spread * spread, axis=2)))         # (N, 4)
    # corner i where the sides i - 1 and i meet: p1 + s d1 = p2 + r d2
    p1, d1 = centre[:, _PREVIOUS], direction[:, _PREVIOUS]
    p2, d2 = centre, direction
    det = (np.conj(d1) * d2).imag
    crossing = np.all(np.abs(det) >= 1e-3, axis=1)
    s = (np.conj(p2 - p1) * d2).imag / np.where(det == 0.0, 1.0, det)
    refined = p1 + s * d1
    shift = np.max(np.abs(refined - start.view(np.complex128)[..., 0]), axis=1)
    ok = long_enough & enough & crossing & (shift <= widths)
    result[ok] = refined[ok].view(np.float64).reshape(-1, 4, 2)
    return result, ok


_SCRATCH = threading.local()


def _scratch(name: str, size: int, dtype) -> np.ndarray:
    """A flat work array of at least ``size`` elements, this thread's, reused from call to
    call (its contents are left over: the caller overwrites what it uses)."""
    buffers = _SCRATCH.__dict__.setdefault("buffers", {})
    buffer = buffers.get(name)
    if buffer is None or buffer.size < size or buffer.dtype != dtype:
        buffer = buffers[name] = np.empty(max(size, 1 << 16), dtype=dtype)
    return buffer[:size]


@functools.lru_cache(maxsize=8)
def _profile_positions(first: float, last: float, count: int) -> np.ndarray:
    """``np.linspace(first, last, count)``, made once (read-only)."""
    positions = np.linspace(first, last, count)
    positions.setflags(write=False)
    return positions


def _edge_offsets(gray: np.ndarray, bases: np.ndarray, normals: np.ndarray, width_px: float,
                  min_contrast: float, level: str, border: int) -> tuple[np.ndarray, np.ndarray]:
    """Across k sides: the edge's offset along each side's normal (``normals`` (k, 2)) from
    each of its points (``bases`` (k, n, 2)) [px], shape (k, n), and whether the profile there
    gave one, shape (k, n) (see ``refine_corners_by_edges``)."""
    step = _PROFILE_STEP_PX
    offsets = np.arange(-width_px, width_px + 1e-9, step)
    points = bases[:, :, None, :] + offsets[None, None, :, None] * normals[:, None, None, :]
    n_rows = bases.shape[0] * bases.shape[1]
    profiles = cv2.remap(gray, points[..., 0].reshape(n_rows, -1).astype(np.float32),
                         points[..., 1].reshape(n_rows, -1).astype(np.float32), cv2.INTER_LINEAR,
                         borderMode=border).astype(np.float32)
    rows = np.arange(n_rows)
    if level == "extremes":
        low, high = profiles.min(axis=1), profiles.max(axis=1)
        mid = (low + high) / 2.0
        # profiles run from inside (black) to outside (white): look for rising mid-level crossings
        rising = (profiles[:, :-1] < mid[:, None]) & (profiles[:, 1:] >= mid[:, None])
        distance = np.where(rising, np.abs(offsets[:-1] + step / 2.0)[None, :], np.inf)
        index = np.argmin(distance, axis=1)
        valid = np.isfinite(distance[rows, index]) & ((high - low) >= min_contrast)
    else:
        dark, light = profiles[:, :3].mean(axis=1), profiles[:, -3:].mean(axis=1)
        mid = (dark + light) / 2.0
        above = profiles >= mid[:, None]
        first = np.argmax(above, axis=1)
        valid = above[rows, first] & (first > 0) & ((light - dark) >= min_contrast)
        index = np.maximum(first - 1, 0)
    before, after = profiles[rows, index], profiles[rows, index + 1]
    fraction = (mid - before) / np.maximum(after - before, 1e-6)
    return (offsets[index] + fraction * step).reshape(bases.shape[:2]), valid.reshape(bases.shape[:2])


def solve_marker_pnp(corners_px: np.ndarray, marker_size_m: float, K: np.ndarray, D: np.ndarray
                     ) -> tuple[list[np.ndarray], list[np.ndarray], np.ndarray]:
    """Both poses of a square marker (the planar ambiguity) from its corners, by
    ``cv2.solvePnPGeneric(..., SOLVEPNP_IPPE_SQUARE)``.

    Returns:
        ``(rvecs, tvecs, rms_px)``: the marker in the camera frame, one rotation vector and one
        translation [m] per solution in OpenCV's order, and the RMS reprojection error [px] of
        each, shape (n,); empty when there is none.
    """
    count, rvecs, tvecs, errors = cv2.solvePnPGeneric(
        marker_corners_m(marker_size_m), np.asarray(corners_px, dtype=float).reshape(4, 1, 2), K, D,
        flags=cv2.SOLVEPNP_IPPE_SQUARE)
    if not count:
        return [], [], np.zeros(0)
    return list(rvecs[:count]), list(tvecs[:count]), np.asarray(errors, dtype=float).ravel()[:count]


def unit_depth_points(corners_px: np.ndarray, K: np.ndarray, D: np.ndarray, R_base_camera: np.ndarray
                      ) -> np.ndarray | None:
    """Where the (undistorted) corner rays meet a horizontal plane one metre below the camera
    centre, relative to the point under it (base_link x, y), shape (4, 2); None when a ray
    does not point down. A horizontal marker at depth ``d`` below the camera has its corners
    at ``d`` times these."""
    corners = np.asarray(corners_px, dtype=float).reshape(-1, 1, 2)
    normalized = cv2.undistortPoints(corners, K, D).reshape(-1, 2)
    rays = np.column_stack([normalized, np.ones(len(normalized))]) @ np.asarray(R_base_camera, dtype=float).T
    if np.any(rays[:, 2] > -1e-6):
        return None
    return rays[:, :2] / -rays[:, 2:3]


def unit_depth_points_many(corners_px: np.ndarray, K: np.ndarray, D: np.ndarray,
                           R_base_camera: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``unit_depth_points`` of many markers, corners shape (N, 4, 2), in one
    ``cv2.undistortPoints`` call: ``(points, down)``, shape (N, 4, 2) and (N,); a marker with
    a ray that does not point down has ``down`` False (and its points are meaningless)."""
    corners = np.asarray(corners_px, dtype=float).reshape(-1, 4, 2)
    if corners.shape[0] == 0:
        return np.zeros((0, 4, 2)), np.zeros(0, dtype=bool)
    normalized = cv2.undistortPoints(corners.reshape(-1, 1, 2), K, D).reshape(-1, 2)
    rays = (np.column_stack([normalized, np.ones(len(normalized))])
            @ np.asarray(R_base_camera, dtype=float).T).reshape(-1, 4, 3)
    down = np.all(rays[:, :, 2] <= -1e-6, axis=1)
    depth = np.where(down[:, None], -rays[:, :, 2], 1.0)
    return rays[:, :, :2] / depth[..., None], down
