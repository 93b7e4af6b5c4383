"""Convex-polygon geometry of the support polygon: hull, sole rectangles, distances.

Its own module because the kinematics (a robot's support polygon), the capture judge
(lipm.py), a robot's bounds (bounds.py) and the fake backend all use it, and it needs
nothing but numpy; in lipm.py it made kinematics and lipm import each other.
Everything is SI (m) in the ground plane, polygons counter-clockwise (k, 2).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

ArrayLike2 = Sequence[float] | np.ndarray


def convex_hull(points: ArrayLike2 | Sequence[ArrayLike2]) -> np.ndarray:
    """Counter-clockwise convex hull (Andrew's monotone chain) of 2-D points, (k, 2)."""
    pts = np.unique(np.asarray(points, dtype=float).reshape(-1, 2), axis=0)
    if len(pts) < 3:
        return pts

    def cross(o: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
        return float((a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0]))

    lower: list[np.ndarray] = []
    for p in pts:
        while len(lower) >= 2 and cross(lower[-2], lower[-1], p) <= 0:
            lower.pop()
        lower.append(p)
    upper: list[np.ndarray] = []
    for p in pts[::-1]:
        while len(upper) >= 2 and cross(upper[-2], upper[-1], p) <= 0:
            upper.pop()
        upper.append(p)
    return np.array(lower[:-1] + upper[:-1])


def foot_rectangle(
    center: ArrayLike2,
    yaw: float = 0.0,
    front: float = 0.1,
    back: float = 0.05,
    left: float = 0.04,
    right: float = 0.04,
) -> np.ndarray:
    """Corners (4, 2) of a sole: distances from the ankle to each edge, rotated by yaw."""
    local = np.array([[front, left], [-back, left], [-back, -right], [front, -right]])
    c, s = math.cos(yaw), math.sin(yaw)
    rot = np.array([[c, -s], [s, c]])
    return local @ rot.T + np.asarray(center, dtype=float).reshape(2)


def signed_distance(point: ArrayLike2, polygon: np.ndarray) -> float:
    """Distance (m) from ``point`` to a convex polygon: negative inside, positive outside."""
    poly = convex_hull(polygon)
    p = np.asarray(point, dtype=float).reshape(2)
    if len(poly) == 1:
        return float(np.linalg.norm(p - poly[0]))
    edges = np.roll(poly, -1, axis=0) - poly
    # distance to each segment
    rel = p - poly
    lens2 = np.maximum(np.einsum("ij,ij->i", edges, edges), 1e-300)
    tt = np.clip(np.einsum("ij,ij->i", rel, edges) / lens2, 0.0, 1.0)
    nearest = poly + tt[:, None] * edges
    dist = float(np.min(np.linalg.norm(p - nearest, axis=1)))
    if len(poly) < 3:
        return dist
    inside = bool(np.all(edges[:, 0] * rel[:, 1] - edges[:, 1] * rel[:, 0] >= 0.0))
    return -dist if inside else dist


def ray_to_polygon(origin: ArrayLike2, direction: ArrayLike2, polygon: np.ndarray) -> float:
    """Distance (m) from ``origin`` (inside a convex polygon) to its edge along ``direction``."""
    poly = convex_hull(polygon)
    o = np.asarray(origin, dtype=float).reshape(2)
    u = np.asarray(direction, dtype=float).reshape(2)
    u = u / np.linalg.norm(u)
    best = math.inf
    for a, b in zip(poly, np.roll(poly, -1, axis=0), strict=True):
        e = b - a
        den = u[0] * e[1] - u[1] * e[0]
        if abs(den) < 1e-12:
            continue
        rel = a - o
        t = (rel[0] * e[1] - rel[1] * e[0]) / den  # along the ray
        s = (rel[0] * u[1] - rel[1] * u[0]) / den  # along the edge
        if t >= 0 and -1e-12 <= s <= 1 + 1e-12:
            best = min(best, t)
    return 0.0 if best == math.inf else float(best)
