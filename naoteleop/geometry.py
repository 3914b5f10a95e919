"""Plane geometry of support polygons: convex hull, signed margin of a point, area centroid.

One implementation of each formula, on Python floats: the balancer calls these every tick on
polygons of 4-8 vertices, where numpy's per-call overhead costs more than the arithmetic. The
array functions (:func:`convex_hull`, :func:`signed_margin`, :func:`polygon_centroid`) check and
convert their inputs and call the float ones.

Polygons are counter-clockwise sequences of (x, y) [m]; a point is (x, y) [m].
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike

from naoteleop.errors import InvalidInputError
from naoteleop.nao import FloatArray

Point = tuple[float, float]


def hull(points: Sequence[Point]) -> list[Point]:
    """Convex hull of finite points, counter-clockwise, no repeated or collinear vertices
    (Andrew's monotone chain). Fewer than 3 distinct points are returned sorted."""
    unique = sorted(set(points))
    if len(unique) < 3:
        return unique
    return _half_hull(unique)[:-1] + _half_hull(unique[::-1])[:-1]


def _half_hull(ordered: Sequence[Point]) -> list[Point]:
    """One chain of Andrew's monotone chain: pop while the turn is not strictly to the left."""
    chain: list[Point] = []
    for p in ordered:
        px, py = p
        while len(chain) >= 2:
            ox, oy = chain[-2]
            ax, ay = chain[-1]
            if (ax - ox) * (py - oy) - (ay - oy) * (px - ox) <= 0:
                chain.pop()
            else:
                break
        chain.append(p)
    return chain


def margin(px: float, py: float, polygon: Sequence[Point]) -> float:
    """Signed distance [m] from the point (px, py) to the boundary of a convex counter-clockwise
    polygon (k >= 3): positive inside (distance to the nearest edge), negative outside (minus the
    distance to the polygon)."""
    k = len(polygon)
    if k < 3:
        raise InvalidInputError(f"signed_margin: a polygon needs 3 vertices, got {k}")
    edges = []
    inside = True
    smallest = math.inf
    for i in range(k):
        ax, ay = polygon[i]
        bx, by = polygon[i + 1 if i + 1 < k else 0]
        ex, ey = bx - ax, by - ay
        length = math.sqrt(ex * ex + ey * ey)
        rx, ry = px - ax, py - ay
        inward = (ex * ry - ey * rx) / length  # left of the edge
        if not inward >= 0:
            inside = False
        elif inward < smallest:
            smallest = inward
        edges.append((ax, ay, ex, ey, rx, ry, length))
    if inside:
        return smallest
    nearest = math.inf
    for ax, ay, ex, ey, rx, ry, length in edges:
        t = min(max((rx * ex + ry * ey) / (length * length), 0.0), 1.0)
        dx, dy = px - (ax + t * ex), py - (ay + t * ey)
        dist = math.sqrt(dx * dx + dy * dy)
        if dist < nearest:
            nearest = dist
    return -nearest


def centroid(polygon: Sequence[Point]) -> Point:
    """Area centroid of a simple polygon (k >= 1); the vertex mean where the area is ~0."""
    k = len(polygon)
    area2 = sx = sy = 0.0
    for i in range(k):
        x, y = polygon[i]
        xn, yn = polygon[i + 1 if i + 1 < k else 0]
        cross = x * yn - xn * y
        area2 += cross
        sx += (x + xn) * cross
        sy += (y + yn) * cross
    area = area2 / 2
    if abs(area) < 1e-12:
        return sum(p[0] for p in polygon) / k, sum(p[1] for p in polygon) / k
    return sx / (6 * area), sy / (6 * area)


# --- Array API -------------------------------------------------------------------------------


def _pairs(values: ArrayLike) -> list[Point]:
    """(n, 2) array-like as a list of float pairs."""
    return [(x, y) for x, y in np.asarray(values, dtype=float).reshape(-1, 2).tolist()]


def convex_hull(points: ArrayLike) -> FloatArray:
    """(k, 2) convex hull of (n, 2) points (see :func:`hull`)."""
    pairs = _pairs(points)
    if not all(math.isfinite(x) and math.isfinite(y) for x, y in pairs):
        raise InvalidInputError("convex_hull: points are not finite")
    return np.array(hull(pairs), dtype=float).reshape(-1, 2)


def signed_margin(point: ArrayLike, polygon: ArrayLike) -> float:
    """Signed distance [m] from a (2,) point to a convex (k, 2) counter-clockwise polygon (see
    :func:`margin`)."""
    px, py = np.asarray(point, dtype=float).reshape(2).tolist()
    return margin(px, py, _pairs(polygon))


def margin_gradient(point: ArrayLike, polygon: ArrayLike, h: float = 1e-4) -> FloatArray:
    """(2,) unit gradient of :func:`margin` at a (2,) point [m] for a convex (k, 2) polygon (central
    differences of step ``h`` [m]): the direction that deepens the point into the polygon, or
    moves it back toward it from outside (zeros where the margin is flat)."""
    px, py = np.asarray(point, dtype=float).reshape(2).tolist()
    pairs = _pairs(polygon)
    grad = np.array([
        margin(px + h, py, pairs) - margin(px - h, py, pairs),
        margin(px, py + h, pairs) - margin(px, py - h, pairs),
    ])  # fmt: skip
    norm = float(np.linalg.norm(grad))
    return grad / norm if norm > 0.0 else grad


def polygon_centroid(polygon: ArrayLike) -> FloatArray:
    """(2,) area centroid of a simple (k, 2) polygon (k >= 3)."""
    return np.array(centroid(_pairs(polygon)))
