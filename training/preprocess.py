"""Preprocessing exactly as the paper (§3.2): angular coordinates, offset, augmentation.

1. Gaze pixels → undistorted rays → intersected with the fixation's screen plane → ġ,
   in angular coordinates (θ, φ, d); targets → ṫ.
2. The training wearer's offset ρ (Eq. 1–2, the weighted mean of target − gaze angles)
   is added to ġ's angles and the point re-projected onto the screen plane (Eq. 3): ġ'.
3. Augmentation: for each fixation, ``count`` simulated screen orientations n⁺ within
   ``max_deg`` of the line from the target to the camera O; the plane (t, n⁺) still holds
   the target, and the gaze keeps its θ, φ (the device's gaze ray does not depend on the
   screen) while d moves onto the new plane.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import numpy.typing as npt

from pupil_gazecorr.core.dataset import Dataset
from pupil_gazecorr.core.geometry import from_angular, look_at_normal, normalize, reproject_onto_plane
from pupil_gazecorr.core.offsets import baseline_offset

FloatArray = npt.NDArray[np.float64]


class Samples(NamedTuple):
    """Network samples in the model contract's frame.

    Attributes
    ----------
    normal : (N, 3) unit screen normals (toward the camera).
    gaze : (N, 3) ġ' = (θ', φ', d'), the offset gaze on the plane.
    target : (N, 3) ṫ = (θ, φ, d).
    fixation : (N,) index of the fixation each sample came from (augmented copies share it).
    """

    normal: FloatArray
    gaze: FloatArray
    target: FloatArray
    fixation: npt.NDArray[np.int64]

    def __len__(self) -> int:
        return len(self.fixation)

    def cornn_xy(self) -> tuple[FloatArray, FloatArray]:
        """CorNN: (n, ġ') → ṫ."""
        return np.concatenate([self.normal, self.gaze], 1), self.target

    def calnn_xy(self) -> tuple[FloatArray, FloatArray]:
        """CalNN: (n, ṫ) → ġ'."""
        return np.concatenate([self.normal, self.target], 1), self.gaze

    def xy(self, kind: str) -> tuple[FloatArray, FloatArray]:
        if kind == "cornn":
            return self.cornn_xy()
        if kind == "calnn":
            return self.calnn_xy()
        raise ValueError(f"unknown model kind {kind!r} (cornn or calnn)")

    def take(self, idx: npt.ArrayLike) -> Samples:
        return Samples(self.normal[idx], self.gaze[idx], self.target[idx], self.fixation[idx])


def cone_normals(axis: npt.ArrayLike, max_deg: float, rng: np.random.Generator,
                 count: int | None = None) -> FloatArray:
    """Unit vectors uniform on the spherical cap of half-angle ``max_deg`` about each axis.

    ``axis`` (N, 3) → (N, 3), or (N, count, 3) when ``count`` is given.
    """
    axis = normalize(axis)
    shape = axis.shape[:-1] + ((count,) if count is not None else ())
    cos_a = rng.uniform(np.cos(np.radians(max_deg)), 1.0, shape)
    psi = rng.uniform(0.0, 2 * np.pi, shape)
    sin_a = np.sqrt(1.0 - cos_a ** 2)
    ax = axis if count is None else axis[:, None, :]
    # An orthonormal frame (e1, e2, axis) per fixation.
    helper = np.where(np.abs(ax[..., 0:1]) < 0.9, np.array([1.0, 0, 0]), np.array([0, 1.0, 0]))
    e1 = normalize(np.cross(ax, helper))
    e2 = np.cross(ax, e1)
    return (cos_a[..., None] * ax + sin_a[..., None] * (np.cos(psi)[..., None] * e1
                                                          + np.sin(psi)[..., None] * e2))


def apply_offset(gaze_ang: npt.ArrayLike, offset: npt.ArrayLike, plane_point: npt.ArrayLike,
                 plane_normal: npt.ArrayLike) -> FloatArray:
    """Paper Eq. 3: add ρ to θ, φ and re-project onto the screen plane (new d)."""
    g = np.array(gaze_ang, dtype=np.float64, copy=True)
    g[..., :2] += np.asarray(offset, dtype=np.float64)
    return reproject_onto_plane(g, plane_point, plane_normal)


def prepare(dataset: Dataset, offset: npt.ArrayLike | None = None
            ) -> tuple[Samples, FloatArray, npt.NDArray[np.bool_]]:
    """Dataset → un-augmented samples, the offset used and the mask of usable fixations.

    ``offset`` defaults to the dataset's own Eq. 1–2 offset (the training wearer's,
    :func:`pupil_gazecorr.core.offsets.baseline_offset`).
    Fixations whose gaze ray misses the screen plane are dropped (mask False).
    """
    target = dataset.target_angular()
    gaze = dataset.gaze_angular()
    normal = dataset.normals()
    ok = np.all(np.isfinite(gaze), axis=1) & np.all(np.isfinite(target), axis=1)
    tmm = dataset.targets_mm()
    rho = (baseline_offset(gaze[ok], target[ok], tmm[ok]) if offset is None
           else np.asarray(offset, dtype=np.float64).reshape(2))
    gp = apply_offset(gaze, rho, tmm, normal)
    ok &= np.all(np.isfinite(gp), axis=1)
    idx = np.flatnonzero(ok)
    return Samples(normal[ok], gp[ok], target[ok], idx.astype(np.int64)), rho, ok


def augment(samples: Samples, count: int = 201, max_deg: float = 60.0, seed: int = 0,
            keep_original: bool = True) -> Samples:
    """Add ``count`` simulated orientations n⁺ per fixation (vectorised).

    Each n⁺ lies within ``max_deg`` of the line from the target to the camera; the gaze
    keeps θ', φ' and is re-projected onto the plane (t, n⁺); the target is unchanged.
    Copies whose gaze ray would miss the new plane are dropped.
    """
    if count <= 0:
        return samples
    rng = np.random.default_rng(seed)
    tmm = from_angular(samples.target)
    normals = cone_normals(look_at_normal(tmm), max_deg, rng, count)          # (N, count, 3)
    rep = np.broadcast_to(samples.gaze[:, None, :], normals.shape)
    gaze = reproject_onto_plane(rep, tmm[:, None, :], normals)          # (N, count, 3)
    target = np.broadcast_to(samples.target[:, None, :], normals.shape)
    fix = np.broadcast_to(samples.fixation[:, None], normals.shape[:2])
    parts = [Samples(normals.reshape(-1, 3), gaze.reshape(-1, 3), target.reshape(-1, 3),
                     fix.reshape(-1))]
    if keep_original:
        parts.insert(0, samples)
    out = Samples(*(np.concatenate(f) for f in zip(*parts)))
    ok = np.all(np.isfinite(out.gaze), axis=1)
    return out.take(np.flatnonzero(ok)) if not ok.all() else out


def split_by_location(target_mm: npt.ArrayLike, val_fraction: float, block_mm: float, seed: int
                      ) -> npt.NDArray[np.bool_]:
    """Validation mask by fixation location: whole spatial blocks of ``block_mm`` go to
    validation, so no augmented copy (nor a near neighbour) of a validation fixation trains.
    """
    t = np.asarray(target_mm, dtype=np.float64)
    cells = np.floor(t / block_mm).astype(np.int64)
    _, block = np.unique(cells, axis=0, return_inverse=True)
    block = block.reshape(-1)
    rng = np.random.default_rng(seed)
    order = rng.permutation(block.max() + 1)
    sizes = np.bincount(block)[order]
    chosen = order[np.cumsum(sizes) <= val_fraction * len(t)]
    return np.isin(block, chosen)
