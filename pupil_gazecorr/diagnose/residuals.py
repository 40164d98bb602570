"""Residual study: is there structure left along a covariate, and how much?

For every covariate (distance, eccentricity, position on screen, screen tilt, time in the
session, direction to the previous target, each wearer's own quadratic field over the
gaze direction) the fitted model's residuals (θ, φ, degrees)
are regressed on a basis of that covariate (quantile bins; a 6 × 6 grid of bins for the
screen position; linear for the previous-target direction) on top of one intercept per
wearer, and an F-test says whether the basis explains more than noise would. These are
lack-of-fit tests on the full-data fit: what the model could already explain is removed.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import numpy.typing as npt
from scipy import stats

FloatArray = npt.NDArray[np.float64]

N_BINS = 6
GRID_BINS = 6


class Structure(NamedTuple):
    """Lack-of-fit along one covariate.

    Attributes
    ----------
    covariate : name.
    f : F statistic; p : its p-value; dof : numerator degrees of freedom.
    ss_deg2 : weighted sum of squares the covariate explains (structure size).
    rms_deg : RMS (over fixations) of the structure the basis fits, degrees.
    """

    covariate: str
    f: float
    p: float
    dof: int
    ss_deg2: float
    rms_deg: float


def _quantile_bins(x: FloatArray, n_bins: int) -> npt.NDArray[np.int64] | None:
    uniq = np.unique(np.round(x, 6))
    if uniq.size < 2 or np.ptp(x) < 1e-6:
        return None
    if uniq.size <= n_bins:
        return np.searchsorted(uniq, np.round(x, 6)).astype(np.int64)
    edges = np.quantile(x, np.linspace(0, 1, n_bins + 1)[1:-1])
    return np.searchsorted(np.unique(edges), x, side="right").astype(np.int64)


def covariate_basis(name: str, x: FloatArray) -> FloatArray | None:
    """Design columns (N, k) for a covariate, without an intercept; None if it does not vary."""
    if name == "direction_per_wearer":
        # quadratic terms only: the linear ones would absorb the registered global effects
        w = x[:, 0].astype(np.int64)
        u, v = x[:, 1] - x[:, 1].mean(), x[:, 2] - x[:, 2].mean()
        quad = np.stack([u * u, u * v, v * v], axis=1)
        quad -= quad.mean(axis=0)
        n_w = int(w.max()) + 1
        if n_w * 3 + 10 > x.shape[0] or np.ptp(quad, axis=0).min() < 1e-6:
            return None
        out = np.zeros((x.shape[0], n_w * 3))
        for j in range(3):
            out[np.arange(x.shape[0]), w * 3 + j] = quad[:, j]
        return out
    if name == "session":
        # one offset per (wearer, session) beyond the wearer's own: each wearer's first
        # session is the reference (the wearer intercepts span it)
        w, ses = x[:, 0].astype(np.int64), x[:, 1].astype(np.int64)
        uniq = np.unique(ses)
        first = {int(wi): int(ses[w == wi].min()) for wi in np.unique(w)}
        extra = [s for s in uniq if first[int(w[ses == s][0])] != s]
        if not extra:
            return None
        col = {int(s): j for j, s in enumerate(extra)}
        out = np.zeros((x.shape[0], len(extra)))
        keep = np.isin(ses, extra)
        out[np.flatnonzero(keep), [col[int(s)] for s in ses[keep]]] = 1.0
        return out
    if name == "previous_target":
        if np.ptp(x, axis=0).max() < 1e-6:
            return None
        return x - x.mean(axis=0)
    if x.ndim == 2:
        bu, bv = _quantile_bins(x[:, 0], GRID_BINS), _quantile_bins(x[:, 1], GRID_BINS)
        if bu is None or bv is None:
            return None
        b = bu * (bv.max() + 1) + bv
    else:
        if name == "tilt" and np.ptp(x) < 1.0:  # a fixed screen: nothing to learn from tilt
            return None
        b = _quantile_bins(x, N_BINS)
        if b is None:
            return None
    _, b = np.unique(b, return_inverse=True)
    onehot = np.zeros((x.shape[0], b.max() + 1))
    onehot[np.arange(x.shape[0]), b] = 1.0
    return onehot[:, 1:]  # drop one: the wearer intercepts span the constant


def lack_of_fit(residuals_deg: FloatArray, wearer_idx: npt.NDArray[np.int64],
                row_weights: FloatArray, name: str, x: FloatArray) -> Structure | None:
    """F-test of a covariate's basis on the residuals (both axes jointly)."""
    basis = covariate_basis(name, x)
    ok = np.all(np.isfinite(residuals_deg), axis=1)
    if basis is None or ok.sum() < basis.shape[1] + 10:
        return None
    w = row_weights[ok, None]
    widx = np.unique(wearer_idx[ok], return_inverse=True)[1]
    dummies = np.zeros((ok.sum(), widx.max() + 1))
    dummies[np.arange(ok.sum()), widx] = 1.0
    x0 = dummies * w
    x1 = np.hstack([dummies, basis[ok]]) * w
    y = residuals_deg[ok] * w
    rss0 = _rss(x0, y)
    rss1 = _rss(x1, y)
    q = 2 * (x1.shape[1] - x0.shape[1])
    dof2 = 2 * (y.shape[0] - x1.shape[1])
    if q <= 0 or dof2 <= 0:
        return None
    ss = max(rss0 - rss1, 0.0)
    f = (ss / q) / (rss1 / dof2)
    fit_vals = y - _resid(x1, y) - (y - _resid(x0, y))
    rms = float(np.sqrt(np.mean(np.sum((fit_vals / w) ** 2, axis=1))))
    return Structure(name, float(f), float(stats.f.sf(f, q, dof2)), q, ss, rms)


def conditional_gain(res_base: FloatArray, res_ext: FloatArray, wearer_idx: npt.NDArray[np.int64],
                     row_weights: FloatArray, name: str, x: FloatArray, k: int) -> float:
    """p-value that an extension still fits better once a covariate's basis is allowed for.

    Both models' residuals get the covariate's basis (and wearer intercepts) projected out;
    an F-test with the extension's ``k`` parameters compares what is left. A large p says the
    extension only mimicked the covariate's structure.
    """
    basis = covariate_basis(name, x)
    ok = np.all(np.isfinite(res_base), axis=1) & np.all(np.isfinite(res_ext), axis=1)
    if basis is None:
        basis = np.zeros((x.shape[0], 0))
    w = row_weights[ok, None]
    widx = np.unique(wearer_idx[ok], return_inverse=True)[1]
    dummies = np.zeros((ok.sum(), widx.max() + 1))
    dummies[np.arange(ok.sum()), widx] = 1.0
    xx = np.hstack([dummies, basis[ok]]) * w
    rb = _rss(xx, res_base[ok] * w)
    re = _rss(xx, res_ext[ok] * w)
    dof2 = 2 * ok.sum() - xx.shape[1] * 2 - k
    if dof2 <= 0 or k <= 0:
        return 1.0
    f = max(rb - re, 0.0) / k / (re / dof2)
    return float(stats.f.sf(f, k, dof2))


def overlap(change_deg: FloatArray, wearer_idx: npt.NDArray[np.int64], row_weights: FloatArray,
            name: str, x: FloatArray) -> float:
    """Fraction of a model change (base − extended prediction) inside a covariate's basis.

    Near 1: the extension moved the predictions along that covariate's structure (it may
    be mimicking it); near 0: it acted on something else.
    """
    basis = covariate_basis(name, x)
    ok = np.all(np.isfinite(change_deg), axis=1)
    if basis is None or not ok.any():
        return 0.0
    w = row_weights[ok, None]
    widx = np.unique(wearer_idx[ok], return_inverse=True)[1]
    dummies = np.zeros((ok.sum(), widx.max() + 1))
    dummies[np.arange(ok.sum()), widx] = 1.0
    y = change_deg[ok] * w
    r0 = _resid(dummies * w, y)
    total = float(np.sum(r0 ** 2))
    if total <= 0:
        return 0.0
    r1 = _resid(np.hstack([dummies, basis[ok]]) * w, y)
    return float(1.0 - np.sum(r1 ** 2) / total)


def _resid(x: FloatArray, y: FloatArray) -> FloatArray:
    coef, *_ = np.linalg.lstsq(x, y, rcond=None)
    return y - x @ coef


def _rss(x: FloatArray, y: FloatArray) -> float:
    return float(np.sum(_resid(x, y) ** 2))


def structure_table(residuals_deg: FloatArray, wearer_idx: npt.NDArray[np.int64],
                    row_weights: FloatArray, covariates: dict[str, FloatArray]
                    ) -> dict[str, Structure]:
    """Lack-of-fit along every covariate that varies in the data."""
    out = {}
    for name, x in covariates.items():
        s = lack_of_fit(residuals_deg, wearer_idx, row_weights, name, x)
        if s is not None:
            out[name] = s
    return out


def binned_means(x: FloatArray, residuals_deg: FloatArray, n_bins: int = 8
                 ) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Bin centres, mean residual (θ, φ) and its standard error per bin, for figures."""
    ok = np.all(np.isfinite(residuals_deg), axis=1) & np.isfinite(x)
    b = _quantile_bins(x[ok], n_bins)
    if b is None:
        return np.zeros(0), np.zeros((0, 2)), np.zeros((0, 2))
    _, b = np.unique(b, return_inverse=True)
    cnt = np.bincount(b)
    centre = np.bincount(b, x[ok]) / cnt
    r = residuals_deg[ok]
    mean = np.stack([np.bincount(b, r[:, a]) / cnt for a in range(2)], 1)
    sq = np.stack([np.bincount(b, r[:, a] ** 2) / cnt for a in range(2)], 1)
    se = np.sqrt(np.maximum(sq - mean ** 2, 0) / np.maximum(cnt - 1, 1)[:, None])
    return centre, mean, se
