"""The paper's split: per wearer and distance, a 3 × 3 subset of the targets calibrates.

:func:`calibration_mask`: columns {0, 4, 9} × rows {0, 4, 7} of the 10 × 8 desk grid (9
per distance, 45 per wearer); all other fixations are the *test* set (355 per wearer).
Without grid columns, the fixations nearest the 3 × 3 points of each group's distinct
screen positions.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
import pandas as pd

#: Columns and rows of the desk grid that form the calibration subset (per distance).
CALIB_COLUMNS = (0, 4, 9)
CALIB_ROWS = (0, 4, 7)


def _pick3(values: np.ndarray) -> np.ndarray:
    """Three of the sorted unique values: first, middle (lower), last."""
    u = np.unique(values)
    return u[np.unique(np.round(np.linspace(0, len(u) - 1, 3)).astype(int))]


def calibration_mask(fixations: pd.DataFrame) -> npt.NDArray[np.bool_]:
    """Boolean mask of the calibration fixations (the rest is the test set).

    Per wearer and distance: with ``target_col``/``target_row`` columns (the desk grid),
    the targets at columns {0, 4, 9} × rows {0, 4, 7}; otherwise the fixations nearest to
    the 3 × 3 points (first, middle, last of the group's distinct u and v positions).
    """
    mask = np.zeros(len(fixations), bool)
    if {"target_col", "target_row"} <= set(fixations.columns):
        cols = fixations["target_col"].to_numpy()
        rows = fixations["target_row"].to_numpy()
        ncol, nrow = int(cols.max()) + 1, int(rows.max()) + 1
        pick_c = {c for c in CALIB_COLUMNS if c < ncol} if ncol == 10 else set(_pick3(cols))
        pick_r = {r for r in CALIB_ROWS if r < nrow} if nrow == 8 else set(_pick3(rows))
        return np.isin(cols, list(pick_c)) & np.isin(rows, list(pick_r))
    uv = fixations[["screen_u_mm", "screen_v_mm"]].to_numpy(np.float64)
    groups = fixations.groupby(["wearer", "distance_mm"], sort=False).indices
    for idx in groups.values():
        g = uv[idx]
        us, vs = _pick3(np.round(g[:, 0], 1)), _pick3(np.round(g[:, 1], 1))
        for u in us:
            for v in vs:
                d = np.hypot(g[:, 0] - u, g[:, 1] - v)
                near = np.isclose(d, d.min(), atol=0.5)
                mask[idx[near]] = True
    return mask


def describe_split(fixations: pd.DataFrame, mask: np.ndarray) -> dict:
    """The split as a JSON-ready description with its counts."""
    per_w = pd.Series(mask).groupby(fixations["wearer"].to_numpy()).agg(["sum", "size"])
    grid = {"target_col", "target_row"} <= set(fixations.columns)
    rule = (f"per wearer and distance, the targets at columns {list(CALIB_COLUMNS)} × rows "
            f"{list(CALIB_ROWS)} of the 10 × 8 desk grid" if grid else
            "per wearer and distance, the fixations nearest the 3 × 3 points (first, middle, "
            "last distinct u and v)")
    return {"calibration": rule, "test": "all other fixations of the wearer",
            "n_calibration": int(mask.sum()), "n_test": int((~mask).sum()),
            "n_wearers": int(len(per_w)),
            "calibration_per_wearer": {str(k): int(v) for k, v in per_w["sum"].items()},
            "test_per_wearer": {str(k): int(v) for k, v in (per_w["size"] - per_w["sum"]).items()}}

