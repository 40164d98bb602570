"""Errors per method (paper Eq. 7): mean, SD, median, per distance, wearer and group."""

from __future__ import annotations

import numpy as np
import pandas as pd


def _stats(e: np.ndarray) -> dict:
    ok = np.isfinite(e)
    v = e[ok]
    return {"mean_deg": float(v.mean()) if v.size else float("nan"),
            "sd_deg": float(v.std(ddof=1)) if v.size > 1 else float("nan"),
            "median_deg": float(np.median(v)) if v.size else float("nan"),
            "n": int(v.size), "n_failed": int((~ok).sum())}


def summarise(errors: np.ndarray, fixations: pd.DataFrame) -> dict:
    """Per-method metrics from per-fixation errors (deg) of the test fixations."""
    res = _stats(errors)
    dist = fixations["distance_mm"].to_numpy()
    res["per_distance"] = {f"{d:g}": _stats(errors[dist == d]) for d in np.unique(dist)}
    wear = fixations["wearer"].to_numpy()
    res["per_wearer"] = {str(w): _stats(errors[wear == w]) for w in pd.unique(wear)}
    wm = np.array([v["mean_deg"] for v in res["per_wearer"].values()])
    res["wearer_means"] = {"mean_deg": float(np.nanmean(wm)),
                           "sd_deg": float(np.nanstd(wm, ddof=1)) if wm.size > 1 else float("nan")}
    if "group" in fixations.columns:
        grp = fixations["group"].astype(str).to_numpy()
        res["per_group"] = {g: _stats(errors[grp == g]) for g in pd.unique(grp)}
    return res


#: Below this spread across wearers of the mean stated radius (SD / mean) the radius carries
#: nothing of the wearer (``cornn`` without a calibration states the model card's): its
#: correlation with the wearers' errors is noise, reported as not applicable.
WEARER_CV_MIN = 0.02


def wearer_ceiling(u: dict) -> float:
    """The highest radius–error correlation across wearers that an :func:`uncertainty_stats`
    result's wearers allow (``wearer_correlation_ceiling``; NaN where not computed)."""
    return float(u.get("wearer_correlation_ceiling", float("nan")))


def _reliability(means: np.ndarray, se2: np.ndarray) -> float:
    """How reproducible the wearers' mean errors are: the share of their variance across
    wearers that their own fixations' scatter does not explain, 1 − mean(SE²) / var(means)
    (``se2``: the squared SE of each wearer's mean over their test fixations, taken as
    independent: correlated fixations make it read high, never low; NaN for a wearer with
    one). Where wearers differ by no more than that scatter it is near 0 (with 20 wearers,
    chance alone reads up to ≈ 0.5), and no radius can correlate with the wearers' mean
    errors by more than its square root (the attenuation ceiling)."""
    keep = np.isfinite(se2)
    m, v = means[keep], se2[keep]
    if m.size < 3 or np.var(m) == 0:
        return float("nan")
    return float(1.0 - np.mean(v) / np.var(m, ddof=1))


def wearer_blind(u: dict) -> bool:
    """Whether an :func:`uncertainty_stats` result's radius does not depend on the wearer."""
    cv = u.get("wearer_radius_cv", float("nan"))
    return bool(np.isfinite(cv) and cv < WEARER_CV_MIN)


def wearer_clustered_se(hit: np.ndarray, wearer: np.ndarray) -> float:
    """The SE of a fraction (``hit``'s mean) with the wearer as the sampling unit: a
    wearer's fixations share their bias, eye and field, so they fall inside a radius or
    outside it together, and a fixation-level SE (√(p(1 − p)/n)) would understate how much
    another draw of as many wearers would move the fraction. The ratio estimator's
    cluster-robust SE, √(G/(G − 1) · Σ (h_i − p·n_i)²) / Σ n_i (h_i, n_i: wearer i's hits
    and fixations, G wearers); NaN below two wearers."""
    h = np.asarray(hit, dtype=np.float64)
    if h.size == 0:
        return float("nan")
    _, inv = np.unique(np.asarray(wearer).astype(str), return_inverse=True)
    g = int(inv.max()) + 1
    if g < 2:
        return float("nan")
    hits = np.bincount(inv, weights=h, minlength=g)
    n = np.bincount(inv, minlength=g).astype(np.float64)
    p = hits.sum() / n.sum()
    return float(np.sqrt(g / (g - 1) * np.sum((hits - p * n) ** 2)) / n.sum())


def uncertainty_stats(errors: np.ndarray, radius: np.ndarray, fixations: pd.DataFrame,
                      coverage: float | None = None) -> dict:
    """How well a method's stated radius (deg) holds its errors (deg) on the test fixations.

    ``coverage`` (default :data:`pupil_gazecorr.correction.uncertainty.COVERAGE`) is what
    the radius states; reported: the fraction of errors within the radius (overall, per
    distance, per wearer; ``within_se`` its SE with the wearer as the unit,
    :func:`wearer_clustered_se`), within twice it, the mean radius, and the correlation across
    wearers of the mean radius with the mean error, and how much the mean radius varies
    across wearers (``wearer_radius_cv``, SD / mean: near 0 for a radius that knows nothing
    of the wearer, whose correlation is then noise). ``wearer_error_reliability`` says how
    reproducible the wearers' mean errors themselves are (:func:`_reliability`), and
    ``wearer_correlation_ceiling`` (its square root) the highest correlation any radius could
    reach with them: where the wearers' errors differ by chance alone it is low.
    """
    from ..correction.uncertainty import COVERAGE

    cov = COVERAGE if coverage is None else coverage
    ok = np.isfinite(errors) & np.isfinite(radius)
    e, r = errors[ok], radius[ok]

    wear = fixations["wearer"].to_numpy()
    wear_ok = wear[ok]

    def frac(mask: np.ndarray) -> dict:
        m = mask[ok]
        n = int(m.sum())
        hit = e[m] <= r[m]
        return {"within": float(np.mean(hit)) if n else float("nan"),
                "within_se": wearer_clustered_se(hit, wear_ok[m]),
                "within_2x": float(np.mean(e[m] <= 2 * r[m])) if n else float("nan"),
                "mean_radius_deg": float(np.mean(r[m])) if n else float("nan"), "n": n}

    out = {"stated_coverage": cov, **frac(np.ones(len(errors), bool))}
    dist = fixations["distance_mm"].to_numpy()
    out["per_distance"] = {f"{d:g}": frac(dist == d) for d in np.unique(dist)}
    per_w = {str(w): frac(wear == w) for w in pd.unique(wear)}
    out["per_wearer"] = per_w
    me, mr, se2 = [], [], []   # per wearer with a finite error: mean error, mean radius, SE²
    for w in pd.unique(wear):
        ew = errors[(wear == w) & ok]
        if ew.size:
            me.append(float(np.mean(ew)))
            mr.append(per_w[str(w)]["mean_radius_deg"])
            se2.append(float(np.var(ew, ddof=1)) / ew.size if ew.size > 1 else float("nan"))
    out["wearer_correlation"] = (float(np.corrcoef(me, mr)[0, 1])
                                 if len(me) > 2 and np.std(mr) > 0 and np.std(me) > 0 else float("nan"))
    out["wearer_radius_cv"] = (float(np.std(mr) / np.mean(mr)) if len(mr) > 1 and np.mean(mr) > 0
                               else float("nan"))
    rel = _reliability(np.asarray(me), np.asarray(se2))
    out["wearer_error_reliability"] = rel
    out["wearer_correlation_ceiling"] = (float(np.sqrt(max(rel, 0.0))) if np.isfinite(rel)
                                         else float("nan"))
    return out
