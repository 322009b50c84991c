"""`LandmarkWarp`: a smooth map of the plane that takes source landmarks to target landmarks.

An affine part fitted by least squares, plus Gaussian radial functions
that take up what the affine map leaves over (with a little ridge, so that
landmarks that disagree bend the map gently instead of folding it). Far
from every landmark only the affine part remains: the back of the head
follows the face's overall size without ripples.

It is pure numpy on float64 and deterministic: the same landmarks give the
same map at both ends of a call.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

#: Reach of one landmark's pull, in model units (1 = 10 cm).
SIGMA = 0.14
RIDGE = 2e-3


class LandmarkWarp:
    def __init__(
        self, sources: np.ndarray, targets: np.ndarray, sigma: float = SIGMA, ridge: float = RIDGE
    ) -> None:
        src = np.asarray(sources, np.float64)
        dst = np.asarray(targets, np.float64)
        if src.shape != dst.shape or src.ndim != 2 or src.shape[1] != 2 or src.shape[0] < 3:
            raise ValueError("a warp needs matching (N, 2) sources and targets, N >= 3")
        self.sources = src
        self.sigma = sigma
        design = np.c_[src, np.ones(len(src))]
        self.affine, *_ = np.linalg.lstsq(design, dst, rcond=None)  # (3, 2)
        residual = dst - design @ self.affine
        kernel = self._kernel(src)
        self.weights = np.linalg.solve(kernel + ridge * np.eye(len(src)), residual)

    def _kernel(self, points: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
        d2: npt.NDArray[np.float64] = ((points[:, None, :] - self.sources[None, :, :]) ** 2).sum(axis=-1)
        return np.exp(-d2 / (2 * self.sigma * self.sigma))

    def kernel(self, points: np.ndarray) -> np.ndarray:
        """The radial functions at (N, 2) `points`: (N, sources), what `__call__` may be given back for
        points it warps again and again (a mesh's rest positions: the sources are the same every time)."""
        return self._kernel(np.atleast_2d(np.asarray(points, np.float64)))

    def __call__(self, points: np.ndarray, kernel: np.ndarray | None = None) -> np.ndarray:
        """Warped (N, 2) points (float64); `kernel`, if given, is `self.kernel(points)` (for up to
        20,000 points: the same numbers, without computing it)."""
        pts = np.atleast_2d(np.asarray(points, np.float64))
        if kernel is not None:
            if kernel.shape != (len(pts), len(self.sources)) or len(pts) > 20000:
                raise ValueError(f"a kernel for {len(pts)} points is ({len(pts)}, {len(self.sources)})")
            warped: np.ndarray = np.c_[pts, np.ones(len(pts))] @ self.affine + kernel @ self.weights
            return warped
        out = np.empty_like(pts)
        for start in range(0, len(pts), 20000):  # bounded memory for texture-sized grids
            chunk = pts[start : start + 20000]
            out[start : start + 20000] = (
                np.c_[chunk, np.ones(len(chunk))] @ self.affine + self._kernel(chunk) @ self.weights
            )
        return out

    def residual(self, points: np.ndarray) -> np.ndarray:
        """The non-affine part of the displacement at `points`."""
        pts = np.atleast_2d(np.asarray(points, np.float64))
        return self._kernel(pts) @ self.weights

    def jacobian(self, points: np.ndarray) -> np.ndarray:
        """(N, 2, 2) derivatives of the warped (x, y) (rows) by the point's (x, y) (columns)."""
        pts = np.atleast_2d(np.asarray(points, np.float64))
        kernel = self._kernel(pts)
        out = np.empty((len(pts), 2, 2))
        for j in range(2):
            slope = kernel * (self.sources[None, :, j] - pts[:, j, None]) / (self.sigma * self.sigma)
            out[:, :, j] = self.affine[j] + slope @ self.weights
        return out

    def local_scale(self, point: tuple[float, float]) -> float:
        """How much the warp enlarges the face around `point` (square root of the Jacobian's determinant)."""
        return float(np.sqrt(abs(np.linalg.det(self.jacobian(np.array([point[:2]]))[0]))))

    def scale(self) -> float:
        """The affine part's mean scale (square root of its determinant)."""
        return float(np.sqrt(abs(np.linalg.det(self.affine[:2]))))
