"""Pixels ↔ normalised image coordinates for the correction's hot paths.

Undistortion uses a table of the exact (iterated to 1e-14) undistortion on a 4-px grid,
interpolated bilinearly: ≤ 0.001° from the exact rays over the whole image (tested), and
it keeps the per-sample path free of per-call OpenCV overhead. Projection back to pixels
evaluates the rational distortion model in closed form (OpenCV's, 8 coefficients).

The table's ~78,000 nodes are solved by Newton's method on that closed form
(:func:`~pupil_gazecorr.core.lens.undistort_newton`), each node checked by projecting it
back; a node that does not come back within 1e-9 px, or a lens beyond 8 coefficients, is
left to OpenCV's iteration; every fourth node is solved from scratch, the rest start from
their interpolation (:func:`~pupil_gazecorr.core.lens.undistort_grid`). That is the same
answer (within 3e-15) in a twentieth of the time. It is built on its first use (the first
sample corrected), not with the corrector: a script that never reads gaze — status,
events, recordings — does not pay its ~0.05 s.
"""

from __future__ import annotations

import threading

import numpy as np
import numpy.typing as npt

from ..core.camera import CameraModel
from ..core.lens import distort_to_pixels, undistort_grid

FloatArray = npt.NDArray[np.float64]

#: Grid step (px) and margin beyond the image (px) of the undistortion table.
LUT_STEP = 4.0
LUT_PAD = 16.0


class LensTable:
    """One camera's undistortion table and closed-form projection.

    Attributes
    ----------
    camera : CameraModel
    lut : list of lists of [x, y]
        The table's normalised x and y per (row, column), as nested lists (the fastest
        scalar indexing in Python, for the per-sample path); built on first use.
    k : (fx, skew, cx, fy, cy)
    d : the 8 rational distortion coefficients (zero-padded)
    closed_form : bool
        Whether :meth:`project` can use the closed form (≤ 8 coefficients), else OpenCV.
    """

    def __init__(self, camera: CameraModel) -> None:
        self.camera = camera
        #: The last pixel centres in the image (the per-sample path compares with them).
        self.x_max, self.y_max = float(camera.width - 1), float(camera.height - 1)
        self._xs = np.arange(-LUT_PAD, camera.width + LUT_PAD + LUT_STEP, LUT_STEP)
        self._ys = np.arange(-LUT_PAD, camera.height + LUT_PAD + LUT_STEP, LUT_STEP)
        self.shape = (len(self._ys), len(self._xs))
        self._built = threading.Lock()     # the gaze thread and the caller may both ask first
        self._flat: tuple[FloatArray, FloatArray] | None = None
        self._lut: list[list[list[float]]] | None = None
        kmat = camera.camera_matrix
        dc = camera.dist_coefs
        d = np.zeros(8)
        d[:min(8, dc.size)] = dc[:8]
        self.closed_form = dc.size <= 8
        self.k = (float(kmat[0, 0]), float(kmat[0, 1]), float(kmat[0, 2]), float(kmat[1, 1]),
                  float(kmat[1, 2]))
        self.d = tuple(float(v) for v in d)

    def _build(self) -> tuple[tuple[FloatArray, FloatArray], list[list[list[float]]]]:
        with self._built:
            if self._lut is None or self._flat is None:
                und = undistort_grid(self.camera, self._xs, self._ys)
                self._flat = (np.ascontiguousarray(und[..., 0]).ravel(),  # the batch path's
                              np.ascontiguousarray(und[..., 1]).ravel())
                self._lut = und.tolist()   # [row][col] → [x, y]: the per-sample path's
            return self._flat, self._lut

    @property
    def lut(self) -> list[list[list[float]]]:
        """The table per node, ``[row][col]`` → ``[x, y]`` (built on first use)."""
        lut = self._lut
        return lut if lut is not None else self._build()[1]

    def inside(self, x: float, y: float) -> bool:
        """Whether a pixel lies in the image."""
        return 0.0 <= x <= self.x_max and 0.0 <= y <= self.y_max

    def undistort_one(self, x: float, y: float) -> tuple[float, float]:
        """One pixel (inside the table) → normalised (x/z, y/z)."""
        fx = (x + LUT_PAD) / LUT_STEP
        fy = (y + LUT_PAD) / LUT_STEP
        i = int(fx)
        j = int(fy)
        a = fx - i
        b = fy - j
        lut = self.lut
        r0, r1 = lut[j], lut[j + 1]
        p00, p01, p10, p11 = r0[i], r0[i + 1], r1[i], r1[i + 1]
        w00, w01, w10, w11 = (1 - a) * (1 - b), a * (1 - b), (1 - a) * b, a * b
        return (p00[0] * w00 + p01[0] * w01 + p10[0] * w10 + p11[0] * w11,
                p00[1] * w00 + p01[1] * w01 + p10[1] * w10 + p11[1] * w11)

    def nodes(self, *tables: FloatArray) -> list[list[list[float]]]:
        """The per-sample path's table: ``[row][col]`` → ``[x, y, *values]``, each node's
        normalised ray and its values in ``tables`` (flat, this grid) side by side. One
        sample reads four nodes: kept together, they are four memory look-ups rather than
        four per table, which matters where gaze jumps about the image and each look-up
        misses the cache (the learned stage, seven tables, on pixels in random order:
        1.54–1.59× its net's bare call with separate tables, 1.44–1.47× with one)."""
        if not tables:
            return self.lut
        rows, cols = self.shape
        return np.stack([*self.flat, *tables], 1).reshape(rows, cols, 2 + len(tables)).tolist()

    def weights_batch(self, px: npt.ArrayLike) -> tuple:
        """The bilinear weights of pixels (N, 2) in this table's grid: ``(k00, a, b, ok)``
        (flat index of each cell's top-left node, the fractions along x and y, and which
        pixels lie inside the table); for :meth:`interp` on this table or any table of
        the same grid (the wearer's, :mod:`.corrector`)."""
        p = np.asarray(px, dtype=np.float64).reshape(-1, 2)
        rows, cols = self.shape
        fx = (p[:, 0] + LUT_PAD) * (1.0 / LUT_STEP)
        fy = (p[:, 1] + LUT_PAD) * (1.0 / LUT_STEP)
        ok = (fx >= 0) & (fy >= 0) & (fx < cols - 1) & (fy < rows - 1)  # NaN compares False
        if not bool(ok.all()):
            fx = np.where(ok, fx, 0.0)
            fy = np.where(ok, fy, 0.0)
        i = fx.astype(np.intp)
        j = fy.astype(np.intp)
        return j * cols + i, fx - i, fy - j, ok

    def interp(self, table: FloatArray, weights: tuple) -> FloatArray:
        """A flat table of this grid interpolated at :meth:`weights_batch` (NaN outside)."""
        k00, a, b, ok = weights
        k10 = k00 + self.shape[1]
        # 1-D takes from flat tables: cheaper than 2-D fancy indexing
        top = table.take(k00) * (1 - a) + table.take(k00 + 1) * a
        bot = table.take(k10) * (1 - a) + table.take(k10 + 1) * a
        out = top * (1 - b) + bot * b
        if not bool(ok.all()):
            out = np.where(ok, out, np.nan)
        return out

    @property
    def flat(self) -> tuple[FloatArray, FloatArray]:
        """The table's normalised x and y at every node, flat (row-major; built on first
        use)."""
        flat = self._flat
        return flat if flat is not None else self._build()[0]

    def undistort_batch(self, px: npt.ArrayLike) -> FloatArray:
        """Pixels (N, 2) → normalised (N, 2) via the same table as the per-sample path.

        NaN for pixels outside the table (the image plus a 16-px margin) or not finite.
        """
        w = self.weights_batch(px)
        return np.stack([self.interp(t, w) for t in self.flat], 1)

    def project_one(self, xn: float, yn: float) -> tuple[float, float]:
        """Normalised (x/z, y/z) → distorted pixel."""
        if not self.closed_form:
            p = self.camera.points_to_pixels(np.array([xn, yn, 1.0]))
            return float(p[0]), float(p[1])
        return distort_to_pixels(xn, yn, self.k, self.d)

    def project_batch(self, xn: FloatArray, yn: FloatArray) -> FloatArray:
        """Normalised (N,), (N,) → distorted pixels (N, 2)."""
        if not self.closed_form:
            return self.camera.points_to_pixels(np.stack([xn, yn, np.ones_like(xn)], -1))
        return np.stack(distort_to_pixels(xn, yn, self.k, self.d), -1)
