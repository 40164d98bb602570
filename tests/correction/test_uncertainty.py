"""The stated uncertainty, defined once: a 2D radius with a stated coverage, from the held-out
residual per distance, the fit's covariance where the calibration is extrapolated, the pose,
and a calibration on held-out wearers."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pupil_gazecorr.core.device import NOMINAL_EYE_MM
from pupil_gazecorr.core.errors import ProfileError
from pupil_gazecorr.core.geometry import Plane
from pupil_gazecorr.correction import GazeCorrector, Profile
from pupil_gazecorr.correction.uncertainty import (
    COVERAGE,
    KINDS,
    KNOT_MIN_N,
    RESIDUAL_DEGREE,
    ErrorModel,
    as_k,
    calibrate_k,
    fit_residual,
    is_knots,
    k_at,
    k_list,
    radius,
    radius_factor,
)
from pupil_gazecorr.correction.wearer_fit import fit_wearer
from pupil_gazecorr.sim.model import DeviceModel, Wearer, simulate_gaze_pixels


def test_the_radius_of_an_isotropic_gaussian_holds_68_percent():
    rng = np.random.default_rng(0)
    sigma = 0.3
    e = np.hypot(*rng.normal(0, sigma, (2, 200_000)))
    r = radius(radius_factor() ** 2 * 2 * sigma ** 2, (1.0, 0.0), 1.0)
    assert COVERAGE == 0.68 and np.mean(e <= r) == pytest.approx(0.68, abs=0.005)
    # the pose term alone is a 68 % radius of its SD too
    assert radius(0.0, (1.0, 0.0), 1.0, pose_sd_deg=0.1) == pytest.approx(radius_factor() * 0.1)


def test_an_error_model_from_held_out_errors_states_their_68_percent_quantile():
    rng = np.random.default_rng(1)
    d = np.repeat([500.0, 800.0, 1300.0], 4000)
    e = np.abs(rng.normal(0, 1, d.size)) * np.sqrt(0.05 + 0.1 * 1000.0 / d)   # larger near
    em = ErrorModel.from_errors("cornn+calnn", e, d)
    for dist in (500.0, 800.0, 1300.0):
        q = math.sqrt(float(em.q2(1000.0 / dist)))
        assert np.mean(e[d == dist] <= q) == pytest.approx(0.68, abs=0.04)
    # held constant beyond the measured distances
    assert em.q2(1000.0 / 3000.0) == pytest.approx(em.q2(1000.0 / 1300.0))
    back = ErrorModel.from_dict(em.to_dict())
    assert back == em and "68" in em.to_dict()["definition"].replace("0.68", "68")
    with pytest.raises(ProfileError, match="kind"):
        ErrorModel.from_dict({**em.to_dict(), "kind": "magic"})
    with pytest.raises(ProfileError, match="covariance"):
        ErrorModel.from_dict({**em.to_dict(), "covariance_names": ["gain"]})


DESK_MM = (500.0, 650.0, 800.0, 1000.0, 1300.0)


def _offset_only_errors(rng, n=3000):
    """Errors of a wearer corrected by an angular offset alone: a parallax left linear in w
    about the distance the offset was fitted at (w = 1.3), over noise: q² is a parabola."""
    d = np.repeat(DESK_MM, n)
    w = 1000.0 / d
    return np.abs(rng.normal(0, 1, d.size)) * np.sqrt(0.02 + 0.5 * (w - 1.3) ** 2), d


def test_a_correction_by_an_offset_alone_states_a_radius_quadratic_in_w(camera):
    e, d = _offset_only_errors(np.random.default_rng(5))
    assert RESIDUAL_DEGREE["cornn+calnn"] == 2
    em = ErrorModel.from_errors("cornn+calnn", e, d)
    line = ErrorModel.from_errors("cornn+calnn", e, d, degree=1)
    assert em.residual_c > 0 and line.residual_c == 0.0
    # three distances (the wizard's validation: three fixations at each) stay a line: a
    # parabola through them would pass through each one's sampling noise
    near = d <= 800.0
    assert ErrorModel.from_errors("cornn+calnn", e[near], d[near]).residual_c == 0.0

    def within(model, dist):
        return float(np.mean(e[d == dist] <= math.sqrt(float(model.q2(1000.0 / dist)))))

    # the parabola holds its 68 % at every distance of the desk grid; a line cannot (it
    # understates the ends of the range and overstates its middle)
    assert all(abs(within(em, x) - 0.68) < 0.03 for x in DESK_MM)
    assert max(abs(within(line, x) - 0.68) for x in DESK_MM) > 0.1
    # as files hold it: [a, b, c]; a file of before the w² term ([a, b]) reads as a line
    doc = em.to_dict()
    assert len(doc["residual_ab_deg2"]) == 3 and ErrorModel.from_dict(doc) == em
    assert len(line.to_dict()["residual_ab_deg2"]) == 2
    assert ErrorModel.from_dict(line.to_dict()).residual_c == 0.0
    with pytest.raises(ProfileError, match="two or three"):
        ErrorModel.from_dict({**doc, "residual_ab_deg2": [0.1, 0.2, 0.3, 0.4]})
    # per sample and in batch alike (the per-sample path has its own arithmetic)
    corr = GazeCorrector(camera, cornn=lambda x: x[:, 3:6], device="invisible",
                         profile=Profile("a", uncertainty=em.with_k((1.0, 0.0))))
    for dist in (500.0, 730.0, 1300.0):
        pl = Plane(np.array([0, 0, dist]), np.array([0, 0, -1.0]))
        rec = corr.correct(500, 500, pl)
        assert rec.uncertainty_deg == pytest.approx(
            corr.correct_batch([(500.0, 500.0)], pl)["uncertainty_deg"][0], rel=1e-12)
        # k = 1 and no pose term: the radius is q(w) itself
        assert rec.uncertainty_deg == pytest.approx(
            math.sqrt(float(em.q2(1000.0 / rec.distance_mm))), rel=1e-9)


@settings(max_examples=300, deadline=None)
@given(st.lists(st.one_of(st.floats(0.0, 120.0), st.just(float("nan"))), max_size=12),
       st.lists(st.sampled_from([500.0, 650.0, 800.0]), min_size=12, max_size=12),
       st.sampled_from(KINDS))
def test_an_error_model_of_any_errors_a_wizard_pass_can_give_is_stated_and_read_back(
        errors, distances, kind):
    # a wearer who looked away gives errors of tens of degrees; a skipped point gives NaN
    em = ErrorModel.from_errors(kind, errors, distances[:len(errors)])
    back = ErrorModel.from_dict(em.to_dict())
    assert back == em
    q2 = em.q2(np.array([0.3, 1.25, 1.6, 2.0, 4.0]))
    assert np.all(np.isfinite(q2)) and np.all(q2 >= 0.0)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.floats(0.001, 5.0), min_size=1, max_size=6), st.sampled_from([1, 2]))
def test_q2_never_promises_less_than_a_quarter_of_the_smallest_measured_value(q2s, degree):
    dists = np.array(DESK_MM + (400.0,))[:len(q2s)]
    groups = [(float(x), q, q, 10) for x, q in zip(dists, q2s)]
    a, b, c = fit_residual(groups, degree)
    w = np.linspace(1000.0 / dists.max(), 1000.0 / dists.min(), 200)
    assert np.min(a + b * w + c * w * w) >= 0.25 * min(q2s) - 1e-9
    if degree == 1:
        assert c == 0.0


def test_k_of_w_calibrates_the_coverage_at_each_distance():
    rng = np.random.default_rng(2)
    d = np.repeat([500.0, 650.0, 800.0, 1000.0, 1300.0], 3000)
    r1 = np.full(d.size, 0.5)                               # a radius that ignores distance
    true_scale = 0.2 + 150.0 / d
    e = np.hypot(*rng.normal(0, 1, (2, d.size))) * true_scale / 1.5096 * 0.5 / 0.5
    k = calibrate_k(e, r1, d)
    kw = k_at(k, 1000.0 / d)
    for dist in np.unique(d):
        m = d == dist
        assert np.mean(e[m] <= r1[m] * kw[m]) == pytest.approx(0.68, abs=0.05), dist
    assert as_k(1.2) == (1.2, 0.0, 0.0) and as_k([1.0, -0.2]) == (1.0, -0.2, 0.0)
    assert as_k([1.0, -0.2, 0.3]) == (1.0, -0.2, 0.3)
    with pytest.raises(ProfileError):
        as_k("one")


def test_k_runs_through_each_distance_where_the_error_follows_no_curve_over_distance():
    # what the bundled CorNN + CalNN does on the desk grid: its error is smaller at 65 cm and
    # larger at 1 m than any low-order curve through the five distances says
    rng = np.random.default_rng(3)
    d = np.repeat([500.0, 650.0, 800.0, 1000.0, 1300.0], 3000)
    r1 = np.full(d.size, 0.5)
    shape = {500.0: 1.0, 650.0: 0.7, 800.0: 0.85, 1000.0: 1.05, 1300.0: 0.8}
    e = np.hypot(*rng.normal(0, 1, (2, d.size))) * np.vectorize(shape.get)(d) * 0.4
    k = calibrate_k(e, r1, d)
    assert is_knots(k) and len(k) == 5
    kw = k_at(k, 1000.0 / d)
    for dist in shape:
        m = d == dist
        assert np.mean(e[m] <= r1[m] * kw[m]) == pytest.approx(0.68, abs=0.002), dist
    # the quadratic files held before misses it by points at some distance
    few = np.isin(np.arange(d.size) % 3000, np.arange(KNOT_MIN_N - 1))   # too few per distance
    kq = calibrate_k(e[few], r1[few], d[few])
    assert not is_knots(kq) and len(kq) == 3
    kqw = k_at(kq, 1000.0 / d)
    worst = max(abs(np.mean(e[d == x] <= r1[d == x] * kqw[d == x]) - 0.68) for x in shape)
    assert worst > 0.04
    # linear in w between the knots, held beyond them (and beyond K_W_RANGE)
    (w0, k0), (w1, k1) = k[0], k[1]
    assert k_at(k, 0.5 * (w0 + w1)) == pytest.approx(0.5 * (k0 + k1))
    assert k_at(k, 0.05) == pytest.approx(k0) and k_at(k, 9.0) == pytest.approx(k[-1][1])
    # as files hold it, and back
    assert as_k(k_list(k)) == k and set(k_list(k)) == {"w", "k"}
    with pytest.raises(ProfileError, match="increase"):
        as_k({"w": [2.0, 1.0], "k": [1.0, 1.1]})
    with pytest.raises(ProfileError, match="as many"):
        as_k({"w": [1.0, 2.0], "k": [1.0]})


def _wizard_fit(camera):
    """A wearer fitted on the wizard's budget: 21 fixations at 50, 65 and 80 cm."""
    eye = tuple(np.add(NOMINAL_EYE_MM, (-10.0, 4.0, 0.0)))
    dev = DeviceModel.for_device("invisible", camera=camera, eye_mm=eye)
    w = Wearer("w", (1.0, -0.5), 0.96, noise_deg=0.35,
               field_deg=((0.4, -0.3, 0.5, 0.2, -0.4), (-0.2, 0.5, -0.3, 0.4, 0.3)))
    tg = []
    for d in (500.0, 650.0, 800.0):
        for u, v in ((-0.3, -0.3), (0.3, -0.3), (0, 0), (-0.3, 0), (0.3, 0), (-0.3, 0.3), (0.3, 0.3)):
            tg.append((NOMINAL_EYE_MM[0] + u * 531, NOMINAL_EYE_MM[1] + v * 299, d))
    tg = np.array(tg)
    px = simulate_gaze_pixels(tg, 0.0, dev, w, np.random.default_rng(4))
    rays = camera.pixels_to_rays(px)
    return fit_wearer(tg, rays[:, :2] / rays[:, 2:3], np.tile([0, 0, -1.0], (21, 1)), tg[:, 2],
                      "invisible")


def test_the_radius_depends_on_distance_direction_and_grows_where_the_fit_extrapolates(camera):
    fit = _wizard_fit(camera)
    corr = GazeCorrector(camera, cornn=lambda x: x[:, 3:6], device="invisible",
                         profile=Profile("w", geometry=fit.geometry, uncertainty=fit.error_model))

    def at(px, d):
        return corr.correct_batch([px], Plane(np.array([0, 0, d]), np.array([0, 0, -1.0])))[
            "uncertainty_deg"][0]

    centre, corner = (544.0, 566.0), (120.0, 120.0)
    # beyond the calibrated distances (50–80 cm) the covariance term grows the radius
    assert at(centre, 2500.0) > at(centre, 650.0)
    # far from the calibrated directions too (the corner of the image at 50 cm)
    assert at(corner, 500.0) > at(centre, 500.0)
    # the same radius per sample and in batch, and the pose adds in quadrature
    rec = corr.correct(*corner, Plane(np.array([0, 0, 500.0]), np.array([0, 0, -1.0])))
    assert rec.uncertainty_deg == pytest.approx(at(corner, 500.0), rel=1e-9)


def test_k_comes_from_the_error_model_else_the_corrector_s_prior(camera):
    em = ErrorModel.constant("cornn+calnn", 0.25)
    plane = Plane(np.array([0, 0, 600.0]), np.array([0, 0, -1.0]))
    base = GazeCorrector(camera, cornn=lambda x: x[:, 3:6], device="invisible",
                         uncertainty_k={"cornn+calnn": (2.0, 0.0)})
    r_prior = base.with_profile(Profile("a", uncertainty=em)).correct(500, 500, plane).uncertainty_deg
    r_own = base.with_profile(Profile("a", uncertainty=em.with_k((1.0, 0.0)))).correct(
        500, 500, plane).uncertainty_deg
    assert r_prior == pytest.approx(2.0 * r_own)
    assert r_own == pytest.approx(radius_factor() * 0.5)
    # knots, per sample and in batch alike (the per-sample path has its own arithmetic)
    knots = ((0.77, 1.4), (1.25, 0.9), (2.0, 1.6))
    kc = base.with_profile(Profile("a", uncertainty=em.with_k(knots)))
    for d in (600.0, 1000.0, 1400.0, 300.0):
        pl = Plane(np.array([0, 0, d]), np.array([0, 0, -1.0]))
        rec = kc.correct(500, 500, pl)
        w = min(1000.0 / rec.distance_mm, 2.5)                     # the gaze point's distance
        k = 1.4 if w <= 0.77 else 1.6 if w >= 2.0 else (
            1.4 - 0.5 * (w - 0.77) / 0.48 if w < 1.25 else 0.9 + 0.7 * (w - 1.25) / 0.75)
        one = rec.uncertainty_deg
        assert one == pytest.approx(k * r_own, rel=1e-9), d
        assert kc.correct_batch([(500.0, 500.0)], pl)["uncertainty_deg"][0] == pytest.approx(
            one, rel=1e-12)


def test_a_fitted_geometry_states_one_constant_from_its_held_out_mean_square():
    from pupil_gazecorr.correction.uncertainty import RESIDUAL_MEAN_SQUARE, residual_curve

    # the wizard's shape: seven held-out errors at each of three distances
    rng = np.random.default_rng(11)
    d = np.repeat([500.0, 650.0, 800.0], 7)
    e = np.abs(rng.normal(0.4, 0.15, d.size))
    assert set(RESIDUAL_MEAN_SQUARE) == {"geometry", "geometry+field", "geometry+field+net"}
    for kind in RESIDUAL_MEAN_SQUARE:
        em = ErrorModel.from_errors(kind, e, d)
        # q² = c² · mean square, the same at every distance (k(w) carries the cohort's shape)
        assert em.residual_ab == pytest.approx((radius_factor() ** 2 * float(np.mean(e ** 2)), 0.0))
        assert em.residual_c == 0.0 and em.q2(2.0) == em.q2(1.25)
        # the per-distance rows are still recorded as measured
        assert [g[3] for g in em.per_distance] == [7, 7, 7]
        assert ErrorModel.from_dict(em.to_dict()) == em
    # the others keep their curve through the per-distance quantiles; a degree given wins
    rows = ErrorModel.from_errors("cornn+calnn", e, d).per_distance
    assert residual_curve("geometry+cornn", rows) == fit_residual(rows, 1)
    assert residual_curve("geometry+field", rows, degree=1) == fit_residual(rows, 1)
    assert residual_curve("geometry", ()) == (0.0, 0.0, 0.0)


def test_one_look_away_does_not_set_a_fitted_wearers_radius():
    # 21 held-out errors of about 0.4°, one of them a fixation where the wearer looked away
    rng = np.random.default_rng(12)
    d = np.repeat([500.0, 650.0, 800.0], 7)
    e = np.abs(rng.normal(0.4, 0.1, d.size))
    calm = ErrorModel.from_errors("geometry+field", e, d)
    e_away = e.copy()
    e_away[3] = 100.0
    away = ErrorModel.from_errors("geometry+field", e_away, d)
    # capped at three medians, the one error moves q² by well under 2×, not by ~300×
    assert calm.q2(1.5) < away.q2(1.5) < 2.0 * calm.q2(1.5)
    # the per-distance quantiles, recorded beside it, are the errors' own
    assert away.per_distance[0][1] == pytest.approx(
        float(np.quantile(e_away[d == 500.0], 0.68)) ** 2)
