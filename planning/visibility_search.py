"""Compiled A* over the implicit visibility graph of ``stereopath.planning.image_based`` (numba).

Reference: Hart, Nilsson & Raphael 1968 (A*); the edge test is the paper's lambda test with the
footprint clearance, exactly as written out (and vectorised with numpy) in
``stereopath.planning.visibility`` -- the same formulas in the same order, per pair, with an early exit at
the first blocking segment and a bounding-box rejection (boxes further apart than the
clearance cannot be closer than it).  The numpy version is the reference the tests compare with.

The graph is complete over the nodes; the edges of a node are tested when it is expanded, and
only towards open nodes whose cost would improve.  Node 0 is the start, node 1 the goal.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from stereopath.planning._heap import heap_new, heap_pop, heap_push, walk_parents
from stereopath.planning.raster import segment_free

_PARALLEL_EPS = 1e-12


@njit(cache=True, inline="always")
def _point_segment_distance(x, y, ax, ay, bx, by):
    abx = bx - ax
    aby = by - ay
    len2 = abx * abx + aby * aby
    t = 0.0
    if len2 > 0.0:
        t = ((x - ax) * abx + (y - ay) * aby) / len2
    t = min(max(t, 0.0), 1.0)
    return math.hypot(x - (ax + t * abx), y - (ay + t * aby))


@njit(cache=True)
def edge_clear(px, py, qx, qy, seg, clearance):
    """True iff segment p-q crosses no segment of ``seg`` (M, 2, 2) and keeps >= clearance from all."""
    lo_x = min(px, qx) - clearance
    hi_x = max(px, qx) + clearance
    lo_y = min(py, qy) - clearance
    hi_y = max(py, qy) + clearance
    d1x = qx - px
    d1y = qy - py
    for m in range(seg.shape[0]):
        ax = seg[m, 0, 0]
        ay = seg[m, 0, 1]
        bx = seg[m, 1, 0]
        by = seg[m, 1, 1]
        if max(ax, bx) < lo_x or min(ax, bx) > hi_x or max(ay, by) < lo_y or min(ay, by) > hi_y:
            continue
        d2x = bx - ax
        d2y = by - ay
        rx = ax - px
        ry = ay - py
        den = d1x * d2y - d1y * d2x
        if abs(den) > _PARALLEL_EPS:
            lam1 = (rx * d2y - ry * d2x) / den
            lam2 = (rx * d1y - ry * d1x) / den
            if 0.0 <= lam1 <= 1.0 and 0.0 <= lam2 <= 1.0:
                return False
        near = min(
            min(_point_segment_distance(px, py, ax, ay, bx, by), _point_segment_distance(qx, qy, ax, ay, bx, by)),
            min(_point_segment_distance(ax, ay, px, py, qx, qy), _point_segment_distance(bx, by, px, py, qx, qy)),
        )
        if abs(den) <= _PARALLEL_EPS and near <= 1e-12:
            return False  # collinear and touching
        if clearance > 0.0 and near < clearance:
            return False
    return True


@njit(cache=True)
def visibility_astar(nodes, seg, clearance, blocked, use_grid, x0, y0, cell):
    """Returns (node path 0 -> 1 or empty, cost, expansions, pairs tested, edges valid)."""
    n = nodes.shape[0]
    g = np.full(n, np.inf)
    parent = np.full(n, -1, np.int64)
    closed = np.zeros(n, np.bool_)
    h = np.empty(n)
    for i in range(n):
        h[i] = math.hypot(nodes[i, 0] - nodes[1, 0], nodes[i, 1] - nodes[1, 1])
    keys, ties, vals = heap_new(256)
    size = 0
    g[0] = 0.0
    keys, ties, vals, size = heap_push(keys, ties, vals, size, h[0], 0.0, 0)
    expansions = 0
    tested = 0
    valid = 0
    found = False
    while size > 0:
        u, _, size = heap_pop(keys, ties, vals, size)
        if closed[u]:
            continue
        closed[u] = True
        expansions += 1
        if u == 1:
            found = True
            break
        ux = nodes[u, 0]
        uy = nodes[u, 1]
        for v in range(n):
            if closed[v]:
                continue
            d = math.hypot(nodes[v, 0] - ux, nodes[v, 1] - uy)
            ng = g[u] + d
            if not ng < g[v]:
                continue
            tested += 1
            if not edge_clear(ux, uy, nodes[v, 0], nodes[v, 1], seg, clearance):
                continue
            if use_grid and not segment_free(blocked, (uy - y0) / cell, (ux - x0) / cell,
                                             (nodes[v, 1] - y0) / cell, (nodes[v, 0] - x0) / cell):
                continue
            valid += 1
            g[v] = ng
            parent[v] = u
            keys, ties, vals, size = heap_push(keys, ties, vals, size, ng + h[v], -ng, v)
    if not found:
        return np.zeros(0, np.int64), np.inf, expansions, tested, valid
    return walk_parents(parent, 0, 1), g[1], expansions, tested, valid
