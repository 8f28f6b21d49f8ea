"""
Plane geometry of the platforms' bases: where each triangle is, and whether two touch.

A base is the equilateral triangle of side ``l`` with its vertices at the legs A, B, C
(``physics.model.leg_positions``, 2H/3 from the centroid on the rays of Eq. 6), placed at
the platform's pose (x, y, psi) in the world frame.

:func:`separation` is the signed distance of two convex polygons: the gap between them
when apart (the smallest vertex-to-edge distance), minus the penetration depth when they
overlap (the smallest overlap of their projections on the edge normals, the separating
axis theorem).  It is continuous through contact, so the time of contact between two
samples follows from its zero crossing.  :func:`contact_point` is the mean of the
vertices of the overlap (Sutherland-Hodgman clipping), a point inside it, or the
midpoint of the closest points when the polygons only touch.
"""

import math

import numpy as np

from ..physics.model import leg_positions

__all__ = ['base_polygon', 'circumradius', 'contact_point', 'outside', 'separation']


def base_polygon(platform, pose):
    """Vertices (3, 2) of the base of ``platform`` (Params.platform) at ``pose`` [m]."""
    x, y, psi = (float(v) for v in pose)
    c, s = math.cos(psi), math.sin(psi)
    legs = leg_positions(platform)
    return np.column_stack([x + c * legs[:, 0] - s * legs[:, 1],
                            y + s * legs[:, 0] + c * legs[:, 1]])


def circumradius(platform):
    """Distance from the centroid to a vertex (the leg radius 2H/3) [m]."""
    return float(platform.leg_radius)


def _edges(poly):
    return [(poly[i], poly[(i + 1) % len(poly)]) for i in range(len(poly))]


def _point_segment(p, a, b):
    """Return (distance, closest point) from point p to segment ab."""
    ab = b - a
    denom = float(ab.dot(ab))
    u = 0.0 if denom == 0.0 else min(max(float((p - a).dot(ab)) / denom, 0.0), 1.0)
    q = a + u * ab
    return float(np.hypot(*(p - q))), q


def _penetration(p, q):
    """Smallest overlap of the projections on the edge normals of both (> 0 if overlapping)."""
    depth = math.inf
    for poly in (p, q):
        for a, b in _edges(poly):
            n = np.array([b[1] - a[1], a[0] - b[0]])
            n /= np.hypot(*n)
            pp, qq = p @ n, q @ n
            overlap = min(pp.max(), qq.max()) - max(pp.min(), qq.min())
            if overlap <= 0.0:
                return overlap       # a separating axis
            depth = min(depth, overlap)
    return depth


def _closest(p, q):
    """Return (distance, point on p, point on q) of the closest vertex-edge pair."""
    best = (math.inf, None, None)
    for src, dst, swap in ((p, q, False), (q, p, True)):
        for v in src:
            for a, b in _edges(dst):
                d, w = _point_segment(v, a, b)
                if d < best[0]:
                    best = (d, w, v) if swap else (d, v, w)
    return best


def separation(p, q):
    """Signed distance of convex polygons p, q [m]: gap (> 0) or -penetration depth."""
    depth = _penetration(p, q)
    if depth > 0.0:
        return -depth
    return _closest(p, q)[0]


def _clip(subject, a, b):
    """Part of ``subject`` on the left of the directed line a -> b (counterclockwise clip)."""
    def side(v):
        return (b[0] - a[0]) * (v[1] - a[1]) - (b[1] - a[1]) * (v[0] - a[0])
    out = []
    for i in range(len(subject)):
        cur, nxt = subject[i], subject[(i + 1) % len(subject)]
        sc, sn = side(cur), side(nxt)
        if sc >= 0.0:
            out.append(cur)
        if (sc >= 0.0) != (sn >= 0.0):
            out.append(cur + (nxt - cur) * (sc / (sc - sn)))
    return out


def _ccw(poly):
    area2 = sum(poly[i][0] * poly[(i + 1) % len(poly)][1]
                - poly[(i + 1) % len(poly)][0] * poly[i][1] for i in range(len(poly)))
    return poly if area2 > 0.0 else poly[::-1]


def contact_point(p, q):
    """Return a point of contact of polygons p and q [m]: in the overlap, or mid-gap."""
    region = [np.asarray(v, float) for v in _ccw(np.asarray(p, float))]
    for a, b in _edges(_ccw(np.asarray(q, float))):
        region = _clip(region, a, b)
        if not region:
            break
    if len(region) >= 3:
        return np.mean(region, axis=0)
    _, a, b = _closest(np.asarray(p, float), np.asarray(q, float))
    return 0.5 * (a + b)


def outside(poly, workspace):
    """Return the indices of the vertices of ``poly`` outside ``workspace`` (x, y ranges)."""
    (x_lo, x_hi), (y_lo, y_hi) = workspace
    return [i for i, (x, y) in enumerate(poly)
            if not (x_lo <= x <= x_hi and y_lo <= y <= y_hi)]
