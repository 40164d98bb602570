"""The base fit and the extension fits recover what the simulator hid."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from pupil_gazecorr.diagnose.fit import FixationData, fit, predict, residuals_deg
from pupil_gazecorr.sim.model import DeviceModel, Wearer, simulate_gaze_pixels


def test_base_fit_recovers_each_wearers_offset(sim):
    ds = sim.desk(n_wearers=4, seed=3, distances=(650.0, 1000.0))
    data = FixationData.from_dataset(ds)
    res = fit(data)
    rng = np.random.default_rng(3)  # the cohort the builder drew
    truth = np.array([(rng.normal(0, 1.3), rng.normal(0, 0.75)) for _ in range(1)])
    assert res.success
    assert np.allclose(res.offsets_deg[0], truth[0], atol=0.05)
    # residuals are the simulated noise (0.1–0.3° RMS), nothing more
    assert 0.05 < np.sqrt(np.mean(np.sum(res.residuals_deg ** 2, axis=1))) < 0.35


@pytest.mark.parametrize("lens", ["registry", "five coefficients"])
def test_prediction_is_the_simulators_forward_model(sim, lens):
    """Also for a lab's own OpenCV calibration (k1 k2 p1 p2 k3), where the nominal and the
    true camera differ."""
    ds = sim.desk(n_wearers=1, seed=0, distances=(500.0,))
    data = FixationData.from_dataset(ds)
    if lens == "five coefficients":
        data = dataclasses.replace(data, camera=dataclasses.replace(
            data.camera, dist_coefs=data.camera.dist_coefs[:5]))
    cam = data.camera
    for effect, values in [(None, []), ("intrinsics", [20.0, -15.0, 0.02]),
                           ("eye_position", [10.0, -5.0, 8.0])]:
        from pupil_gazecorr.sim.effects import apply_effects

        dev, w = apply_effects(DeviceModel.for_device("invisible", camera=cam),
                               Wearer(bias_deg=(1.0, -0.5), noise_deg=0),
                               {effect: values} if effect else None)
        px = simulate_gaze_pixels(data.targets_mm, data.t_s, dev, w)
        expected = np.arctan(cam.undistort_pixels(px))
        got = predict(data, effect, values, np.array([[1.0, -0.5]]))
        assert np.degrees(np.abs(got - expected)).max() < 1e-6


def test_extension_fit_recovers_hidden_eye_position_and_its_interval(sim):
    hidden = np.array([9.0, -6.0, 12.0])
    ds = sim.desk(n_wearers=6, effects={"eye_position": hidden}, seed=5)
    data = FixationData.from_dataset(ds)
    res = fit(data, "eye_position")
    se = np.sqrt(np.diag(res.cov))
    assert np.all(np.abs(res.values - hidden) < 4 * se)
    assert np.all(se < 0.5)  # mm: the desk grid's five distances pin the eye down
    base = fit(data)
    assert res.cost < 0.5 * base.cost
    assert np.allclose(residuals_deg(data, "eye_position", res.values, res.offsets_deg),
                       res.residuals_deg)


def test_a_wearer_s_weight_is_their_noise_not_their_own_parallax_or_field(sim):
    """Two wearers with the same noise, one with their own eye 15 mm off the cohort's (a
    parallax along 1/d) and their own error field: their weights agree. Had the weight held
    the structure, the cohort's shared estimates would lean towards the wearers whose eyes
    sit on one side (a drift recorded near to far read 0.080°/min for 0.1)."""
    from types import SimpleNamespace

    from pupil_gazecorr.diagnose.fit import wearer_weights

    data = FixationData.from_dataset(sim.desk(n_wearers=2, seed=3))
    rng = np.random.default_rng(0)
    res = rng.normal(0.0, 0.3, (len(data), 2))
    own = data.wearer_idx == 1
    inv_d = 1000.0 / data.covariates["distance"][own]
    u, v = data.covariates["direction_per_wearer"][own, 1:3].T
    res[own, 0] += np.degrees(15.0e-3 * inv_d) + 0.4 * u * v    # parallax + own field
    res[own, 1] += 0.3 * u * u
    w = wearer_weights(data, SimpleNamespace(residuals_deg=res))
    assert w[1] / w[0] == pytest.approx(1.0, abs=0.1)
    assert 1.0 / w[0] == pytest.approx(0.3, rel=0.1)                # σ is the noise
    # a wearer with too few rows for the basis keeps the plain robust spread
    few = FixationData.from_dataset(sim.desk(n_wearers=1, seed=3, cols=2, rows=2,
                                             distances=(500.0, 1300.0)))
    r = rng.normal(0.0, 0.3, (len(few), 2))
    mad = 1.4826 * np.median(np.abs(r - np.median(r, axis=0)), axis=0)
    assert wearer_weights(few, SimpleNamespace(residuals_deg=r))[0] == pytest.approx(
        1.0 / np.sqrt(np.mean(mad ** 2)))


def test_the_clustered_covariance_tells_the_spread_a_wearer_level_structure_gives():
    """A shared slope told through 20 wearers' fixations, each wearer with their own slope
    beside it: estimates over many cohorts scatter as the clustered SE says, while the
    independent-fixation SE is several times too small; without wearer-level structure
    the two agree."""
    from pupil_gazecorr.diagnose.fit import wearer_clustered_cov

    rng = np.random.default_rng(5)
    n_g, per = 20, 60
    g = np.repeat(np.arange(n_g), per)
    t = rng.uniform(-1, 1, g.size)
    x = np.column_stack([t, np.eye(n_g)[g]])              # the slope and each wearer's offset

    def one(own_sd: float) -> tuple[float, float, float]:
        y = 0.1 * t + rng.normal(0, own_sd, n_g)[g] * t + rng.normal(0, 0.3, g.size)
        beta, *_ = np.linalg.lstsq(x, y, rcond=None)
        r = y - x @ beta
        gn = np.linalg.inv(x.T @ x)[0, 0] * (r @ r) / (g.size - x.shape[1])
        bread = np.linalg.inv(x.T @ x)[:1]
        return beta[0], float(np.sqrt(gn)), float(np.sqrt(wearer_clustered_cov(x, r, g, bread)[0, 0]))

    for own_sd, lo, hi in ((0.2, 0.8, 1.25), (0.0, 0.75, 1.3)):
        est, se_gn, se_w = np.array([one(own_sd) for _ in range(300)]).T
        spread = est.std(ddof=1)
        assert lo < np.mean(se_w) / spread < hi, own_sd
        if own_sd:
            assert np.mean(se_gn) < 0.4 * spread                # independent fixations: too small
        else:
            assert np.mean(se_gn) / spread == pytest.approx(1.0, abs=0.15)
    two = wearer_clustered_cov(x[:120], np.ones(120), g[:120] % 2, np.eye(x.shape[1])[:1])
    assert two.shape == (1, 1) and np.isnan(two).all()              # two wearers: not told


def test_the_tilt_covariate_is_the_screens_angle_to_the_cameras_axis(sim):
    """0° for the desk's fronto-parallel screen; for the robot's tilted screens, the angle
    between the screen's normal and the camera's optical axis (the screen faces the camera,
    so the normal points back along −z)."""
    from pupil_gazecorr.diagnose.fit import FixationData

    desk = FixationData.from_dataset(sim.desk(n_wearers=1, seed=3, distances=(500.0,)))
    np.testing.assert_allclose(desk.covariates["tilt"], 0.0, atol=1e-6)
    ds = sim.robot(n=200, seed=3)
    tilt = FixationData.from_dataset(ds).covariates["tilt"]
    n = ds.normals()
    np.testing.assert_allclose(tilt, np.degrees(np.arctan2(np.hypot(n[:, 0], n[:, 1]), -n[:, 2])),
                               atol=1e-6)
    assert 1.0 < np.max(tilt) < 90.0
