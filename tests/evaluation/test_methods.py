"""The plugin's methods in ``gazecorr evaluate``: cornn and cornn+calnn on the desk protocol."""

from __future__ import annotations

import pytest

from pupil_gazecorr import evaluation as evaluate
from pupil_gazecorr import models
from pupil_gazecorr.evaluation.methods import cornn
from pupil_gazecorr.sim.model import DeviceModel
from pupil_gazecorr.sim.protocols import COHORT_FIELD_SD_DEG


def test_the_plugin_provides_cornn_and_cornn_calnn_through_the_entry_points():
    evaluate.discover_methods()
    assert evaluate.METHODS["cornn"].fn is cornn.method_cornn
    assert evaluate.METHODS["cornn+calnn"].fn is cornn.method_cornn_calnn


def test_every_method_the_tables_place_is_registered_in_pyproject():
    # `gazecorr evaluate --methods X` finds only what pyproject's entry points register (a
    # method written but not registered is invisible to users)
    import re
    from pathlib import Path

    from pupil_gazecorr.evaluation.registry import DISPLAY_ORDER, ENTRY_POINT_GROUP

    text = (Path(__file__).resolve().parents[2] / "pyproject.toml").read_text()
    section = text.split(f'[project.entry-points."{ENTRY_POINT_GROUP}"]')[1].split("\n[")[0]
    registered = re.findall(r'^"?([^"=\s]+)"?\s*=', section, re.MULTILINE)
    assert set(DISPLAY_ORDER) <= set(registered), set(DISPLAY_ORDER) - set(registered)


def test_cornn_with_calnn_offset_beats_baseline_on_simulated_desk_wearers():
    from pupil_gazecorr.core.dataset import Dataset
    from pupil_gazecorr.sim.protocols import default_cohort, desk_grid

    cohort = default_cohort(seed=5)[:3]
    fix, meta, _truth = desk_grid(cohort, seed=5, device=DeviceModel.for_device("invisible"))
    evaluate.discover_methods()
    result = evaluate.evaluate(Dataset(None, fix, meta), ["baseline_wearer", "cornn", "cornn+calnn"])
    m = result["methods"]
    card = models.load_bundled("cornn", "invisible").card["evaluation"]
    print(f"simulated desk grid, 3 wearers, {result['n_fixations']} test fixations: "
          f"baseline_wearer {m['baseline_wearer']['mean_deg']:.2f}°, cornn {m['cornn']['mean_deg']:.2f}°, "
          f"cornn+calnn {m['cornn+calnn']['mean_deg']:.2f}° (card: {card['mean_error_deg']:.2f}° on "
          f"20 wearers)")
    assert m["cornn+calnn"]["mean_deg"] < m["baseline_wearer"]["mean_deg"]
    assert m["cornn+calnn"]["mean_deg"] < card["mean_error_deg"] + 0.3


def test_a_neon_dataset_is_evaluated_with_neons_models_and_geometry():
    """Evaluation once used Invisible's pair and nominal eye on every dataset: on Neon data
    ``cornn+calnn`` was worse than the wearer's constant offset."""
    from pupil_gazecorr.core.dataset import Dataset
    from pupil_gazecorr.evaluation.methods import geometry
    from pupil_gazecorr.sim.protocols import default_cohort, desk_grid

    fix, meta, truth = desk_grid(default_cohort(seed=2)[:3], seed=2,
                                 device=DeviceModel.for_device("neon"))
    ds = Dataset(None, fix, meta)
    assert ds.glasses().name == "neon"
    assert cornn._corrector(ds).cornn.path == models.bundled_path("cornn", "neon")
    assert cornn._corrector(ds).device.name == "neon"
    fitted = geometry.fit_dataset(ds.subset(fix["wearer"] == fix["wearer"].iloc[0]))
    assert fitted.device == "neon" and fitted.nominal_eye_mm == ds.glasses().eye_mm
    evaluate.discover_methods()
    m = evaluate.evaluate(ds, ["oracle", "baseline_wearer", "cornn+calnn", "geometry"],
                          evaluate.EvalContext(truth=truth))["methods"]
    assert m["cornn+calnn"]["mean_deg"] < m["baseline_wearer"]["mean_deg"]
    assert m["geometry"]["mean_deg"] < 1.3 * m["oracle"]["mean_deg"]


@pytest.mark.parametrize("field_sd_deg", [0.0, COHORT_FIELD_SD_DEG],
                         ids=["the issue's cohort, no error field", "today's, with fields"])
def test_on_neon_desk_data_the_per_wearer_methods_come_within_a_tenth_of_the_oracle(field_sd_deg):
    """Issue 19's acceptance on Neon-simulated desk data (wearers' eyes as Neon's measured
    spread places them): ``cornn+calnn`` ≤ 0.8°, the best per-wearer method ≤ 1.1× the
    oracle. On the cohort the issue measured (no per-wearer error field) that method is
    ``geometry``; a wearer with an error field (issue 24) needs ``geometry+field``, which
    fits it (``geometry`` alone reads 1.2× there, on Invisible data as on Neon's)."""
    from pupil_gazecorr.core.dataset import Dataset
    from pupil_gazecorr.sim.protocols import default_cohort, desk_grid

    cohort = default_cohort(seed=0, field_sd_deg=field_sd_deg, device="neon")[::4]
    fix, meta, truth = desk_grid(cohort, seed=0, device=DeviceModel.for_device("neon"))
    best = "geometry" if field_sd_deg == 0.0 else "geometry+field"
    evaluate.discover_methods()
    m = evaluate.evaluate(Dataset(None, fix, meta), ["oracle", "cornn+calnn", best],
                          evaluate.EvalContext(truth=truth))["methods"]
    assert m["cornn+calnn"]["mean_deg"] <= 0.8
    assert m[best]["mean_deg"] <= 1.1 * m["oracle"]["mean_deg"], (m[best], m["oracle"])


def test_a_prior_given_by_a_caller_gets_its_own_corrector_by_content():
    """The corrector cache keys a prior that came from no file by what it holds: an id()
    is reused once its object is freed, and would hand a new prior an old corrector."""
    import dataclasses

    from pupil_gazecorr.core.dataset import Dataset
    from pupil_gazecorr.correction.prior import bundled_prior
    from pupil_gazecorr.evaluation.registry import EvalContext
    from pupil_gazecorr.sim.protocols import default_cohort, desk_grid

    fix, meta, _ = desk_grid(default_cohort(seed=2)[:1], seed=2,
                             device=DeviceModel.for_device("invisible"))
    ds = Dataset(None, fix, meta)
    base = dataclasses.replace(bundled_prior("invisible"), sha256="")
    wider = dataclasses.replace(base, noise_deg=base.noise_deg * 2)
    same = dataclasses.replace(base)
    first = cornn._corrector(ds, EvalContext(cache={"prior": base}))
    assert cornn._corrector(ds, EvalContext(cache={"prior": same})) is first
    assert cornn._corrector(ds, EvalContext(cache={"prior": wider})) is not first
