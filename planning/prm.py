"""Probabilistic roadmap (PRM), seeded, on the inflated grid.

Reference: L. E. Kavraki, P. Svestka, J.-C. Latombe, M. H. Overmars, "Probabilistic roadmaps for
path planning in high-dimensional configuration spaces", IEEE Trans. Robotics and Automation
12(4), 1996.

1. Sample ``n_samples`` points uniformly over the map's area and keep those in free cells of
   the inflated grid (rejection sampling, drawn in batches from the given numpy Generator).
2. Add the start and the goal as nodes.  Join every node to its ``k`` nearest neighbours
   (Euclidean, brute force in blocks with numpy: no k-d tree dependency); the roadmap is the
   union of these pairs, undirected.
3. Keep an edge iff the straight segment is free on the inflated grid
   (``stereopath.planning.raster.segment_free``: every cell it touches is free).
4. Shortest path from start to goal on the roadmap (A* on CSR, ``stereopath.planning.graph_search``).

All randomness comes from the ``numpy.random.Generator`` handed to the planner; the same
generator state and the same problem give the same path, bit for bit.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from stereopath.planning.graph_search import astar_csr, edges_to_csr
from stereopath.planning.grid_query import prepare_grid_query
from stereopath.planning.problem import GridMap, PlanProblem, PlanResult, failure, success
from stereopath.planning.raster import segments_free


def sample_free_points(
    grid: GridMap, blocked: np.ndarray, n_samples: int, rng: np.random.Generator, max_batches: int = 64
) -> tuple[np.ndarray, int]:
    """Up to ``n_samples`` uniform world points in free inflated cells; returns (points, draws)."""
    x_min, x_max, y_min, y_max = grid.extent_m
    kept: list[np.ndarray] = []
    have = 0
    draws = 0
    free_fraction = max(1.0 - float(blocked.mean()), 1e-3)
    for _ in range(max_batches):
        if have >= n_samples:
            break
        batch = int(min(4 * n_samples, max(64, 1.2 * (n_samples - have) / free_fraction)))
        pts = np.column_stack([rng.uniform(x_min, x_max, batch), rng.uniform(y_min, y_max, batch)])
        draws += batch
        rc = grid.world_to_cell(pts)
        rows, cols = blocked.shape
        inside = (rc[:, 0] >= 0) & (rc[:, 0] < rows) & (rc[:, 1] >= 0) & (rc[:, 1] < cols)
        ok = np.zeros(batch, dtype=bool)
        ok[inside] = ~blocked[rc[inside, 0], rc[inside, 1]]
        pts = pts[ok][: n_samples - have]
        kept.append(pts)
        have += pts.shape[0]
    if not kept:
        return np.zeros((0, 2)), draws
    return np.concatenate(kept, axis=0), draws


def knn_pairs(xy: np.ndarray, k: int, block: int = 512) -> np.ndarray:
    """Undirected pairs (i < j) joining each point to its k nearest others; sorted, unique."""
    n = xy.shape[0]
    k_eff = min(k, n - 1)
    if k_eff <= 0:
        return np.zeros((0, 2), dtype=np.int64)
    out: list[np.ndarray] = []
    for lo in range(0, n, block):
        hi = min(n, lo + block)
        # exact differences (no BLAS): the neighbour choice is then bit-reproducible
        d2 = (xy[lo:hi, None, 0] - xy[None, :, 0]) ** 2 + (xy[lo:hi, None, 1] - xy[None, :, 1]) ** 2
        d2[np.arange(hi - lo), np.arange(lo, hi)] = np.inf  # no self loops
        nbr = np.argpartition(d2, k_eff - 1, axis=1)[:, :k_eff]
        src = np.repeat(np.arange(lo, hi), k_eff)
        out.append(np.column_stack([src, nbr.reshape(-1)]))
    pairs = np.concatenate(out, axis=0)
    pairs = np.sort(pairs, axis=1)
    codes = np.unique(pairs[:, 0] * n + pairs[:, 1])
    return np.column_stack([codes // n, codes % n]).astype(np.int64)


@dataclass
class PRMPlanner:
    """Seeded PRM.  Pass ``rng`` (a numpy Generator) or ``seed`` (-> ``np.random.default_rng(seed)``)."""

    rng: np.random.Generator | None = None
    seed: int | None = None
    n_samples: int = 1000
    k: int = 10
    name: str = "prm"
    _rng: np.random.Generator = field(init=False, repr=False)

    def __post_init__(self) -> None:
        if self.rng is not None and not isinstance(self.rng, np.random.Generator):
            raise ValueError(f"rng must be a numpy.random.Generator, got {type(self.rng).__name__}")
        if self.rng is None and self.seed is None:
            raise ValueError("prm needs its randomness passed in: give rng=np.random.Generator or seed=int")
        if self.rng is not None and self.seed is not None:
            raise ValueError("give either rng or seed to prm, not both")
        if self.seed is not None and (isinstance(self.seed, bool) or not isinstance(self.seed, (int, np.integer))
                                      or self.seed < 0):
            raise ValueError(f"seed must be an int >= 0, got {self.seed!r}")
        if isinstance(self.n_samples, bool) or not isinstance(self.n_samples, (int, np.integer)) or not (
            1 <= self.n_samples <= 200_000
        ):
            raise ValueError(f"n_samples must be an int in [1, 200000], got {self.n_samples!r}")
        if isinstance(self.k, bool) or not isinstance(self.k, (int, np.integer)) or not (1 <= self.k <= 200):
            raise ValueError(f"k must be an int in [1, 200], got {self.k!r}")
        self._rng = self.rng if self.rng is not None else np.random.default_rng(int(self.seed))

    def plan(self, problem: PlanProblem) -> PlanResult:
        t0 = time.perf_counter()
        query = prepare_grid_query(problem, self.name, 0.0)
        if isinstance(query, PlanResult):
            return failure(self.name, query.reason, time.perf_counter() - t0)
        grid = query.grid
        samples, draws = sample_free_points(grid, query.blocked, int(self.n_samples), self._rng)
        nodes = np.concatenate([np.asarray([problem.start_xy_m, problem.goal_xy_m], dtype=np.float64), samples])
        pairs = knn_pairs(nodes, int(self.k))
        rc = grid.world_to_cell_float(nodes)
        seg = np.ascontiguousarray(np.concatenate([rc[pairs[:, 0]], rc[pairs[:, 1]]], axis=1))
        ok = segments_free(query.blocked, seg) if seg.shape[0] else np.zeros(0, dtype=bool)
        edges = pairs[ok]
        lengths = np.hypot(*(nodes[edges[:, 0]] - nodes[edges[:, 1]]).T) if edges.shape[0] else np.zeros(0)
        indptr, indices, weights = edges_to_csr(nodes.shape[0], edges, lengths)
        path, _, expansions = astar_csr(indptr, indices, weights, nodes, 0, 1)
        stats = {
            "samples": float(samples.shape[0]),
            "sample_draws": float(draws),
            "graph_nodes": float(nodes.shape[0]),
            "graph_edges": float(edges.shape[0]),
            "edges_checked": float(pairs.shape[0]),
            "expansions": float(expansions),
        }
        if path.shape[0] == 0:
            return failure(self.name, "no path: start and goal are not connected on the roadmap",
                           time.perf_counter() - t0, stats)
        return success(self.name, nodes[path], time.perf_counter() - t0, stats)
