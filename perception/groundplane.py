"""The dominant ground plane of a height map, by robust regression.

Reference: P. W. Holland and R. E. Welsch, "Robust regression using iteratively reweighted
least-squares", Communications in Statistics 6(9), 1977, with Tukey's biweight (Beaton & Tukey
1974): Z = a + b x + c y is fitted to the measured cells, starting from the median height, with
weights w = (1 - (r / (4.685 s))^2)^2 for |r| < 4.685 s (s = 1.4826 MAD of the residuals), so hills,
pits and boxes -- a minority of the arena -- get zero weight.

The fitted plane is the reference of the traversability filters (heights relative to the ground)
and a consistency check of the calibration: flat ground lies at Z = 0 in the world frame, so a
plane far from Z = 0 or tilted means the baseline, the camera height or the camera attitude that
the calibration claims is not the one the images were taken with.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit


@dataclass(frozen=True)
class GroundPlane:
    a: float  # Z at x = y = 0 [m]
    b: float  # dZ/dx
    c: float  # dZ/dy
    sigma_m: float  # robust std of the inlier residuals [m]
    inlier_fraction: float

    @property
    def coefficients(self) -> tuple[float, float, float]:
        return (self.a, self.b, self.c)

    @property
    def tilt_deg(self) -> float:
        return float(np.degrees(np.arctan(np.hypot(self.b, self.c))))

    def height_at(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        return self.a + self.b * np.asarray(x) + self.c * np.asarray(y)

    def to_dict(self) -> dict:
        return {"a_m": self.a, "b": self.b, "c": self.c, "sigma_m": self.sigma_m,
                "inlier_fraction": self.inlier_fraction, "tilt_deg": self.tilt_deg}


@njit(cache=True, nogil=True)
def _median(values: np.ndarray) -> float:
    """np.median of a 1-D float64 array (the same value: the middle one, or the mean of the two
    middle ones), compiled: the fit takes a dozen medians of a few thousand values."""
    return np.median(values)


def fit_ground_plane(xs: np.ndarray, ys: np.ndarray, zs: np.ndarray, iterations: int = 6,
                     max_points: int = 6000) -> GroundPlane | None:
    """Robust plane through points (1-D arrays); None with fewer than 3 points.

    More than ``max_points`` points are thinned to an even subsample (every k-th point): three
    coefficients do not need tens of thousands of cells.
    """
    x = np.asarray(xs, dtype=np.float64).ravel()
    y = np.asarray(ys, dtype=np.float64).ravel()
    z = np.asarray(zs, dtype=np.float64).ravel()
    if x.size < 3:
        return None
    if x.size > max_points:
        k = int(np.ceil(x.size / max_points))
        x, y, z = x[::k], y[::k], z[::k]
    design = np.stack([np.ones_like(x), x, y], axis=1)
    coef = np.array([_median(z), 0.0, 0.0])
    w = np.ones_like(z)
    s = 1.0
    for _ in range(iterations):
        r = z - design @ coef
        s = max(1.4826 * float(_median(np.abs(r - _median(r)))), 1e-4)
        u = r / (4.685 * s)
        w = np.where(np.abs(u) < 1.0, (1.0 - u * u) ** 2, 0.0)
        if w.sum() < 3:
            break
        dw = design * w[:, None]
        try:
            coef = np.linalg.solve(dw.T @ design, dw.T @ z)  # weighted normal equations (3 x 3)
        except np.linalg.LinAlgError:
            break
    r = z - design @ coef
    inl = np.abs(r) < 4.685 * s
    sigma = 1.4826 * float(_median(np.abs(r[inl]))) if inl.any() else float("nan")
    return GroundPlane(float(coef[0]), float(coef[1]), float(coef[2]), sigma, float(inl.mean()))
