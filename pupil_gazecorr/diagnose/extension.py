"""A generic extension for structure that no registered effect explains.

When residual structure is left (``unexplained``), the model is extended anyway by a smooth,
low-order correction over the gaze direction from the eye — the basis the forward model
itself carries as a wearer's error field (``sim.effects`` ``smooth_field``: terms u, v, u²,
uv, v² with u = θ/30°, v = φ/30°, for θ and φ), so ``gazecorr simulate --model`` reproduces
exactly what was fitted. Structure along screen position, eccentricity, the gaze
direction or a lag toward the previous target shows over the visual field; what only
depends on distance or time this basis cannot hold, and its gain then says so (≤ 0, not kept).

Candidates, cross-validated on the same folds as the effects (:mod:`.heldout`):
order 1 (u, v: 4 coefficients), order 2 (all 10); for structure along
``direction_per_wearer`` also order 2 per wearer (10 per wearer, saved as per-wearer
effects). The correction enters linearly to first order, so it is fitted by weighted
least squares on the Jacobian of the forward model (camera-space angles) with respect to
the field's coefficients, together with a change of every wearer's offset. For each fold
the final model's fold fit gives the training residuals; the correction fitted to them
predicts the held-out fold. The simplest candidate within one standard error of the least
held-out error is chosen, and kept if it beats the final model in a one-sided paired
t-test at α/2.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt
from scipy import stats

from ..sim.effects import EFFECTS
from .fit import Effects, FixationData, effect_names, predict
from .heldout import HeldOut

FloatArray = npt.NDArray[np.float64]

NAME = "smooth_field"
BASIS = ("quadratic field over the gaze direction from the eye (u = theta/30 deg, "
         "v = phi/30 deg; terms u, v, u^2, uv, v^2 for theta and for phi)")
#: Columns of the 10 field coefficients used by each order.
ORDER_COLUMNS = {1: (0, 1, 5, 6), 2: tuple(range(10))}
STEP_DEG = 0.01
#: Ridge (relative to the mean diagonal) that keeps per-wearer fields well posed.
RIDGE = 1e-6


@dataclass
class ExtensionResult:
    """The fitted generic correction.

    Attributes
    ----------
    candidate : "global-1", "global-2" or "per-wearer-2".
    order : polynomial order.
    values : (10,) coefficients (degrees) of the global field (zeros if per wearer).
    per_wearer : {wearer: (10,) coefficients} for the per-wearer candidate.
    offsets_deg : (W, 2) offsets of the extended model.
    residuals_deg : (N, 2) whole-data residuals of the extended model.
    heldout_errors_deg : (N,) held-out errors of the extended model.
    gain_deg : held-out mean error of the final model minus the extended one's.
    p_value : one-sided paired t-test of that gain.
    kept : whether the extension helps (gain > 0 and p below α/2).
    cv_errors : held-out mean error per candidate.
    covariate : the leftover covariate it was fitted for.
    """

    candidate: str
    order: int
    values: FloatArray
    per_wearer: dict[str, FloatArray]
    offsets_deg: FloatArray
    residuals_deg: FloatArray
    heldout_errors_deg: FloatArray
    gain_deg: float
    p_value: float
    kept: bool
    cv_errors: dict[str, float] = field(default_factory=dict)
    covariate: str | None = None


def field_jacobian(data: FixationData, effect: Effects, values: FloatArray,
                   offsets_deg: FloatArray) -> FloatArray:
    """d(predicted θ, φ in degrees)/d(field coefficient) → (N, 2, 10)."""
    comp = (*effect_names(effect), NAME)
    v0 = np.concatenate([np.asarray(values, float), np.zeros(10)])
    p0 = predict(data, comp, v0, offsets_deg)
    jac = np.zeros((len(data), 2, 10))
    for j in range(10):
        v = v0.copy()
        v[len(values) + j] = STEP_DEG
        jac[:, :, j] = np.degrees(predict(data, comp, v, offsets_deg) - p0) / STEP_DEG
    return jac


def design(jac: FloatArray, wearer_idx: npt.NDArray[np.int64], n_w: int,
            cols: tuple[int, ...], per_wearer: bool) -> FloatArray:
    """Stacked design (2N, p): field columns, then θ and φ offset changes per wearer."""
    n = jac.shape[0]
    f = jac[:, :, list(cols)]                               # (N, 2, c)
    if per_wearer:
        c = len(cols)
        g = np.zeros((n, 2, n_w * c))
        for a in range(2):
            g[np.arange(n)[:, None], a, wearer_idx[:, None] * c + np.arange(c)] = f[:, a, :]
        f = g
    off = np.zeros((n, 2, 2 * n_w))
    off[np.arange(n), 0, wearer_idx] = 1.0
    off[np.arange(n), 1, n_w + wearer_idx] = 1.0
    x = np.concatenate([f, off], axis=2)
    return x.transpose(1, 0, 2).reshape(2 * n, -1)          # θ rows, then φ rows


def _solve(x: FloatArray, y: FloatArray, w: FloatArray) -> FloatArray:
    xw = x * w[:, None]
    a = xw.T @ xw
    a += np.eye(a.shape[0]) * RIDGE * max(float(np.mean(np.diag(a))), 1e-12)
    return np.linalg.solve(a, xw.T @ (y * w))


def _one_se_choice(results: dict, cv: dict[str, float], rows: npt.NDArray[np.bool_]) -> str:
    """The simplest candidate whose held-out error is within one standard error (of the
    paired difference) of the best one's: a bigger basis must earn its coefficients."""
    finite = {k: v for k, v in cv.items() if np.isfinite(v)}
    if not finite:
        return next(iter(cv))
    best = min(finite, key=finite.__getitem__)
    for k in results:                                   # candidates in order of size
        if k not in finite:
            continue
        d = results[k][3][rows] - results[best][3][rows]
        d = d[np.isfinite(d)]
        se = float(np.std(d, ddof=1) / np.sqrt(d.size)) if d.size > 1 else 0.0
        if finite[k] <= finite[best] + se:
            return k
    return best


def fit_extension(data: FixationData, effect: Effects, values: FloatArray,
                  offsets_deg: FloatArray, residuals: FloatArray, heldout: HeldOut,
                  groups: npt.NDArray[np.int64], weights: FloatArray, rows: npt.NDArray[np.bool_],
                  covariate: str | None, alpha: float) -> ExtensionResult | None:
    """Fit the candidates, pick by held-out error, test the gain (see the module docstring).

    ``residuals`` are the final model's whole-data residuals, ``heldout`` its cross-fit
    (fold fits in fold order), ``rows`` the fixations every model has held-out errors for.
    """
    n, n_w = len(data), len(data.wearers)
    if n < 40 or NAME not in EFFECTS:
        return None
    jac = field_jacobian(data, effect, values, np.nan_to_num(offsets_deg))
    widx = data.wearer_idx
    rw = np.tile(weights[widx], 2)
    cands = {"global-1": (1, False), "global-2": (2, False)}
    if covariate == "direction_per_wearer":
        cands["per-wearer-2"] = (2, True)
    folds = [f for f in range(int(groups.max()) + 1) if (groups == f).any()]
    fold_fits = dict(zip([f for f in folds if (groups != f).any()], heldout.fits))
    final_err = heldout.errors_deg
    results = {}
    for name, (order, per) in cands.items():
        cols = ORDER_COLUMNS[order]
        x = design(jac, widx, n_w, cols, per)
        ho = np.full((n, 2), np.nan)
        for f, ff in fold_fits.items():
            tr, te = np.flatnonzero(groups != f), np.flatnonzero(groups == f)
            ytr = ff.residuals_deg.T.ravel()                 # fold fit's own training rows
            xtr = x[np.r_[tr, tr + n]]
            ok = np.isfinite(ytr)
            coef = _solve(xtr[ok], ytr[ok], rw[np.r_[tr, tr + n]][ok])
            pred = x[np.r_[te, te + n]] @ coef
            r = heldout.residuals_deg[te] - np.stack([pred[:te.size], pred[te.size:]], 1)
            ho[te] = r
        err = np.hypot(ho[:, 0], ho[:, 1])
        results[name] = (order, per, x, err)
    cv = {k: float(np.mean(v[3][rows])) if rows.any() else float("nan")
          for k, v in results.items()}
    best = _one_se_choice(results, cv, rows)
    order, per, x, err = results[best]
    d = final_err[rows] - err[rows]
    d = d[np.isfinite(d)]
    gain = float(d.mean()) if d.size else 0.0
    p = (float(stats.ttest_1samp(d, 0.0, alternative="greater").pvalue)
         if d.size >= 3 and not np.allclose(d, 0) else 1.0)
    # the whole-data fit of the chosen candidate
    y = residuals.T.ravel()
    ok = np.isfinite(y)
    coef = _solve(x[ok], y[ok], rw[ok])
    fitted = x @ coef
    res = residuals - np.stack([fitted[:n], fitted[n:]], 1)
    cols = ORDER_COLUMNS[order]
    c = len(cols)
    vals = np.zeros(10)
    per_w: dict[str, FloatArray] = {}
    if per:
        for i, w in enumerate(data.wearers):
            v = np.zeros(10)
            v[list(cols)] = coef[i * c:(i + 1) * c]
            per_w[w] = v
        k = n_w * c
    else:
        vals[list(cols)] = coef[:c]
        k = c
    offsets = offsets_deg + np.stack([coef[k:k + n_w], coef[k + n_w:k + 2 * n_w]], 1)
    return ExtensionResult(best, order, vals, per_w, offsets, res, err, gain, p,
                           bool(gain > 0 and p < alpha / 2), cv, covariate)
