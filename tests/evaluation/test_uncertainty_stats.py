"""How the evaluation scores a method's stated radius: coverage per distance and per wearer,
and whether the radius follows the wearers' errors at all."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from pupil_gazecorr.evaluation.metrics import uncertainty_stats


def _fixations(n_wearers: int = 6, per: int = 200) -> pd.DataFrame:
    return pd.DataFrame({"wearer": np.repeat([f"w{i}" for i in range(n_wearers)], per),
                         "distance_mm": np.tile(np.repeat([500.0, 1000.0], per // 2), n_wearers)})


def test_a_radius_that_follows_each_wearer_s_error_covers_and_correlates():
    rng = np.random.default_rng(0)
    fx = _fixations()
    scale = np.repeat(np.linspace(0.2, 0.7, 6), 200)             # wearers differ
    e = np.hypot(*rng.normal(0, 1, (2, len(fx)))) * scale
    u = uncertainty_stats(e, scale * 1.5096, fx)                  # the 68 % radius of each
    assert u["within"] == pytest.approx(0.68, abs=0.03)
    assert set(u["per_distance"]) == {"500", "1000"} and len(u["per_wearer"]) == 6
    assert u["wearer_correlation"] > 0.95 and u["wearer_radius_cv"] > 0.3


def test_a_radius_blind_to_the_wearer_is_seen_to_be_so():
    # what CorNN without a calibration states: the same radius for everyone, so its
    # correlation with the wearers' errors says nothing
    rng = np.random.default_rng(1)
    fx = _fixations()
    e = np.hypot(*rng.normal(0, 1, (2, len(fx)))) * np.repeat(np.linspace(0.2, 0.7, 6), 200)
    r = np.full(len(fx), 0.7) + rng.normal(0, 1e-4, len(fx))
    u = uncertainty_stats(e, r, fx)
    assert u["wearer_radius_cv"] < 0.01


def test_the_evaluation_report_says_not_applicable_for_a_blind_radius():
    from pupil_gazecorr.evaluation.report import format_uncertainty

    rng = np.random.default_rng(2)
    fx = _fixations()
    scale = np.repeat(np.linspace(0.2, 0.7, 6), 200)
    e = np.hypot(*rng.normal(0, 1, (2, len(fx)))) * scale
    blind = uncertainty_stats(e, np.full(len(fx), 0.7), fx)
    seeing = uncertainty_stats(e, scale * 1.5096, fx)
    text = format_uncertainty({"methods": {"cornn": {"uncertainty": blind},
                                           "geometry": {"uncertainty": seeing}}})
    rows = {line.split()[0]: line for line in text.splitlines()[3:5]}
    assert rows["cornn"].split()[-2] == "n/a"              # r(wearer), then its ceiling
    assert rows["geometry"].split()[-2] != "n/a"
    assert "same for every wearer" in text
    assert float(rows["geometry"].split()[-1]) > 0.9 and "ceiling" in text.splitlines()[1]


def test_the_correlation_s_ceiling_says_whether_the_wearers_errors_differ_at_all():
    """The wearers' mean errors must be reproducible for a radius to follow them: where the
    wearers differ (scales 0.2–0.7°) far beyond their fixations' scatter the ceiling is near
    1; where they differ by chance alone (one scale for all), it is low and a low
    correlation says nothing of the radius."""
    rng = np.random.default_rng(3)
    fx = _fixations(n_wearers=20)
    differ = np.repeat(np.linspace(0.2, 0.7, 20), 200)
    e = np.hypot(*rng.normal(0, 1, (2, len(fx))))
    u = uncertainty_stats(e * differ, differ * 1.5096, fx)
    assert u["wearer_error_reliability"] > 0.9 and u["wearer_correlation_ceiling"] > 0.95
    alike = uncertainty_stats(e * 0.4, np.full(len(fx), 0.6) + rng.normal(0, 0.05, len(fx)), fx)
    assert alike["wearer_correlation_ceiling"] < 0.6
    assert abs(alike["wearer_correlation"]) < 0.7


def test_a_coverage_s_se_counts_wearers_not_fixations():
    # a radius blind to the wearer over wearers whose errors differ: each wearer's
    # fixations fall inside it or outside it together, so the coverage of 20 wearers moves
    # with which 20 were drawn — the SE is the wearers', not the fixations' √(p(1 − p)/n)
    rng = np.random.default_rng(2)
    sims, ses = [], []
    for _ in range(300):
        fx = _fixations(20, 100)
        scale = np.repeat(rng.lognormal(0.0, 0.5, 20), 100)
        e = np.hypot(*rng.normal(0, 1, (2, len(fx)))) * scale
        u = uncertainty_stats(e, np.full(len(fx), 1.5), fx)
        sims.append(u["within"])
        ses.append(u["within_se"])
    spread = float(np.std(sims))
    assert np.median(ses) == pytest.approx(spread, rel=0.25)
    assert spread > 3 * np.sqrt(0.68 * 0.32 / 2000)     # the fixation-level SE is far too small
    # per distance too; independent fixations give the binomial SE
    fx = _fixations(20, 100)
    e = np.hypot(*rng.normal(0, 1, (2, len(fx))))
    u = uncertainty_stats(e, np.full(len(fx), 1.5096), fx)
    assert u["per_distance"]["500"]["within_se"] == pytest.approx(
        np.sqrt(0.68 * 0.32 / 1000), rel=0.2)
    assert np.isnan(u["per_wearer"]["w0"]["within_se"])
