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

