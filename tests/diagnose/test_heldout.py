"""diagnose.heldout: every held-out residual comes from a fit that never saw its row, and the
folds are dealt for any number of fixations, none and one included."""

from __future__ import annotations

import numpy as np
import pytest

from pupil_gazecorr.diagnose.fit import FixationData, residuals_deg
from pupil_gazecorr.diagnose.heldout import K, cross_fit, split_groups


@pytest.fixture
def data(sim):
    return FixationData.from_dataset(sim.desk(n_wearers=3, seed=7, distances=(500.0, 1000.0),
                                              effects={"angular_gain": [0.95]}))


@pytest.mark.parametrize("effect", [None, "angular_gain"])
def test_each_folds_rows_are_predicted_by_the_fit_that_left_them_out(data, effect):
    groups = split_groups(data)
    ho = cross_fit(data, effect, groups)
    assert len(ho.fits) == K
    for fold, f in enumerate(ho.fits):
        rows = np.flatnonzero(groups == fold)
        assert f.residuals_deg.shape[0] == len(data) - rows.size   # fitted without them
        sub = data.subset(rows)
        expected = residuals_deg(sub, effect, f.values, np.nan_to_num(f.offsets_deg))
        np.testing.assert_allclose(ho.residuals_deg[rows], expected, atol=1e-12)


def test_folds_are_dealt_for_no_fixation_and_for_one(data):
    assert split_groups(data.subset(np.zeros(0, np.intp))).shape == (0,)
    one = split_groups(data.subset(np.array([5])))
    assert one.shape == (1,) and 0 <= int(one[0]) < K
    assert cross_fit(data.subset(np.zeros(0, np.intp)), None, np.zeros(0, np.int64)).fits == ()
