"""The paper's line-intersection (lambda) test, vectorised, with the UGV's clearance.

Reference: S. A. Iz, M. Unel, "An image-based path planning algorithm using a UAV equipped with
stereo vision", Section II.A g) (line intersection algorithm).

A trajectory segment from P1 to Q1 and an obstacle edge segment from P2 to Q2 are the lines

    L1 = P1 + lambda1 * d1,   d1 = Q1 - P1,        L2 = P2 + lambda2 * d2,   d2 = Q2 - P2.

They meet where P1 + lambda1 d1 = P2 + lambda2 d2, i.e. the 2 x 2 system

    [ d1  -d2 ] [lambda1, lambda2]^T = P2 - P1,

solved by Cramer's rule with D = d1 x d2 (2-D cross product, a x b = ax by - ay bx):

    lambda1 = ((P2 - P1) x d2) / D,      lambda2 = ((P2 - P1) x d1) / D.

The segments intersect iff both lambdas lie in [0, 1].  (The paper writes unit direction
vectors and the right-hand side as P1 - P2; with unit vectors the lambdas are lengths, and the
[0, 1] test needs the full segment vectors used here; the sign follows from the equation above.)
When D = 0 the segments are parallel; collinear overlapping segments count as intersecting.

The UGV's width: an edge of the visibility graph must also keep a distance of at least the
footprint radius R from every obstacle segment (the segments are fattened into capsules of
radius R).  Two segments that do not intersect are closest at an endpoint of one of them, so

    dist(S1, S2) = 0 if they intersect, else min(d(P1, S2), d(Q1, S2), d(P2, S1), d(Q2, S1)).

Everything is numpy broadcasting over (edges, segments): no Python loop over pairs.
"""

from __future__ import annotations

import numpy as np

_PARALLEL_EPS = 1e-12


def cross2(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """2-D cross product a x b over the last axis."""
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def lambda_parameters(p1: np.ndarray, q1: np.ndarray, p2: np.ndarray, q2: np.ndarray):
    """(lambda1, lambda2, D) for segment pairs, broadcasting over the leading axes.

    Where D == 0 (parallel) the lambdas are NaN.
    """
    d1 = q1 - p1
    d2 = q2 - p2
    r = p2 - p1
    den = cross2(d1, d2)
    with np.errstate(divide="ignore", invalid="ignore"):
        lam1 = np.where(np.abs(den) > _PARALLEL_EPS, cross2(r, d2) / den, np.nan)
        lam2 = np.where(np.abs(den) > _PARALLEL_EPS, cross2(r, d1) / den, np.nan)
    return lam1, lam2, den


def point_segment_distance(x: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance from points x to segments ab, broadcasting over the leading axes."""
    ab = b - a
    ax = x - a
    len2 = np.sum(ab * ab, axis=-1)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(len2 > 0.0, np.sum(ax * ab, axis=-1) / len2, 0.0)
    t = np.clip(t, 0.0, 1.0)
    nearest = a + t[..., None] * ab
    return np.hypot(x[..., 0] - nearest[..., 0], x[..., 1] - nearest[..., 1])


def segments_intersect(p1: np.ndarray, q1: np.ndarray, p2: np.ndarray, q2: np.ndarray) -> np.ndarray:
    """The paper's test: both lambdas in [0, 1]; collinear overlaps also count."""
    lam1, lam2, den = lambda_parameters(p1, q1, p2, q2)
    with np.errstate(invalid="ignore"):
        crossing = (lam1 >= 0.0) & (lam1 <= 1.0) & (lam2 >= 0.0) & (lam2 <= 1.0)
    parallel = np.abs(den) <= _PARALLEL_EPS
    if np.any(parallel):
        touch = np.minimum.reduce([
            point_segment_distance(p1, p2, q2), point_segment_distance(q1, p2, q2),
            point_segment_distance(p2, p1, q1), point_segment_distance(q2, p1, q1),
        ])
        crossing = crossing | (parallel & (touch <= 1e-12))
    return crossing


def segment_distance(p1: np.ndarray, q1: np.ndarray, p2: np.ndarray, q2: np.ndarray) -> np.ndarray:
    """Minimum distance between segments (0 where they intersect), broadcasting."""
    dist = np.minimum.reduce([
        point_segment_distance(p1, p2, q2), point_segment_distance(q1, p2, q2),
        point_segment_distance(p2, p1, q1), point_segment_distance(q2, p1, q1),
    ])
    return np.where(segments_intersect(p1, q1, p2, q2), 0.0, dist)


def edges_clear_of_segments(
    starts_m: np.ndarray, ends_m: np.ndarray, segments_m: np.ndarray, clearance_m: float
) -> np.ndarray:
    """bool (E,): edge e intersects no segment (lambda test) and keeps >= clearance_m from all.

    ``starts_m``/``ends_m`` (E, 2) or broadcastable to it; ``segments_m`` (M, 2, 2).
    """
    p1 = np.asarray(starts_m, dtype=np.float64)
    q1 = np.asarray(ends_m, dtype=np.float64)
    p1, q1 = np.broadcast_arrays(p1, q1)
    n_edges = p1.shape[0]
    seg = np.asarray(segments_m, dtype=np.float64).reshape(-1, 2, 2)
    if seg.shape[0] == 0 or n_edges == 0:
        return np.ones(n_edges, dtype=bool)
    p1e, q1e = p1[:, None, :], q1[:, None, :]
    p2, q2 = seg[None, :, 0, :], seg[None, :, 1, :]
    blocked = segments_intersect(p1e, q1e, p2, q2)
    if clearance_m > 0.0:
        near = np.minimum.reduce([
            point_segment_distance(p1e, p2, q2), point_segment_distance(q1e, p2, q2),
            point_segment_distance(p2, p1e, q1e), point_segment_distance(q2, p1e, q1e),
        ])
        blocked = blocked | (near < clearance_m)
    return ~np.any(blocked, axis=1)


def extend_segments(segments_m: np.ndarray, length_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Segments (M, 2, 2) extended by ``length_m`` at both ends: (start points (M, 2), end points (M, 2))."""
    seg = np.asarray(segments_m, dtype=np.float64).reshape(-1, 2, 2)
    direction_ab = seg[:, 1, :] - seg[:, 0, :]
    length = np.hypot(direction_ab[:, 0], direction_ab[:, 1])
    unit_ab = np.where(length[:, None] > 0.0, direction_ab / np.maximum(length, 1e-300)[:, None], 0.0)
    return seg[:, 0, :] - length_m * unit_ab, seg[:, 1, :] + length_m * unit_ab


def segment_end_candidates(segments_m: np.ndarray, clearance_m: float) -> np.ndarray:
    """Way-point candidates around the ends of obstacle segments: (4M, 2) points.

    A segment fattened by ``clearance_m`` (and extended by it at both ends, as in
    :func:`lift_corners`) is an obstacle of the visibility test like any other; the shortest way
    around it passes its ends. Each end gets two candidates, ``clearance_m`` beyond the end along
    the segment and ``clearance_m`` to either side of it: the corners of the extended, fattened
    segment. Zero-length segments give none.
    """
    seg = np.asarray(segments_m, dtype=np.float64).reshape(-1, 2, 2)
    ab = seg[:, 1, :] - seg[:, 0, :]
    length = np.hypot(ab[:, 0], ab[:, 1])
    seg, ab, length = seg[length > 0.0], ab[length > 0.0], length[length > 0.0]
    unit = ab / length[:, None]
    normal = np.stack([-unit[:, 1], unit[:, 0]], axis=1)
    out = [end + clearance_m * (outward + side * normal)
           for end, outward in ((seg[:, 0, :], -unit), (seg[:, 1, :], unit)) for side in (-1.0, 1.0)]
    return np.concatenate(out, axis=0) if seg.shape[0] else np.zeros((0, 2))


def lift_corners(
    corners_m: np.ndarray, segments_m: np.ndarray, clearance_m: float, iterations: int = 12
) -> tuple[np.ndarray, np.ndarray]:
    """Move corners away from nearby obstacle segments until they keep ``clearance_m`` from all.

    FAST corners sit on the obstacles; a way-point must sit at least the footprint radius away.
    The segments are first extended by the clearance at both ends, so that a lifted corner keeps
    the clearance from the edge *lines* near their ends, and the straight connection between two
    lifted corners of the same edge stays clear of that edge.  Each step moves a corner along the
    sum of the unit vectors pointing away from every (extended) segment closer than the clearance
    (from the nearest point on it; a corner lying on a segment is pushed away from the segment's
    far end, so a box corner moves out along the bisector), by the largest missing distance.
    Returns (lifted corners (N, 2), ok (N,) bool: clearance from the extended segments reached).

    This is the numpy reference; the planner runs the compiled ``stereopath.planning.corner_lift`` (same
    arithmetic per corner, the tests check the two agree bit for bit).
    """
    pts = np.array(corners_m, dtype=np.float64).reshape(-1, 2)
    seg = np.asarray(segments_m, dtype=np.float64).reshape(-1, 2, 2)
    if seg.shape[0] == 0 or pts.shape[0] == 0 or clearance_m <= 0.0:
        return pts, np.ones(pts.shape[0], dtype=bool)
    a, b = extend_segments(seg, clearance_m)
    a, b = a[None, :, :], b[None, :, :]
    ab = b - a
    len2 = np.maximum(np.sum(ab * ab, axis=-1), 1e-300)
    active = np.arange(pts.shape[0])
    for _ in range(iterations):
        if active.size == 0:
            break
        x = pts[active, None, :]
        t = np.clip(np.sum((x - a) * ab, axis=-1) / len2, 0.0, 1.0)
        nearest = a + t[..., None] * ab
        away = x - nearest
        dist = np.hypot(away[..., 0], away[..., 1])
        near = dist < clearance_m
        still = np.any(near, axis=1)
        active, x, near, dist, away = active[still], x[still], near[still], dist[still], away[still]
        if active.size == 0:
            break
        on_seg = dist <= 1e-9
        # on the segment: push away from its far end
        far = np.where((np.sum((x - a) ** 2, axis=-1) > np.sum((x - b) ** 2, axis=-1))[..., None], a, b)
        to_far = far - x
        to_far_n = np.maximum(np.hypot(to_far[..., 0], to_far[..., 1]), 1e-300)[..., None]
        with np.errstate(invalid="ignore", divide="ignore"):
            unit = np.where(on_seg[..., None], -to_far / to_far_n, away / np.maximum(dist, 1e-300)[..., None])
        direction = np.sum(np.where(near[..., None], unit, 0.0), axis=1)
        norm = np.hypot(direction[:, 0], direction[:, 1])
        missing = np.max(np.where(near, clearance_m - dist, 0.0), axis=1)
        move = (norm > 1e-9) & (missing > 0.0)
        pts[active[move]] += direction[move] / norm[move, None] * missing[move, None]
        active = active[move]
    dist_final = point_segment_distance(pts[:, None, :], a, b).min(axis=1)
    return pts, dist_final >= clearance_m * (1.0 - 1e-6)
