"""Wearer offsets ρ = (ρ_θ, ρ_φ), radians: paper Eq. 1–2 and Eq. 6 (our reading, pinned).

Convention: the corrected input is γ + ρ — the plugin adds ρ to the angular gaze
(θ, φ) before CorNN (and re-projects onto the screen plane, paper Eq. 3).

Eq. 1–2 (the training wearer's offset, and the Baseline's)::

    ρ = Σ wᵢ (τᵢ − γᵢ) / Σ wᵢ,   wᵢ = 1 / ‖tᵢ − C‖,   C = (0, 0, 2000) mm

τᵢ the target's angles, γᵢ the measured gaze angles, tᵢ the target in the camera frame.
Targets near 2 m straight ahead — where the device's mapping is right — count most.

Eq. 6 (the CalNN offset, all distances weighted equally)::

    ρ = mean over distance groups k of [ mean over i in k of (ġ'ᵢ − γᵢ) ]

ġ'ᵢ = CalNN(nᵢ, ṫᵢ) is the uncorrected gaze CalNN predicts for target ṫᵢ on plane nᵢ;
γᵢ the measured gaze. ġ' − γ is "what the training wearer's device would have measured"
minus "what this wearer's device measured", so γ + ρ is the input CorNN was trained on.

Non-finite rows (a gaze that missed its plane) are ignored, never propagated.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import numpy as np
import numpy.typing as npt

from .geometry import from_angular

FloatArray = npt.NDArray[np.float64]

#: The point the Eq. 1–2 weights centre on: 2 m straight ahead of the scene camera.
C_MM = (0.0, 0.0, 2000.0)


def _ang2(a: npt.ArrayLike, name: str) -> FloatArray:
    arr = np.asarray(a, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] < 2:
        raise ValueError(f"{name} must be (N, ≥2) angles (θ, φ[, d]), got shape {arr.shape}")
    return arr


def baseline_offset(gaze_ang: npt.ArrayLike, target_ang: npt.ArrayLike,
                    targets_mm: npt.ArrayLike | None = None,
                    c: npt.ArrayLike = C_MM) -> FloatArray:
    """Paper Eq. 1–2: the distance-weighted mean of τ − γ, shape (2,) radians.

    Parameters
    ----------
    gaze_ang : (N, ≥2) measured gaze angles γ (θ, φ[, d]), radians.
    target_ang : (N, ≥2) target angles τ, radians.
    targets_mm : (N, 3) targets in the camera frame; if None, rebuilt from
        ``target_ang`` when it carries d (N, 3).
    c : the weights' centre C, mm.
    """
    g, t = _ang2(gaze_ang, "gaze_ang"), _ang2(target_ang, "target_ang")
    if g.shape[0] != t.shape[0]:
        raise ValueError(f"gaze_ang has {g.shape[0]} rows, target_ang {t.shape[0]}")
    if targets_mm is None:
        if t.shape[1] < 3:
            raise ValueError("baseline_offset needs targets_mm or target_ang with d (N, 3)")
        targets_mm = from_angular(t[:, :3])
    p = np.asarray(targets_mm, dtype=np.float64).reshape(-1, 3)
    # A target within 1 mm of C would get an unbounded weight: cap it at 1/1 mm.
    w = 1.0 / np.maximum(np.linalg.norm(p - np.asarray(c, dtype=np.float64), axis=1), 1.0)
    diff = t[:, :2] - g[:, :2]
    ok = np.all(np.isfinite(diff), axis=1) & np.isfinite(w)
    if not ok.any():
        raise ValueError("baseline_offset: no finite fixation to compute an offset from")
    return np.sum(w[ok, None] * diff[ok], axis=0) / np.sum(w[ok])


class OffsetEstimate(NamedTuple):
    """An Eq. 6 offset with its spread.

    Attributes
    ----------
    offset : (2,) ρ, radians.
    sd : (2,) SD of the per-fixation differences (pooled within groups), radians.
    ci95 : (2, 2) 95 % interval of ρ per component (rows θ, φ; columns low, high), by a
        bootstrap over fixations within distance groups.
    n_used : fixations used (after outlier rejection).
    n_groups : distance groups.
    """

    offset: FloatArray
    sd: FloatArray
    ci95: FloatArray
    n_used: int
    n_groups: int


def _group_keys(distance_mm: FloatArray, round_to_mm: float | None) -> FloatArray:
    return distance_mm if not round_to_mm else np.round(distance_mm / round_to_mm) * round_to_mm


def _inliers(diff: FloatArray, keys: FloatArray, k_mad: float) -> npt.NDArray[np.bool_]:
    """Rows within ``k_mad`` scaled MADs of their group's median, per component."""
    keep = np.ones(len(diff), bool)
    for key in np.unique(keys):
        m = keys == key
        d = diff[m]
        med = np.median(d, axis=0)
        mad = 1.4826 * np.median(np.abs(d - med), axis=0)
        mad = np.maximum(mad, 1e-6)  # radians; a tight group keeps all its rows
        keep[m] = np.all(np.abs(d - med) <= k_mad * mad, axis=1)
    return keep


def _eq6(diff: FloatArray, keys: FloatArray, robust: str) -> FloatArray:
    stat = np.median if robust == "median" else np.mean
    groups = np.unique(keys)
    return np.mean([stat(diff[keys == k], axis=0) for k in groups], axis=0)


def calnn_offset(predicted_ang: npt.ArrayLike, gaze_ang: npt.ArrayLike, distance_mm: npt.ArrayLike,
                 robust: str = "mean", k_mad: float = 3.0, round_to_mm: float | None = None
                 ) -> FloatArray:
    """Paper Eq. 6: mean over distance groups of the group mean of ġ' − γ, shape (2,) rad.

    Parameters
    ----------
    predicted_ang : (N, ≥2) CalNN's predicted uncorrected gaze ġ' (θ, φ).
    gaze_ang : (N, ≥2) measured gaze γ.
    distance_mm : (N,) each fixation's nominal distance (the groups).
    robust : ``"mean"`` (Eq. 6 as written), ``"median"`` (group medians) or ``"mad"``
        (reject rows beyond ``k_mad`` scaled MADs of their group's median, then Eq. 6).
    round_to_mm : group distances rounded to this step (continuous distances).
    """
    return calnn_offset_estimate(predicted_ang, gaze_ang, distance_mm, robust, k_mad,
                                 round_to_mm, n_boot=0).offset


def calnn_offset_estimate(predicted_ang: npt.ArrayLike, gaze_ang: npt.ArrayLike,
                          distance_mm: npt.ArrayLike, robust: str = "mean", k_mad: float = 3.0,
                          round_to_mm: float | None = None, n_boot: int = 500,
                          seed: int = 0) -> OffsetEstimate:
    """:func:`calnn_offset` with its SD and a bootstrap 95 % interval (``n_boot`` resamples).

    The bootstrap resamples fixations within each distance group, so every resample keeps
    Eq. 6's equal weighting of distances.
    """
    if robust not in ("mean", "median", "mad"):
        raise ValueError(f"robust must be 'mean', 'median' or 'mad', got {robust!r}")
    p, g = _ang2(predicted_ang, "predicted_ang"), _ang2(gaze_ang, "gaze_ang")
    dist = np.asarray(distance_mm, dtype=np.float64).reshape(-1)
    if not (p.shape[0] == g.shape[0] == dist.shape[0]):
        raise ValueError(f"row counts differ: predicted {p.shape[0]}, gaze {g.shape[0]}, "
                         f"distance {dist.shape[0]}")
    diff = p[:, :2] - g[:, :2]
    ok = np.all(np.isfinite(diff), axis=1) & np.isfinite(dist)
    diff, keys = diff[ok], _group_keys(dist[ok], round_to_mm)
    if len(diff) == 0:
        raise ValueError("calnn_offset: no finite fixation to compute an offset from")
    if robust == "mad":
        keep = _inliers(diff, keys, k_mad)
        diff, keys = diff[keep], keys[keep]
    offset = _eq6(diff, keys, robust)
    groups = np.unique(keys)
    resid = np.concatenate([diff[keys == k] - diff[keys == k].mean(axis=0) for k in groups])
    dof = max(len(diff) - len(groups), 1)
    sd = np.sqrt(np.sum(resid ** 2, axis=0) / dof)
    ci = np.full((2, 2), np.nan)
    if n_boot > 0:
        rng = np.random.default_rng(seed)
        stat = np.median if robust == "median" else np.mean
        # All resamples of a group at once: (n_boot, group size, 2) → (n_boot, 2).
        per_group = [stat(diff[ix][rng.integers(0, len(ix), (n_boot, len(ix)))], axis=1)
                     for ix in (np.flatnonzero(keys == k) for k in groups)]
        boots = np.mean(per_group, axis=0)
        ci = np.percentile(boots, [2.5, 97.5], axis=0).T
    return OffsetEstimate(offset, sd, ci, int(len(diff)), int(len(groups)))


def calnn_predictions(calnn: Callable[[FloatArray], npt.ArrayLike], normals: npt.ArrayLike,
                      target_ang: npt.ArrayLike) -> FloatArray:
    """CalNN(n, ṫ) → ġ' (N, 3): the training wearer's uncorrected gaze for these targets.

    ``calnn`` is any (N, 6) → (N, 3) function of the model contract (an ONNX CalNN, a torch
    net's wrapper, an analytic oracle in tests).
    """
    x = np.concatenate([np.asarray(normals, np.float64).reshape(-1, 3),
                        np.asarray(target_ang, np.float64).reshape(-1, 3)], axis=1)
    return np.asarray(calnn(x), dtype=np.float64).reshape(-1, 3)


def rho_from_calnn(calnn: Callable[[FloatArray], npt.ArrayLike], normals: npt.ArrayLike,
                   target_ang: npt.ArrayLike, gaze_ang: npt.ArrayLike, distance_mm: npt.ArrayLike,
                   *, robust: str = "mean", k_mad: float = 3.0, round_to_mm: float | None = None,
                   n_boot: int = 0, seed: int = 0) -> OffsetEstimate:
    """The wearer offset ρ from calibration fixations through CalNN: paper Eq. 6.

    The one place where ρ comes from CalNN (the wizard, the evaluation's ``cornn+calnn``,
    the demo and training's methods all call it).

    Parameters
    ----------
    calnn : (N, 6) → (N, 3) contract function.
    normals : (N, 3) each fixation's screen normal (toward the camera).
    target_ang : (N, 3) each target as (θ, φ, d).
    gaze_ang : (N, ≥2) the measured gaze γ on each fixation's plane.
    distance_mm : (N,) the distance groups (Eq. 6 weights them equally).
    robust, k_mad, round_to_mm, n_boot, seed : as for :func:`calnn_offset_estimate`.
    """
    pred = calnn_predictions(calnn, normals, target_ang)
    return calnn_offset_estimate(pred, gaze_ang, distance_mm, robust, k_mad, round_to_mm,
                                 n_boot=n_boot, seed=seed)
