"""Small vectorised polyline helpers shared by the replanning policy and the local controller."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt


def arc_lengths(points: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    """Cumulative length (m) at each vertex of the polyline ``points`` (K, 2), starting at 0."""
    return np.concatenate(([0.0], np.cumsum(np.hypot(*np.diff(points, axis=0).T))))


def segment_closest_points(
    points: npt.NDArray[np.float64], query: npt.NDArray[np.float64]
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """For each segment of the polyline ``points`` (K >= 2): its point closest to ``query``
    (K - 1, 2) and their distances (K - 1,), in m."""
    starts, ends = points[:-1], points[1:]
    direction = ends - starts
    length2 = np.einsum("ij,ij->i", direction, direction)
    t = np.einsum("ij,ij->i", query - starts, direction) / np.where(length2 > 0, length2, 1.0)
    closest = starts + np.clip(t, 0.0, 1.0)[:, None] * direction
    return closest, np.hypot(*(closest - query).T)


def closest_point(
    points: npt.NDArray[np.float64], query: npt.NDArray[np.float64], first_segment: int = 0
) -> tuple[int, npt.NDArray[np.float64], float]:
    """(segment index, closest point, distance) from ``query`` to the polyline ``points`` (K >= 2).

    Only segments from ``first_segment`` on are considered.
    """
    closest, distance = segment_closest_points(points[first_segment:], query)
    best = int(np.argmin(distance))
    return best + first_segment, closest[best], float(distance[best])


def arc_position_m(points: npt.NDArray[np.float64], query: npt.NDArray[np.float64]) -> float:
    """Arc length (m) along the polyline ``points`` (K >= 2, 2) of its point nearest to ``query``."""
    segment, closest, _ = closest_point(points, query)
    return float(arc_lengths(points)[segment] + np.hypot(*(closest - points[segment])))


def length_left_m(points: npt.NDArray[np.float64], query: npt.NDArray[np.float64]) -> float:
    """Length (m) of the polyline ``points`` (K >= 1, 2) from the point nearest to ``query`` to its end."""
    if len(points) < 2:
        return 0.0
    return float(arc_lengths(points)[-1]) - arc_position_m(points, query)


def project_onto(
    points: npt.NDArray[np.float64], queries: npt.NDArray[np.float64], along_m: npt.NDArray[np.float64]
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """For each query (Q, 2): the position (m) along the polyline ``points`` (K >= 1, 2) of its
    closest point on it, continuous between the vertices, whose own positions are ``along_m``
    (K,), and the distance (m) to that point: :func:`closest_point` for many queries at once."""
    if len(points) == 1:
        return np.zeros(len(queries)), np.hypot(*(queries - points[0]).T)
    start, step = points[:-1], np.diff(points, axis=0)
    length_sq = np.maximum(np.einsum("ij,ij->i", step, step), 1e-12)
    offset = queries[:, None, :] - start[None, :, :]
    fraction = np.clip(np.einsum("qsj,sj->qs", offset, step) / length_sq, 0.0, 1.0)
    gap = offset - fraction[:, :, None] * step[None, :, :]
    distance = np.hypot(gap[..., 0], gap[..., 1])
    closest = np.argmin(distance, axis=1)
    rows = np.arange(len(queries))
    along = along_m[closest] + fraction[rows, closest] * np.sqrt(length_sq[closest])
    return along, distance[rows, closest]
