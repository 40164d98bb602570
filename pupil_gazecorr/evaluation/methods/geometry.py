"""Per-wearer geometry as evaluation methods: each wearer calibrated on the calibration split.

- ``geometry``: the wearer's eye, gain and bias fitted on its calibration fixations,
  relative to the dataset's glasses (``meta.json``)
  (:func:`~pupil_gazecorr.correction.geometry_fit.fit_geometry`, model selection on
  held-out fixations, no prior), then the runtime's physics stage (stage ``physics``,
  :class:`~pupil_gazecorr.correction.GazeCorrector` with a profile) — the reference the
  error field is measured against.
- ``geometry+field``: eye, gain, bias **and error field** under the glasses' cohort prior
  (:func:`~pupil_gazecorr.correction.wearer_fit.fit_wearer`: MAP, the field's order on
  held-out fixations), physics stage — what ``gazecorr-calibrate`` fits.
- ``geometry+field+net``: the same fit, then the learned stage (the glasses' bundled
  ``cornn_wearer`` model: a CorNN trained on many wearers, conditioned on the wearer's
  parameters) — shown beside ``geometry+field`` whether or not it is anyone's default.
- ``geometry+cornn``: the ``geometry`` fit, stage ``physics+cornn``: the gaze re-expressed
  as the nominal wearer's, ρ from the bundled CalNN on the re-expressed calibration gaze
  (Eq. 6), then the bundled CorNN — the alternative docs/plugin.md compares.

Each returns (θ, φ, radius): the corrected angles and the stated 68 % radius (deg) of the
runtime's uncertainty (:mod:`pupil_gazecorr.correction.uncertainty`), with the wearer's
error model from its own calibration fixations. Nominal intrinsics (``meta.json``), each
fixation's own screen plane, as ``cornn+calnn``.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from ...core.dataset import Dataset
from ...core.device import DeviceSpec
from ...core.geometry import Plane, angular_error_deg
from ...core.offsets import rho_from_calnn
from ...correction.geometry import WearerGeometry, correct_tan
from ...correction.geometry_fit import fit_geometry
from ...correction.prior import CohortPrior
from ...correction.profiles import Profile
from ...correction.records import CorrectionStatus
from ...correction.uncertainty import ErrorModel
from ...correction.wearer_fit import fit_wearer
from ...models import contract as mc
from ...models.loading import BUNDLED_DIR, OnnxModel, bundled_available, load_bundled
from ..registry import EvalContext, MethodUnavailable
from .cornn import _corrector, _model, prior_of

FloatArray = npt.NDArray[np.float64]
_LEARNED: dict[str, OnnxModel] = {}


def _learned_model(device: DeviceSpec) -> OnnxModel:
    """The glasses' bundled learned stage (loaded once)."""
    if device.name not in _LEARNED:
        if not bundled_available(mc.KIND_WEARER, device):
            raise MethodUnavailable(f"no bundled {mc.KIND_WEARER} for {device.name} in "
                                    f"{BUNDLED_DIR} (`gazecorr-train wearer-net` makes one)")
        _LEARNED[device.name] = load_bundled(mc.KIND_WEARER, device)
    return _LEARNED[device.name]


def fit_dataset(calib: Dataset, stage: str = "physics") -> WearerGeometry:
    """A wearer's geometry from its calibration fixations (nominal intrinsics), no prior."""
    if len(calib) == 0:
        raise MethodUnavailable("the wearer has no calibration fixations")
    g = calib.gaze_angular()
    return fit_geometry(calib.targets_mm(), np.tan(g[:, :2]), calib.normals(),
                        calib.distances_mm(), calib.glasses(), stage=stage,
                        source=f"{len(calib)} calibration fixations")


def geometry_error_model(geometry: WearerGeometry, calib: Dataset, kind: str = "geometry",
                         k: float | None = None) -> ErrorModel:
    """The error model of a ``fit_geometry`` fit on ``calib``: its kept candidate's
    held-out errors per distance (``fit.heldout_per_distance``; ``q²`` from their mean
    square, :func:`~pupil_gazecorr.correction.uncertainty.residual_curve`) and its
    covariance."""
    from ...correction.uncertainty import _w_range, residual_curve
    from ...correction.wearer_fit import covariance_baseline

    per = geometry.fit.get("heldout_per_distance") or []
    cov = geometry.fit.get("covariance") or {}
    groups = tuple((r["distance_mm"], r["q2_deg2"], r["ms_deg2"], r["n"]) for r in per)
    matrix = cov.get("matrix") or []
    names = tuple(cov.get("names", ())) if matrix else ()
    g = calib.gaze_angular()
    base = covariance_baseline(geometry, names, matrix, np.tan(g[:, :2]), calib.targets_mm()) \
        if names else 0.0
    a, b, _ = residual_curve(kind, groups)
    return ErrorModel(kind, groups, (a, b), _w_range(groups),
                      names, tuple(map(tuple, matrix)), base, k,
                      source={"residual": "5-fold held-out Eq. 7 errors of the kept candidate",
                              "covariance": "Gauss-Newton (least squares, no prior)"})


def correct_with_geometry(ds: Dataset, geometry: WearerGeometry,
                          rho_rad: tuple[float, float] = (0.0, 0.0),
                          error_model: ErrorModel | None = None,
                          learned: OnnxModel | None = None,
                          context: EvalContext | None = None) -> FloatArray:
    """Corrected (θ, φ, radius) (N, 3) through the runtime with a profile."""
    prof = Profile("evaluation", rho_rad=rho_rad, method="geometry", geometry=geometry,
                   uncertainty=error_model)
    corr = _corrector(ds, context)
    if learned is not None:
        corr = corr.with_learned(learned)
    corr = corr.with_profile(prof)
    out = corr.correct_batch(ds.gaze_px(), Plane(ds.targets_mm(), ds.normals()))
    ok = out["status"] == CorrectionStatus.CORRECTED
    return np.where(ok[:, None], np.stack([out["theta"], out["phi"], out["uncertainty_deg"]], 1),
                    np.nan)


def method_geometry(calib: Dataset, test: Dataset, context: EvalContext | None = None
                    ) -> FloatArray:
    """Per-wearer geometry fitted on the calibration set (no prior, no field), physics stage."""
    geom = fit_dataset(calib, "physics")
    k = prior_of(calib, context).k("geometry")
    return correct_with_geometry(test, geom, error_model=geometry_error_model(geom, calib, k=k),
                                 context=context)


def method_geometry_field(calib: Dataset, test: Dataset, context: EvalContext | None = None
                          ) -> FloatArray:
    """Per-wearer geometry and error field under the cohort prior (MAP), physics stage."""
    if len(calib) == 0:
        raise MethodUnavailable("the wearer has no calibration fixations")
    fit = _fit_wearer(calib, prior_of(calib, context), "physics")
    return correct_with_geometry(test, fit.geometry, error_model=fit.error_model, context=context)


def method_geometry_field_net(calib: Dataset, test: Dataset, context: EvalContext | None = None
                              ) -> FloatArray:
    """Geometry and field under the prior, then the learned stage (bundled ``cornn_wearer``)."""
    if len(calib) == 0:
        raise MethodUnavailable("the wearer has no calibration fixations")
    learned = (context.cache.get("learned") if context is not None else None) \
        or _learned_model(calib.glasses())
    fit = _fit_wearer(calib, prior_of(calib, context), "physics+net")
    return correct_with_geometry(test, fit.geometry, error_model=fit.error_model, learned=learned,
                                 context=context)


def _fit_wearer(calib: Dataset, prior: CohortPrior, stage: str):
    g = calib.gaze_angular()
    return fit_wearer(calib.targets_mm(), np.tan(g[:, :2]), calib.normals(),
                      calib.distances_mm(), calib.glasses(), prior, stage=stage,
                      source=f"{len(calib)} calibration fixations")


def method_geometry_cornn(calib: Dataset, test: Dataset, context: EvalContext | None = None
                          ) -> FloatArray:
    """Per-wearer geometry, re-expressed as the nominal wearer, CalNN ρ, bundled CorNN."""
    geom = fit_dataset(calib, "physics+cornn")
    g = calib.gaze_angular()
    nq = np.sum(calib.normals() * calib.targets_mm(), axis=1)
    tan = correct_tan(np.tan(g[:, 0]), np.tan(g[:, 1]), calib.normals(), nq, geom)
    rho = rho_from_calnn(_model("calnn", calib.glasses()), calib.normals(), calib.target_angular(),
                         np.arctan(tan), calib.distances_mm()).offset
    rho_t = (float(rho[0]), float(rho[1]))
    # its error model: what the stage leaves on the calibration fixations, per distance
    cal = correct_with_geometry(calib, geom, rho_t, context=context)
    em = ErrorModel.from_errors(
        "geometry+cornn", angular_error_deg(cal[:, :2], calib.target_angular()[:, :2]),
        calib.distances_mm(), k=prior_of(calib, context).k("geometry+cornn"),
        source={"residual": "Eq. 7 errors on the calibration fixations (in sample: ρ only)"})
    return correct_with_geometry(test, geom, rho_t, error_model=em, context=context)
