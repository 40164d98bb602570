"""The lens table (correction.undistort.LensTable): one table, read one pixel at a time by
the per-sample path and many at once by the batch path, and the same projection back."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from pupil_gazecorr.core.camera import CameraModel
from pupil_gazecorr.correction.undistort import LensTable

INVISIBLE = CameraModel.invisible_default()
#: the same lens with thin-prism terms (12 coefficients): no closed form, OpenCV projects
PRISM = dataclasses.replace(INVISIBLE, dist_coefs=np.r_[INVISIBLE.dist_coefs[:8],
                                                         1e-3, -2e-4, 5e-4, 1e-4])


@pytest.fixture(scope="module", params=["rational", "thin prism"])
def table(request):
    return LensTable(INVISIBLE if request.param == "rational" else PRISM)


def test_inside_is_the_image_itself_edges_included(table):
    w1, h1 = table.camera.width - 1, table.camera.height - 1
    for x, y in ((0.0, 0.0), (0.5, 0.0), (0.0, 0.5), (w1, h1), (w1 - 0.5, 3.0)):
        assert table.inside(x, y), (x, y)
    for x, y in ((-0.01, 0.0), (0.0, -0.01), (w1 + 0.01, 0.0), (0.0, h1 + 0.01)):
        assert not table.inside(x, y), (x, y)


def test_one_pixel_and_a_batch_read_the_same_table(table):
    rng = np.random.default_rng(3)
    px = rng.uniform([0, 0], [table.camera.width - 1, table.camera.height - 1], (400, 2))
    batch = table.undistort_batch(px)
    one = np.array([table.undistort_one(x, y) for x, y in px])
    np.testing.assert_allclose(one, batch, rtol=0, atol=1e-12)
    # and the table is the lens: within 1e-4 of OpenCV's undistortion (normalised units)
    np.testing.assert_allclose(batch, table.camera.undistort_pixels(px), atol=1e-4)


def test_the_projection_back_is_the_cameras_own(table):
    assert table.closed_form is (table.camera.dist_coefs.size <= 8)
    rng = np.random.default_rng(4)
    xn, yn = rng.uniform(-0.6, 0.6, 200), rng.uniform(-0.6, 0.6, 200)
    want = table.camera.points_to_pixels(np.stack([xn, yn, np.ones_like(xn)], -1))
    np.testing.assert_allclose(table.project_batch(xn, yn), want, atol=1e-6)
    one = np.array([table.project_one(a, b) for a, b in zip(xn, yn)])
    np.testing.assert_allclose(one, want, atol=1e-6)


def test_the_table_is_built_at_its_first_use_once_whoever_asks_first():
    # a script that never reads gaze (status, events) does not pay for the table; the
    # gaze thread and the caller may both ask for it first, and get the one table
    import threading

    from pupil_gazecorr.correction import GazeCorrector

    corr = GazeCorrector(INVISIBLE, cornn=lambda x: x[:, 3:6], device="invisible")
    assert corr.lens._lut is None and corr.lens._flat is None
    lens = LensTable(INVISIBLE)
    got: list = []
    barrier = threading.Barrier(4)

    def first_use(i: int) -> None:
        barrier.wait()
        got.append(lens.lut if i % 2 else lens.flat)

    threads = [threading.Thread(target=first_use, args=(i,)) for i in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert sum(g is lens.lut for g in got) == 2 and sum(g is lens.flat for g in got) == 2
    # and it is the table it was: the same as one built and read directly
    x, y = 612.3, 540.7
    assert lens.undistort_one(x, y) == pytest.approx(
        tuple(LensTable(INVISIBLE).undistort_batch([(x, y)])[0]), abs=1e-15)
