"""Augmentation (paper §3.2): n⁺ within 60° of O–t, g⁺ on the new plane with θ, φ kept."""

from __future__ import annotations

import numpy as np

from pupil_gazecorr.core.geometry import from_angular, look_at_normal, to_angular
from training.preprocess import Samples, augment, cone_normals, split_by_location


def _samples(n: int, seed: int = 0) -> Samples:
    rng = np.random.default_rng(seed)
    t = np.stack([rng.uniform(-600, 600, n), rng.uniform(-400, 400, n),
                  rng.uniform(500, 2000, n)], 1)
    normal = look_at_normal(t)
    # a gaze point on the original plane, a few degrees off the target
    tang = to_angular(t)
    g = tang.copy()
    g[:, :2] += rng.normal(0, 0.05, (n, 2))
    d = np.sum(t * normal, 1) / np.sum(from_angular(np.c_[g[:, :2], np.ones(n)]) * normal, 1)
    g[:, 2] = d
    return Samples(normal, g, tang, np.arange(n))


def test_every_augmented_gaze_lies_on_its_new_plane_with_unchanged_angles():
    s = _samples(200)
    a = augment(s, count=201, max_deg=60.0, seed=1, keep_original=False)
    assert len(a) == 200 * 201
    gp = from_angular(a.gaze)
    tmm = from_angular(a.target)
    # on the plane through the target with normal n⁺
    assert np.max(np.abs(np.sum((gp - tmm) * a.normal, 1))) < 1e-6
    # θ, φ of each copy equal those of its fixation's gaze
    np.testing.assert_allclose(a.gaze[:, :2], s.gaze[a.fixation, :2], atol=1e-12)
    # the target is unchanged
    np.testing.assert_allclose(a.target, s.target[a.fixation], atol=1e-12)


def test_simulated_orientations_stay_within_60_degrees_of_the_line_to_the_camera():
    s = _samples(300)
    a = augment(s, count=201, max_deg=60.0, seed=2, keep_original=False)
    los = look_at_normal(from_angular(a.target))
    ang = np.degrees(np.arccos(np.clip(np.sum(a.normal * los, 1), -1, 1)))
    assert ang.max() <= 60.0 + 1e-9
    assert ang.max() > 55.0          # the cap is used, not just its centre
    np.testing.assert_allclose(np.linalg.norm(a.normal, axis=1), 1.0, atol=1e-12)


def test_cone_samples_are_uniform_on_the_cap():
    rng = np.random.default_rng(0)
    axis = np.tile([0.0, 0.0, -1.0], (1, 1))
    v = cone_normals(axis, 60.0, rng, 20000)[0]
    cos_a = -v[:, 2]
    # uniform on a spherical cap ⇔ cos α uniform in [cos 60°, 1]
    assert abs(np.mean(cos_a) - 0.75) < 0.01
    assert abs(np.mean(v[:, 0])) < 0.01 and abs(np.mean(v[:, 1])) < 0.01


def test_keep_original_puts_the_measured_fixations_first():
    s = _samples(10)
    a = augment(s, count=3, seed=0, keep_original=True)
    assert len(a) == 40
    np.testing.assert_array_equal(a.normal[:10], s.normal)


def test_validation_split_keeps_all_copies_of_a_location_together():
    s = _samples(2000, seed=4)
    tmm = from_angular(s.target)
    val = split_by_location(tmm, 0.2, 150.0, seed=0)
    assert 0.1 < val.mean() <= 0.2
    cells = {tuple(c) for c in np.floor(tmm[val] / 150.0).astype(int)}
    train_cells = {tuple(c) for c in np.floor(tmm[~val] / 150.0).astype(int)}
    assert not cells & train_cells
